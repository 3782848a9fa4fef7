"""Guide-star photometry: photon rates from a magnitude in a near-infrared band.

Zero points are the MKO-system photon flux densities of a zero-magnitude star (Tokunaga & Vacca
2005, PASP 117, 421, as collected in the project's design notes): H 9.77e9, K 4.43e9 and
L' 1.00e9 photons / (s m^2 um). Band limits are the MKO filters' half-power points (Tokunaga, Simons
& Vacca 2002, PASP 114, 180): H 1.49-1.78 um, K 2.03-2.37 um, L' 3.42-4.12 um.
"""

from __future__ import annotations

from dataclasses import dataclass

import astropy.units as u
import numpy as np

_PHOTON_FLUX_DENSITY = u.photon / (u.s * u.m**2 * u.um)


@dataclass(frozen=True)
class PhotometricBand:
    """A photometric band: its zero point and its width."""

    name: str
    zero_point: u.Quantity  # photons / (s m^2 um) from a zero-magnitude star
    wavelength_min: u.Quantity
    wavelength_max: u.Quantity

    @property
    def width(self) -> u.Quantity:
        return self.wavelength_max - self.wavelength_min


#: Magnitudes a guide star may have: brighter than -2 no wavefront sensor looks at a star without
#: attenuating it, and at 25 a 30 m telescope collects a few photons a second in H (the range
#: issue 27 asks for); outside it the photon counts, and so the budgets, are nonsense.
MAGNITUDE_RANGE = (-2.0, 25.0)

PHOTOMETRIC_BANDS = {
    band.name: band
    for band in (
        PhotometricBand("H", 9.77e9 * _PHOTON_FLUX_DENSITY, 1.49 * u.um, 1.78 * u.um),
        PhotometricBand("K", 4.43e9 * _PHOTON_FLUX_DENSITY, 2.03 * u.um, 2.37 * u.um),
        PhotometricBand("L'", 1.00e9 * _PHOTON_FLUX_DENSITY, 3.42 * u.um, 4.12 * u.um),
    )
}


def photons_per_frame(
    magnitude: float,
    band: PhotometricBand,
    collecting_area: u.Quantity,
    throughput: float,
    exposure: u.Quantity,
) -> float:
    """Photons detected from a star of the given magnitude in one exposure.

    N = F0 10^(-0.4 m) x bandwidth x area x throughput x exposure.
    """
    flux = band.zero_point * 10 ** (-0.4 * magnitude) * band.width
    photons = flux * collecting_area * throughput * exposure
    return float(np.asarray(photons.to_value(u.photon)))
