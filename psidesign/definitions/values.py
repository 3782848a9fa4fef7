"""Parsing and checking of the values in a system definition, one function per kind of value.

Each field of a definition declares its kind; the kind decides how the TOML value is parsed and
checked and what an error message asks for. Dimensional values carry their unit as a string
(``"2700 mm"``) and become `astropy.units.Quantity` in SI-like units (m, arcsec, K).
"""

from __future__ import annotations

import itertools
import math
import re
from typing import Any

import astropy.units as u

from psidesign.errors import DesignError
from psidesign.thermal.emissivity import Emissivity
from psidesign.thermal.photometry import MAGNITUDE_RANGE

_UNIT_EXAMPLES = {
    "length": "'2700 mm'",
    "angle": "'10 arcsec'",
    "temperature": "'275 K'",
    "frequency": "'1 kHz'",
    "speed": "'10 m/s'",
    "wavefront error": "'120 nm'",
    "time": "'30 s'",
    "direction": "'45 deg'",
    "electrons": "'0.3 electron'",
    "electron rate": "'0.01 electron / s'",
}
_UNITS = {
    "length": u.m,
    "angle": u.arcsec,
    "temperature": u.K,
    "frequency": u.Hz,
    "speed": u.m / u.s,
    "wavefront error": u.nm,
    "time": u.s,
    "direction": u.deg,
    "electrons": u.electron,
    "electron rate": u.electron / u.s,
}
_NAMED = {"electrons": "a number of electrons"}
_ZERO_ALLOWED = (
    "wavefront error",
    "electrons",
    "electron rate",
)  # an error term may be zero; a length or a rate may not


def parse_value(kind: str, value: Any, where: str, *, choices: tuple = (), infinite: bool = False):
    """Parse one TOML value of the given kind; raise `DesignError` naming ``where`` if it is bad."""
    if kind == "text":
        if not isinstance(value, str) or not value:
            raise DesignError(f"{where} = {value!r}: expected a non-empty string")
        if choices and value not in choices:
            raise DesignError(f"{where} = {value!r}: expected one of {', '.join(choices)}")
        return value
    if kind == "count":
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise DesignError(f"{where} = {value!r}: expected a positive whole number")
        if choices and value not in choices:
            raise DesignError(f"{where} = {value!r}: expected one of {choices}")
        return value
    if kind == "ratio":
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise DesignError(f"{where} = {value!r}: expected a positive number without a unit")
        if not math.isfinite(value):
            raise DesignError(f"{where} = {value!r}: expected a finite number")
        return float(value)
    if kind == "frames":
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise DesignError(f"{where} = {value!r}: expected a whole number of frames, 0 or more")
        return value
    if kind == "number":
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if not numeric or not math.isfinite(value):
            raise DesignError(f"{where} = {value!r}: expected a finite number")
        return float(value)
    if kind == "magnitude":
        magnitude = parse_value("number", value, where)
        low, high = MAGNITUDE_RANGE
        if not low <= magnitude <= high:
            raise DesignError(f"{where} = {value!r}: expected a magnitude from {low:g} to {high:g}")
        return magnitude
    if kind == "flag":
        if not isinstance(value, bool):
            raise DesignError(f"{where} = {value!r}: expected true or false")
        return value
    if kind == "wavelengths":
        if not isinstance(value, list) or not value:
            raise DesignError(f"{where} = {value!r}: expected a list such as ['2.2 um', '3.8 um']")
        return tuple(
            parse_value("length", item, f"{where}[{index}]") for index, item in enumerate(value)
        )
    if kind == "wavefront errors":
        if not isinstance(value, dict):
            raise DesignError(f"{where} = {value!r}: expected a table of name = '10 nm' entries")
        return {
            name: parse_value("wavefront error", item, f"{where}.{name}")
            for name, item in value.items()
        }
    if kind == "fraction":
        fraction = _parse_fraction(value, where)
        if not 0 <= fraction <= 1:
            raise DesignError(f"{where} = {value!r}: expected a fraction between 0 and 1 (0-100 %)")
        return fraction
    if kind == "emissivity":
        return _parse_emissivity(value, where)
    if kind == "surface brightness":
        return _parse_surface_brightness(value, where)
    if kind == "latitude":
        latitude = _parse_quantity("direction", value, where, infinite=False)
        if abs(latitude.value) > 90:
            raise DesignError(f"{where} = {value!r}: expected a latitude from -90 to +90 deg")
        return latitude
    if kind in _UNITS:
        return _parse_quantity(kind, value, where, infinite=infinite)
    raise AssertionError(f"unknown value kind {kind!r}")  # a bug in a section declaration


