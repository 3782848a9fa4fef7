"""The warm optics of a system: emissivity totals, throughput, thermal background per band, and
the background-limited time ratio of two systems (paper section 2.5), as results and as the tables
of ``psidesign emissivity``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import astropy.units as u
import numpy as np
from astropy.table import Table

from psidesign.definitions.system import System
from psidesign.errors import DesignError
from psidesign.thermal import emissivity as physics
from psidesign.thermal.bands import Band


@dataclass(frozen=True)
class WarmOptics:
    """Emissivity and thermal background of the warm surfaces of one system.

    Attributes
    ----------
    system : System
    reference_wavelength : Quantity [length]
        Where the per-surface emissivities and the totals are evaluated (the centre of the first
        band; exact for wavelength-independent emissivities).
    emissivities : ndarray
        Per surface, at the reference wavelength.
    transmission_after : ndarray
        Per surface, the product of the reflectivities of the surfaces after it.
    emissivity_sum : float
        The paper's first-order total.
    emissivity_cascade : float
        The exact total, each emission attenuated by the surfaces after it.
    throughput : float
        Stellar throughput of the warm surfaces.
    warm_relay_optics : int
        Warm surfaces after the telescope (Table 3's "number of warm optics").
    bands : dict of str to BandBackground
    """

    system: System
    reference_wavelength: u.Quantity
    emissivities: np.ndarray
    transmission_after: np.ndarray
    emissivity_sum: float
    emissivity_cascade: float
    throughput: float
    warm_relay_optics: int
    bands: dict[str, physics.BandBackground]


def analyse_warm_optics(system: System, bands: Sequence[Band]) -> WarmOptics:
    """Emissivity totals at the first band's centre and the background in every band.

    Raises
    ------
    DesignError
        If the definition lists no warm surfaces.
    """
    surfaces = system.surfaces
    if not surfaces:
        raise DesignError(f"{system.source}: lists no [[surfaces]]: no emissivity to compute")
    reference = bands[0].centre
    emissivities = np.array([float(s.emissivity(reference)) for s in surfaces])
    curves = [s.emissivity for s in surfaces]
    temperatures = u.Quantity([s.temperature for s in surfaces])
    return WarmOptics(
        system=system,
        reference_wavelength=reference,
        emissivities=emissivities,
        transmission_after=physics.downstream_transmission(emissivities),
        emissivity_sum=float(physics.emissivity_sum(emissivities)),
        emissivity_cascade=float(physics.emissivity_cascade(emissivities)),
        throughput=float(physics.throughput(emissivities)),
        warm_relay_optics=sum(s.group == "relay" for s in surfaces),
        bands={
            band.name: physics.band_background(
                curves, temperatures, band, system.telescope.diameter
            )
            for band in bands
        },
    )


@dataclass(frozen=True)
class TimeRatios:
    """Background-limited time to a given SNR of system a relative to system b.

    Attributes
    ----------
    first_order_sum : float
        The paper's estimate: ratio of the first-order emissivity sums (12/16 = 0.75).
    with_throughput : float
        (E_a / T_a^2) / (E_b / T_b^2) with the cascade emissivities and the throughputs.
    by_band : dict of str to float
        The same with each band's computed background and throughput (differing temperatures
        and wavelength-dependent emissivities included).
    """

    system_a: str
    system_b: str
    first_order_sum: float
    with_throughput: float
    by_band: dict[str, float]


def time_ratios(a: WarmOptics, b: WarmOptics) -> TimeRatios:
    """Time for a to reach a background-limited SNR, relative to b."""
    return TimeRatios(
        system_a=a.system.name,
        system_b=b.system.name,
        first_order_sum=a.emissivity_sum / b.emissivity_sum,
        with_throughput=physics.background_time_ratio(
            a.emissivity_cascade, a.throughput, b.emissivity_cascade, b.throughput
        ),
        by_band={
            name: physics.background_time_ratio(
                band.photons_per_arcsec2,
                band.throughput,
                b.bands[name].photons_per_arcsec2,
                b.bands[name].throughput,
            )
            for name, band in a.bands.items()
        },
    )


# Background columns are named after the band and their unit.
PER_ARCSEC2 = "ph/s/arcsec2"
PER_ELEMENT = "ph/s/(lambda/D)^2"


def surface_table(analyses: Sequence[WarmOptics]) -> Table:
    """One row per warm surface of every system, in beam order."""
    rows = []
    for analysis in analyses:
        for index, surface in enumerate(analysis.system.surfaces):
            emissivity = analysis.emissivities[index]
            after = analysis.transmission_after[index]
            row = {
                "system": analysis.system.name,
                "surface": surface.name,
                "group": surface.group,
                "coating": surface.coating or "-",
                "temperature (K)": surface.temperature.to_value(u.K),
                "emissivity": emissivity,
                "reflectivity": 1 - emissivity,
                "transmission after": after,
                "emissivity seen": emissivity * after,
            }
            for name, band in analysis.bands.items():
                row[f"{name} ({PER_ARCSEC2})"] = band.surface_photons_per_arcsec2[index]
            rows.append(row)
    table = Table(rows=rows)
    table.meta["title"] = (
        "Warm surfaces in beam order: emissivity at "
        f"{analyses[0].reference_wavelength.to_value(u.um):g} um, reflectivity 1 - e, "
        "transmission of the surfaces after it, and the thermal background it adds at the output"
    )
    _formats(table)
    return table


def summary_table(analyses: Sequence[WarmOptics]) -> Table:
    """One row per system: emissivity both ways, throughput and background per band."""
    rows = []
    for analysis in analyses:
        row = {
            "system": analysis.system.name,
            "warm surfaces": len(analysis.system.surfaces),
            "warm relay optics": analysis.warm_relay_optics,
            "emissivity, first-order sum": analysis.emissivity_sum,
            "emissivity, cascade": analysis.emissivity_cascade,
            "throughput": analysis.throughput,
        }
        for name, band in analysis.bands.items():
            row[f"{name} ({PER_ARCSEC2})"] = band.photons_per_arcsec2
            row[f"{name} ({PER_ELEMENT})"] = band.photons_per_lambda_d
        rows.append(row)
    table = Table(rows=rows)
    table.meta["title"] = (
        "Totals: the paper's first-order sum of emissivities, and the exact cascade; backgrounds "
        "include the cascade, through the full aperture pi D^2/4"
    )
    _formats(table)
    return table


def ratio_table(ratios: TimeRatios) -> Table:
    """The background-limited time ratio of a pair of systems, each way of computing it."""
    quantities = [
        "from the first-order emissivity sums (the paper's estimate)",
        "from the cascade emissivities, with the throughput",
    ]
    values = [ratios.first_order_sum, ratios.with_throughput]
    for name, value in ratios.by_band.items():
        quantities.append(f"from the computed {name}-band background and throughput")
        values.append(value)
    table = Table({"time ratio": quantities, "value": values})
    table.meta["title"] = (
        f"Background-limited time to a given SNR, {ratios.system_a} relative to {ratios.system_b}"
    )
    table["value"].format = ".4f"
    return table


def _formats(table: Table) -> None:
    for name in table.colnames:
        if "ph/s" in name:
            table[name].format = ".4g"
        elif name == "temperature (K)":
            table[name].format = ".1f"
        elif table[name].dtype.kind == "f":
            table[name].format = ".4f"


def warm_optics_json(analyses: Sequence[WarmOptics], ratios: TimeRatios | None) -> dict:
    """The JSON document of ``psidesign emissivity``: one entry per system, plus the ratios."""
    document: dict = {}
    for analysis in analyses:
        document[analysis.system.name] = {
            "warm_surfaces": len(analysis.system.surfaces),
            "warm_relay_optics": analysis.warm_relay_optics,
            "emissivity_wavelength_um": float(analysis.reference_wavelength.to_value(u.um)),
            "emissivity_sum": analysis.emissivity_sum,
            "emissivity_cascade": analysis.emissivity_cascade,
            "throughput": analysis.throughput,
            "surfaces": [
                {
                    "name": surface.name,
                    "group": surface.group,
                    "coating": surface.coating,
                    "temperature_k": float(surface.temperature.to_value(u.K)),
                    "emissivity": float(analysis.emissivities[index]),
                    "transmission_after": float(analysis.transmission_after[index]),
                }
                for index, surface in enumerate(analysis.system.surfaces)
            ],
            "background": {
                name: {
                    "wavelength_min_um": float(band.band.wavelength_min.to_value(u.um)),
                    "wavelength_max_um": float(band.band.wavelength_max.to_value(u.um)),
                    "photons_per_s_per_arcsec2": band.photons_per_arcsec2,
                    "photons_per_s_per_arcsec2_sum": band.photons_per_arcsec2_sum,
                    "photons_per_s_per_lambda_d": band.photons_per_lambda_d,
                    "photons_per_s_per_lambda_d_sum": band.photons_per_lambda_d_sum,
                    "emissivity_sum": band.emissivity_sum,
                    "emissivity_cascade": band.emissivity_cascade,
                    "throughput": band.throughput,
                }
                for name, band in analysis.bands.items()
            },
        }
    if ratios is not None:
        document["time_ratio_sum"] = ratios.first_order_sum
        document["time_ratio_with_throughput"] = ratios.with_throughput
        document["time_ratio_background"] = ratios.by_band
    return document
