"""The science camera: the non-coronagraphic PSF (for the Strehl ratio) and the image through a
charge-2 vector vortex coronagraph and its Lyot stop, at the science wavelength.

`hcipy.VortexCoronagraph` (charge 2) maps the pupil field to the Lyot plane; the Lyot stop of
`psisim.optics.pupils.lyot_stop` follows; a Fraunhofer propagation gives the image. Images are in
units of the peak of the unaberrated, non-coronagraphic PSF of the same pupil, so the Strehl ratio
is the peak of the PSF and the coronagraphic image is directly a raw contrast map.
"""

from __future__ import annotations

import hcipy
import numpy as np

from psisim.optics import pupils
from psisim.optics.pupil_field import wavefront_of

VORTEX_SAMPLING = 32


def _peak_of(propagator, flat: hcipy.Wavefront) -> float:
    return float(np.max(propagator.forward(flat).power))


def science_focal_grid(config) -> hcipy.Grid:
    """The science images' grid: ``focal_sampling`` pixels per lambda/D out to
    ``focal_field_lambda_d``, at the science wavelength."""
    return hcipy.make_focal_grid(
        config.focal_sampling,
        config.focal_field_lambda_d,
        spatial_resolution=config.science_wavelength / config.diameter,
    )


def unaberrated_peak(config, pupil_grid, aperture) -> float:
    """The share of the star's light in the unaberrated PSF's peak pixel: the unit of the
    science images (without building the coronagraph)."""
    flat = hcipy.Wavefront(aperture, config.science_wavelength)
    flat.total_power = 1
    return _peak_of(hcipy.FraunhoferPropagator(pupil_grid, science_focal_grid(config)), flat)


class ScienceCamera:
    """The science camera at the science wavelength: the non-coronagraphic PSF and the vortex
    coronagraph's image, on a focal grid of ``focal_sampling`` pixels per lambda/D out to
    ``focal_field_lambda_d``, in units of the unaberrated PSF's peak (see the module docstring).
    """

    def __init__(self, config, pupil_grid, aperture, lyot_stop=None):
        self.config = config
        self.pupil_grid, self.aperture = pupil_grid, aperture
        wavelength = config.science_wavelength
        self.focal_grid = science_focal_grid(config)
        self.propagator = hcipy.FraunhoferPropagator(pupil_grid, self.focal_grid)
        # q = 32 samples per lambda/D at the finest level: enough for charge 2 (HCIPy's own
        # guidance in MultiScaleCoronagraph; its default 1024 is for high charges).
        self.coronagraph = hcipy.VortexCoronagraph(pupil_grid, charge=2, q=VORTEX_SAMPLING)
        if lyot_stop is None:
            lyot_stop = pupils.lyot_stop(config, pupil_grid)
        self.lyot_stop = hcipy.Apodizer(lyot_stop)
        flat = hcipy.Wavefront(aperture, wavelength)
        flat.total_power = 1
        self._peak = _peak_of(self.propagator, flat)
        self.unaberrated_psf = self.psf_of_wavefront(flat)
        self.unaberrated_lyot_psf = (
            np.asarray(self.propagator.forward(self.lyot_stop.forward(flat)).power) / self._peak
        )

    def psf_of_wavefront(self, wavefront: hcipy.Wavefront) -> np.ndarray:
        """Non-coronagraphic image of a pupil wavefront, in units of the unaberrated peak."""
        return np.asarray(self.propagator.forward(wavefront).power) / self._peak

    def coronagraphic_of_wavefront(self, wavefront: hcipy.Wavefront) -> np.ndarray:
        """Image through the vortex and the Lyot stop, in units of the unaberrated PSF peak."""
        lyot = self.lyot_stop.forward(self.coronagraph.forward(wavefront))
        return np.asarray(self.propagator.forward(lyot).power) / self._peak

    def _wavefront(self, opd: np.ndarray) -> hcipy.Wavefront:
        return wavefront_of(self.aperture, self.pupil_grid, opd, self.config.science_wavelength)

    def psf(self, opd: np.ndarray) -> np.ndarray:
        """Non-coronagraphic image (flat) of a pupil wavefront error [m]."""
        return self.psf_of_wavefront(self._wavefront(opd))

    def coronagraphic(self, opd: np.ndarray) -> np.ndarray:
        """Coronagraphic image (flat) of a pupil wavefront error [m]."""
        return self.coronagraphic_of_wavefront(self._wavefront(opd))

    @property
    def shape(self) -> tuple[int, int]:
        return self.focal_grid.shape

    @property
    def pixel_lambda_d(self) -> float:
        return 1 / self.config.focal_sampling