def _parse_fraction(value: Any, where: str) -> float:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, str):
        try:
            quantity = u.Quantity(value)
            return float(quantity.to_value(u.dimensionless_unscaled))
        except (TypeError, ValueError, u.UnitsError):
            pass
    raise DesignError(f"{where} = {value!r}: expected a fraction such as 0.04 or '4 %'")


def _parse_quantity(kind: str, value: Any, where: str, *, infinite: bool) -> u.Quantity:
    a_kind = _NAMED.get(kind, f"{'an' if kind[0] in 'aeiou' else 'a'} {kind}")
    expected = f"expected {a_kind} with a unit, such as {_UNIT_EXAMPLES[kind]}"
    if not isinstance(value, str):
        raise DesignError(f"{where} = {value!r}: {expected}")
    try:
        quantity = u.Quantity(value)
    except (TypeError, ValueError):
        raise DesignError(f"{where} = {value!r}: {expected}") from None
    if quantity.unit == u.dimensionless_unscaled:
        raise DesignError(f"{where} = {value!r}: {expected}")
    try:
        # A temperature may be given in deg_C; every other kind converts without equivalencies.
        quantity = quantity.to(_UNITS[kind], equivalencies=u.temperature())
    except u.UnitConversionError:
        raise DesignError(f"{where} = {value!r}: {expected} (got unit '{quantity.unit}')") from None
    if math.isnan(quantity.value) or (math.isinf(quantity.value) and not infinite):
        raise DesignError(f"{where} = {value!r}: expected a finite {kind}")
    if kind == "direction":
        pass  # any sign
    elif kind in _ZERO_ALLOWED:
        if quantity.value < 0:
            raise DesignError(f"{where} = {value!r}: expected a {kind} of 0 or more")
    elif not quantity.value > 0:
        raise DesignError(f"{where} = {value!r}: expected a positive {kind}")
    return quantity


_SURFACE_BRIGHTNESS = re.compile(r"^\s*([-+]?[\d.]+(?:[eE][-+]?\d+)?)\s*mag\s*/\s*arcsec\^?2\s*$")


def _parse_surface_brightness(value: Any, where: str) -> float:
    """A surface brightness in magnitudes per square arcsecond, ``'13.5 mag/arcsec2'``."""
    match = _SURFACE_BRIGHTNESS.match(value) if isinstance(value, str) else None
    if match is None:
        raise DesignError(
            f"{where} = {value!r}: expected a surface brightness such as '13.5 mag/arcsec2'"
        )
    return float(match[1])


def _parse_emissivity(value: Any, where: str) -> Emissivity:
    """A constant fraction, or a table ``{wavelengths = [...], values = [...]}`` to interpolate."""
    if not isinstance(value, dict):
        return Emissivity.constant(parse_value("fraction", value, where))
    if set(value) != {"wavelengths", "values"}:
        raise DesignError(
            f"{where} = {value!r}: expected a fraction or a table with exactly the keys "
            "'wavelengths' and 'values'"
        )
    wavelengths, values = value["wavelengths"], value["values"]
    if not isinstance(wavelengths, list) or not isinstance(values, list) or not wavelengths:
        raise DesignError(f"{where}: expected non-empty lists of wavelengths and values")
    if len(wavelengths) != len(values):
        raise DesignError(
            f"{where}: {len(wavelengths)} wavelengths but {len(values)} values: expected as many"
        )
    wavelengths_um = [
        parse_value("length", w, f"{where} wavelengths[{i}]").to_value(u.um)
        for i, w in enumerate(wavelengths)
    ]
    if any(b <= a for a, b in itertools.pairwise(wavelengths_um)):
        raise DesignError(f"{where} wavelengths = {wavelengths!r}: expected strictly increasing")
    fractions = [parse_value("fraction", v, f"{where} values[{i}]") for i, v in enumerate(values)]
    return Emissivity(tuple(wavelengths_um), tuple(fractions))
