"""What a run was asked for: a system (built-in name or path) with ``--set`` overrides, a scenario,
a duration and a seed. Resolved with the definitions of the day it gives the run's configuration
(`RunRequest.config`); a run records it in ``run.json`` (``request``), so that the products can
tell whether a kept run is still what today's definitions give without the command line.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class RunRequest:
    """A run's request (see the module docstring); None: the definition's own value."""

    system: str = "psi-red"
    overrides: tuple[str, ...] = ()
    scenario: str | None = None
    duration: float | None = None
    seed: int | None = None

    def definition(self):
        """The system and the scenario, with the record of both as used that a run keeps
        (`psisim.config.recorded_definition`)."""
        from psidesign.definitions.documents import split_overrides
        from psidesign.definitions.scenario import read_scenario_for, scenario_from_mapping
        from psidesign.definitions.system import read_system, system_from_mapping
        from psisim.config import recorded_definition

        system_overrides, scenario_overrides = split_overrides(list(self.overrides))
        system_document = read_system(self.system, system_overrides)
        system = system_from_mapping(*system_document)
        scenario_document = read_scenario_for(system, self.scenario, scenario_overrides)
        record = recorded_definition(system_document, scenario_document)
        return system, scenario_from_mapping(*scenario_document), record

    def resolve(self):
        """The `psisim.config.SimulationConfig` this request resolves to today, and the record
        of the definition as used."""
        from psisim.config import simulation_config

        system, scenario, record = self.definition()
        return simulation_config(system, scenario, self.duration, self.seed), record

    def config(self):
        """The `psisim.config.SimulationConfig` this request resolves to today."""
        return self.resolve()[0]

    def to_dict(self) -> dict:
        return asdict(self) | {"overrides": list(self.overrides)}

    @classmethod
    def from_dict(cls, document: dict) -> RunRequest:
        return cls(**(document | {"overrides": tuple(document.get("overrides", ()))}))

    @classmethod
    def from_command(cls, command: list[str]) -> RunRequest:
        """The request of a ``psisim run`` command line, as records before ``request`` kept
        only the command: its ``--system``, ``--set``, ``--scenario``, ``--duration`` and
        ``--seed`` (``--opt value`` or ``--opt=value``); a malformed one raises ValueError."""
        values, overrides = {}, []
        words = iter(command[2:] if command[1:2] == ["run"] else command[1:])
        for word in words:
            name, equals, value = word.partition("=")
            if name not in ("--system", "--set", "--scenario", "--duration", "--seed"):
                continue
            value = value if equals else next(words, None)
            if value is None:
                raise ValueError(f"{name} without a value")
            if name == "--set":
                overrides.append(value)
            else:
                values[name[2:]] = value
        return cls(
            values.get("system", cls.system),
            tuple(overrides),
            values.get("scenario"),
            float(values["duration"]) if "duration" in values else None,
            int(values["seed"]) if "seed" in values else None,
        )
