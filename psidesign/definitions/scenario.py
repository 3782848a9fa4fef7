"""Scenarios: the observing conditions and aberrations a system is simulated or budgeted in.

A scenario is a TOML file (built-in under ``budgets/scenarios/``, or a user's own) with the run's
``duration`` and ``seed``, the optional ``exposure`` its frames are summed into for contrast curves
(absent: the whole run as one exposure), the ``[atmosphere]`` (seeing at 500 nm, outer scale,
frozen-flow wind of one layer, or ``[[atmosphere.layers]]`` with Cn^2 fractions), the
``[guide_star]`` magnitude in the WFS band, and the non-atmospheric ``[aberrations]``: primary
segment pistons (a surface RMS on the primary, static or refreshed) and a power-law phase screen of
given peak-to-valley.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field

import astropy.units as u

from psidesign.definitions.documents import (
    build_section,
    parse_override,
    read_definition,
    spec,
    unknown_name,
)
from psidesign.definitions.values import parse_value
from psidesign.errors import DesignError

_PACKAGE = "psidesign.budgets.scenarios"


@dataclass(frozen=True)
class Layer:
    """One frozen-flow turbulent layer: its share of Cn^2 and its wind."""

    fraction: float = spec("fraction")
    wind_speed: u.Quantity = spec("speed")
    wind_direction: u.Quantity = spec("direction", 0 * u.deg)


@dataclass(frozen=True)
class Atmosphere:
    """Turbulence at the telescope. The single-layer keys are ignored when ``layers`` is given."""

    seeing: u.Quantity = spec("angle")  # FWHM at 500 nm
    outer_scale: u.Quantity = spec("length", 80 * u.m)
    wind_speed: u.Quantity | None = spec("speed", None)
    wind_direction: u.Quantity = spec("direction", 0 * u.deg)
    tip_tilt_removed: bool = spec("flag", True)
    layers: tuple[Layer, ...] = ()

    @property
    def equivalent_wind_speed(self) -> u.Quantity:
        """(sum f_i v_i^(5/3))^(3/5): the one-layer speed with the same Greenwood frequency."""
        total = sum(layer.fraction * layer.wind_speed ** (5 / 3) for layer in self.layers)
        return total ** (3 / 5)


@dataclass(frozen=True)
class GuideStar:
    """The natural guide star: its magnitude in the WFS band (Vega)."""

    magnitude: float = spec("number")  # in the WFS band


@dataclass(frozen=True)
class Aberrations:
    """Non-atmospheric wavefront errors."""

    #: RMS of random segment pistons, as a surface on the primary (the wavefront error is twice it).
    segment_piston_rms_on_primary: u.Quantity = spec("wavefront error", 0 * u.nm)
    #: Redraw the pistons this often (absent: static for the whole run).
    segment_piston_refresh: u.Quantity | None = spec("time", None)
    #: Peak-to-valley of a power-law phase screen in the pupil (0: none).
    phase_peak_to_valley: u.Quantity = spec("wavefront error", 0 * u.nm)
    #: Exponent of its power spectrum, PSD ~ f^exponent.
    phase_psd_exponent: float = spec("number", -2.0)
    #: Redraw it this often (absent: static).
    phase_refresh: u.Quantity | None = spec("time", None)


@dataclass(frozen=True)
class Scenario:
    """Observing conditions a system is simulated or budgeted in: duration [time], seed, the
    atmosphere, the guide star and the non-atmospheric aberrations (quantities with units)."""

    name: str
    description: str
    source: str
    duration: u.Quantity
    seed: int
    atmosphere: Atmosphere
    guide_star: GuideStar
    aberrations: Aberrations = field(default_factory=Aberrations)
    exposure: u.Quantity | None = None


_SECTIONS = {"atmosphere": Atmosphere, "guide_star": GuideStar, "aberrations": Aberrations}


def _atmosphere(raw, where: str) -> Atmosphere:
    raw = dict(raw) if isinstance(raw, dict) else raw
    layers_raw = raw.pop("layers", None) if isinstance(raw, dict) else None
    atmosphere = build_section(Atmosphere, raw, where)
    if layers_raw is None:
        if atmosphere.wind_speed is None:
            raise DesignError(f"{where}: needs wind_speed (one layer) or [[atmosphere.layers]]")
        layer = Layer(1.0, atmosphere.wind_speed, atmosphere.wind_direction)
        return _replace_layers(atmosphere, (layer,))
    if not isinstance(layers_raw, list) or not layers_raw:
        raise DesignError(f"{where} layers: expected a list of [[atmosphere.layers]] tables")
    layers = tuple(
        build_section(Layer, entry, f"{where} layers #{index + 1}")
        for index, entry in enumerate(layers_raw)
    )
    total = sum(layer.fraction for layer in layers)
    if abs(total - 1) > 1e-6:
        raise DesignError(f"{where} layers: fractions add up to {total:g}: expected 1")
    return _replace_layers(atmosphere, layers)


def _replace_layers(atmosphere: Atmosphere, layers) -> Atmosphere:
    from dataclasses import replace

    return replace(atmosphere, layers=layers)


def scenario_from_mapping(raw: dict, source: str) -> Scenario:
    """Validate a parsed scenario document (``source`` names it in errors) into a `Scenario`.

    Raises
    ------
    DesignError
        When a key is unknown, missing or of the wrong kind.
    """
    known = {"name", "description", "duration", "seed", "exposure", *_SECTIONS}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise unknown_name(source, "section or key", unknown[0], known)
    for key in ("name", "description", "duration", "seed", "atmosphere", "guide_star"):
        if key not in raw:
            raise DesignError(f"{source}: missing '{key}'")
    return Scenario(
        name=parse_value("text", raw["name"], f"{source}: name"),
        description=parse_value("text", raw["description"], f"{source}: description"),
        source=source,
        duration=parse_value("time", raw["duration"], f"{source}: duration"),
        seed=parse_value("frames", raw["seed"], f"{source}: seed"),
        atmosphere=_atmosphere(raw["atmosphere"], f"{source}: [atmosphere]"),
        guide_star=build_section(GuideStar, raw["guide_star"], f"{source}: [guide_star]"),
        aberrations=build_section(
            Aberrations, raw.get("aberrations", {}), f"{source}: [aberrations]"
        ),
        exposure=None
        if raw.get("exposure") is None
        else parse_value("time", raw["exposure"], f"{source}: exposure"),
    )


def _apply_override(raw: dict, key: str, value) -> None:
    """Set ``section.key`` (or a top-level key) of the scenario document."""
    *path, name = key.split(".")
    target = raw
    for part in path:
        target = target.setdefault(part, {})
        if not isinstance(target, dict):
            raise DesignError(f"--set scenario.{key}: '{part}' is not a table of the scenario")
    target[name] = value


def load_scenario(name_or_path: str | os.PathLike, overrides: Iterable[str] = ()) -> Scenario:
    """Load a built-in or user scenario, with ``--set scenario.KEY=VALUE`` overrides applied.

    Raises
    ------
    DesignError
        If the file cannot be read or any value is missing, unknown or of the wrong kind.
    """
    return scenario_from_mapping(*read_scenario(name_or_path, overrides))


def read_scenario(
    name_or_path: str | os.PathLike, overrides: Iterable[str] = ()
) -> tuple[dict, str]:
    """The parsed TOML document of a scenario, overrides applied, and its source (as
    `load_scenario` validates it; what a run records of the scenario it ran in)."""
    raw, source = read_definition(name_or_path, _PACKAGE, "scenario")
    for assignment in overrides:
        key, value = parse_override(assignment)
        _apply_override(raw, key, value)
    return raw, source


def scenario_for(system, name_or_path: str | os.PathLike | None, overrides=()) -> Scenario:
    """The named scenario, or the system's default one."""
    return scenario_from_mapping(*read_scenario_for(system, name_or_path, overrides))


def read_scenario_for(system, name_or_path: str | os.PathLike | None, overrides=()):
    """`read_scenario` of the named scenario, or of the system's default one."""
    if name_or_path is None:
        if system.default_scenario is None:
            raise DesignError(f"{system.source}: no default_scenario: name one with --scenario")
        name_or_path = system.default_scenario
    return read_scenario(name_or_path, overrides)
