"""A separate tip/tilt sensor: the centroid of a diffraction-limited full-aperture image.

Not imaged: its reading is the residual wavefront's tip and tilt as angles on the sky (each mode's
least-squares gradient, as the telemetry's ``tip_mas``/``tilt_mas``) plus the photon noise of the
centroid of a diffraction-limited spot of N photons, a phase difference across the aperture of
variance pi^2 / (2 N) (Rousset 1999, in Roddier (ed.), Adaptive Optics in Astronomy, chapter 5),
i.e. an angle of RMS lambda / (2 sqrt(2 N) D) per axis
(`psidesign.budget.tip_tilt_sensing.centroid_noise`, which the budget's noise term uses too).
"""

from __future__ import annotations

import numpy as np

from psidesign.budget.tip_tilt_sensing import centroid_noise
from psisim.optics.pupil_modes import RAD_TO_MAS


class CentroidSensor:
    """Reads the residual's tip/tilt [rad] with the photon noise of ``photons`` at
    ``wavelength`` [m] on a telescope of ``diameter`` [m]; ``modes`` (a
    `psisim.optics.pupil_modes.PupilModes`) give a wavefront's tip/tilt."""

    outputs = ("centroid",)

    def __init__(self, wavelength: float, photons: float, diameter: float, modes):
        self.noise = centroid_noise(wavelength, photons, diameter)
        self.modes = modes

    def measure(self, wavefront: np.ndarray, rng: np.random.Generator | None) -> dict:
        """The reading of a residual wavefront [m]: its tip and tilt on the sky [rad]."""
        return {"centroid": self.read(self.modes.tip_tilt_mas(wavefront) / RAD_TO_MAS, rng)}

    def read(self, angles: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The reading of true angles [rad] (shape (2,)), noiseless without ``rng``."""
        if rng is None:
            return np.array(angles, dtype=float)
        return angles + rng.normal(scale=self.noise, size=2)
