"""Definition files: TOML documents of typed sections, built-in or the user's own.

System definitions (``budgets/*.toml``) and scenarios (``budgets/scenarios/*.toml``) are both
documents of tables whose keys are declared as dataclass fields with a value kind (`spec`); this
module reads them, finds the built-ins through the package (never the current folder), applies
``--set`` overrides and builds the sections, with one-line errors naming file, key and value.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import os
import tomllib
from collections.abc import Mapping
from dataclasses import field
from importlib import resources
from pathlib import Path
from typing import Any

from psidesign.definitions.values import parse_value
from psidesign.errors import DesignError


def spec(kind: str, default: Any = dataclasses.MISSING, *, choices: tuple = (), infinite=False):
    """A dataclass field that declares the kind of its value (see
    `psidesign.definitions.values`)."""
    metadata = {"kind": kind, "choices": choices, "infinite": infinite}
    return field(default=default, metadata=metadata)


def subsection(cls: type):
    """A dataclass field holding a nested table of the section (``[wfs.detector]``), built with
    `build_section` from the dataclass ``cls``; None when the definition has no such table."""
    return field(default=None, metadata={"section": cls})


def subsection_where(where: str, name: str) -> str:
    """How errors name a nested table: ``file: [wfs]`` -> ``file: [wfs.detector]``."""
    return f"{where[:-1]}.{name}]" if where.endswith("]") else f"{where}.{name}"


def unknown_name(where: str, what: str, name: str, known) -> DesignError:
    """The one-line error for an unknown key or section: it names the closest known names, or all
    of them when there are few, never a page of them."""
    known = sorted(set(known))
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    if close:
        *others, last = [repr(c) for c in close]
        hint = f"did you mean {', '.join(others) + ' or ' if others else ''}{last}?"
    elif len(known) <= 12:
        hint = f"known: {', '.join(known)}"
    else:
        groups = sorted({k.partition(".")[0] + (".*" if "." in k else "") for k in known})
        hint = f"no close match among {len(known)} known names: {', '.join(groups)}"
    return DesignError(f"{where}: unknown {what} '{name}' ({hint})")


def build_section(cls: type, raw: Any, where: str):
    """Build a section dataclass from a TOML table, checking every key against its kind."""
    if not isinstance(raw, Mapping):
        raise DesignError(f"{where}: expected a table of keys, got {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if {"kind", "section"} & set(f.metadata)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise unknown_name(where, "key", unknown[0], fields)
    values = {}
    for name, declared in fields.items():
        if "section" in declared.metadata:
            if name in raw:
                nested = subsection_where(where, name)
                values[name] = build_section(declared.metadata["section"], raw[name], nested)
            continue
        if name not in raw:
            if declared.default is dataclasses.MISSING:
                raise DesignError(f"{where}: missing key '{name}'")
            continue
        meta = declared.metadata
        values[name] = parse_value(
            meta["kind"],
            raw[name],
            f"{where} {name}",
            choices=meta["choices"],
            infinite=meta["infinite"],
        )
    return cls(**values)


def builtin_names(package: str, exclude: tuple[str, ...] = ()) -> list[str]:
    """Names of the built-in ``*.toml`` definitions of a data package."""
    folder = resources.files(package)
    names = (p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml"))
    return sorted(name for name in names if name not in exclude)


def read_definition(
    name_or_path: str | os.PathLike, package: str, what: str, exclude: tuple[str, ...] = ()
) -> tuple[dict, str]:
    """Read a built-in definition by name, or a user's TOML file by path.

    Returns
    -------
    document : dict
    source : str
        The file name, for error messages.
    """
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists() or len(path.parts) > 1:
        source = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as error:
            raise DesignError(f"{source}: cannot read {what}: {error.strerror}") from None
    else:
        name = str(name_or_path)
        known = builtin_names(package, exclude)
        if name not in known:
            raise DesignError(
                f"unknown {what} '{name}': expected a built-in name ({', '.join(known)}) "
                "or the path of a .toml file"
            )
        source = f"{name}.toml (built-in)"
        text = (resources.files(package) / f"{name}.toml").read_text("utf-8")
    try:
        return tomllib.loads(text), source
    except tomllib.TOMLDecodeError as error:
        raise DesignError(f"{source}: not valid TOML: {error}") from None


def parse_override(assignment: str) -> tuple[str, Any]:
    """Split a ``--set KEY=VALUE`` assignment; the value is read as TOML if it can be.

    ``dm.actuators_across=128`` gives the integer 128; ``telescope.exit_pupil_distance=23 m`` (not
    a TOML value) gives the string ``"23 m"``, which the definition parses as a length.
    """
    key, sep, text = assignment.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key or not text:
        raise DesignError(
            f"--set {assignment!r}: expected KEY=VALUE, such as dm.actuators_across=128"
        )
    try:
        value = tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        value = text
    return key, value


SCENARIO_PREFIX = "scenario."


def split_overrides(assignments) -> tuple[list[str], list[str]]:
    """Separate ``--set`` assignments for the scenario (``scenario.KEY=...``) from the system's."""
    scenario = [
        a.removeprefix(SCENARIO_PREFIX) for a in assignments if a.startswith(SCENARIO_PREFIX)
    ]
    system = [a for a in assignments if not a.startswith(SCENARIO_PREFIX)]
    return system, scenario


def definition_hash(raw: Mapping[str, Any]) -> str:
    """SHA-256 (first 16 hex digits) of a definition as parsed, overrides applied."""
    text = json.dumps(raw, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
