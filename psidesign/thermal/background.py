"""What a channel's detector sees besides the star: the warm optics' thermal emission and the sky,
with the star's own photons in the same band, as photon rates at the output of the warm optics
through the full telescope aperture (pi D^2 / 4).

- The warm optics: the exact cascade of `psidesign.thermal.emissivity.band_background` over the
  band's wavelengths (the number ``psidesign emissivity`` prints for that band).
- The sky: the scenario's surface brightness in the band (mag / arcsec^2, Vega), through the same
  zero points as the star (`psidesign.thermal.photometry`), attenuated by the warm optics'
  throughput like the star; it is the atmosphere's own emission and scattered light, the
  telescope's being the warm optics' term.
- The star: its magnitude in the band through the same throughput.

The bands are the photometric bands (MKO half-power limits), used for the thermal integral too.
"""

from __future__ import annotations

from dataclasses import dataclass

import astropy.units as u
import numpy as np

from psidesign.definitions.scenario import Scenario
from psidesign.definitions.system import System
from psidesign.errors import DesignError
from psidesign.thermal.bands import Band
from psidesign.thermal.emissivity import band_background
from psidesign.thermal.photometry import PHOTOMETRIC_BANDS, PhotometricBand, photons_per_frame


@dataclass(frozen=True)
class ChannelLight:
    """Photon rates in one band at the output of the warm optics, through the full aperture.

    Attributes
    ----------
    band : PhotometricBand
    star : float
        Photons / s from the star.
    warm_optics : float
        Photons / (s arcsec^2) emitted by the warm surfaces (the cascade).
    sky : float
        Photons / (s arcsec^2) from the sky, through the warm optics.
    warm_throughput : float
        The warm surfaces' band-mean throughput (1 for a definition without surfaces).
    """

    band: PhotometricBand
    star: float
    warm_optics: float
    sky: float
    warm_throughput: float

    @property
    def background(self) -> float:
        """Photons / (s arcsec^2): warm optics and sky."""
        return self.warm_optics + self.sky


def channel_light(system: System, scenario: Scenario, band_name: str, magnitude: float):
    """The star, warm-optics and sky photon rates of ``system`` in ``scenario`` in one band.

    Parameters
    ----------
    band_name : str
        A key of `PHOTOMETRIC_BANDS`.
    magnitude : float
        The star's magnitude in that band.
    """
    band = PHOTOMETRIC_BANDS[band_name]
    diameter = system.telescope.diameter
    area = np.pi / 4 * diameter**2
    warm_optics, throughput = 0.0, 1.0
    if system.surfaces:
        emission = band_background(
            [surface.emissivity for surface in system.surfaces],
            u.Quantity([surface.temperature for surface in system.surfaces]),
            Band(band.name, band.wavelength_min, band.wavelength_max),
            diameter,
        )
        warm_optics, throughput = emission.photons_per_arcsec2, emission.throughput
    sky_brightness = scenario.sky.get(band.name)
    second = 1 * u.s
    sky = 0.0
    if sky_brightness is not None:  # photons / s from one arcsec^2 of sky
        sky = photons_per_frame(sky_brightness, band, area, throughput, second)
    return ChannelLight(
        band=band,
        star=photons_per_frame(magnitude, band, area, throughput, second),
        warm_optics=float(warm_optics),
        sky=sky,
        warm_throughput=float(throughput),
    )


def wfs_background_photons(system: System, scenario: Scenario) -> float:
    """The sky and warm-optics photons per WFS detector pixel and frame: the background in the
    WFS band over the field stop's solid angle, through the part of the WFS throughput after the
    warm optics, on the pupil area one pixel images, shared equally by the pyramid's faces (an
    extended source). Raises `DesignError` without a field stop, or for a WFS throughput above
    the warm optics' own."""
    wfs = system.wfs
    if wfs.field_stop is None:
        raise DesignError(f"{system.source}: the WFS background needs [wfs] field_stop")
    light = channel_light(system, scenario, wfs.band, scenario.guide_star.magnitude)
    cold = wfs.throughput / light.warm_throughput
    if cold > 1:
        raise DesignError(
            f"{system.source}: [wfs] throughput = {wfs.throughput:g} exceeds the warm optics' "
            f"own {light.warm_throughput:.4g} in {wfs.band}"
        )
    field_stop = np.pi / 4 * float(wfs.field_stop.to_value(u.arcsec)) ** 2  # arcsec^2
    pixel_share = (1 / wfs.pupil_px) ** 2 / (np.pi / 4) / wfs.pyramid_faces
    frame = float((1 / system.loop.frame_rate).to_value(u.s))
    return float(light.background * cold * field_stop * pixel_share * frame)


def effective_wfs_photons(system: System, scenario: Scenario, photons: float) -> float:
    """The photons per sub-aperture and frame that photon noise alone would need for the slope
    noise the detector gives: (QE N)^2 / (F (QE N + k (QE b + d)) + k sigma^2) for N photons
    of the star on the k face pixels of a sub-aperture, b background photons and d dark
    electrons per pixel, excess noise factor F and read noise sigma (referred to the detected
    electrons); N itself under the scenario's photon noise."""
    detector = system.wfs.detector
    if not scenario.detector_noise or detector is None:
        return photons
    faces, qe = system.wfs.pyramid_faces, detector.quantum_efficiency
    dark = detector.dark_electrons(system.loop.frame_rate)
    per_pixel = qe * wfs_background_photons(system, scenario) + dark
    read = float(detector.effective_read_noise.to_value(u.electron))
    variance = detector.excess_noise_factor * (qe * photons + faces * per_pixel)
    return (qe * photons) ** 2 / (variance + faces * read**2)
