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


class CentroidSensor:
    """Reads tip/tilt angles [rad] with the photon noise of ``photons`` at ``wavelength`` [m]."""

    def __init__(self, wavelength: float, photons: float, diameter: float, rng):
        self.noise = centroid_noise(wavelength, photons, diameter)
        self.rng = rng

    def measure(self, angles: np.ndarray, noisy: bool = True) -> np.ndarray:
        """The reading of true angles [rad] (shape (2,)), with noise unless ``noisy`` is false."""
        if not noisy:
            return np.array(angles, dtype=float)
        return angles + self.rng.normal(scale=self.noise, size=2)
