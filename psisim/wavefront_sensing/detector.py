"""The WFS detector: photons on its pixels -> the electrons read, background subtracted.

Photon noise only (the paper's simulation, and every configuration with the default detector):
Poisson counts of the photons. With a detector (a scenario's ``noise = "detector"``): the
quantum efficiency detects a share of the star's photons and of the background (sky and warm
optics, `psisim.config`), the dark current adds its electrons, all Poisson; an avalanche gain
with excess noise factor F multiplies the variance by F, drawn as a gamma distribution of n
detected electrons, mean n and variance (F - 1) n (so F n in all with the Poisson's, the APD's
mean-variance relation; Lanthermann et al. 2019, A&A 625, A38, model the gain's distribution in
that spirit); then Gaussian read noise, referred to the detected electrons. The mean background
and dark, known from calibration frames, are subtracted, as a WFS's dark and sky frames do.
"""

from __future__ import annotations

import numpy as np


class DetectorReadout:
    """Reads a frame of expected photons per pixel into electrons (see the module docstring).

    Parameters
    ----------
    quantum_efficiency : float
        Share of the photons detected.
    excess_noise_factor : float
        The avalanche gain's F (1: none).
    read_noise : float
        Electrons RMS per pixel and frame.
    background_photons : float
        Sky and warm-optics photons per pixel and frame.
    dark_electrons : float
        Dark-current electrons per pixel and frame.
    """

    def __init__(
        self,
        quantum_efficiency: float = 1.0,
        excess_noise_factor: float = 1.0,
        read_noise: float = 0.0,
        background_photons: float = 0.0,
        dark_electrons: float = 0.0,
    ):
        self.quantum_efficiency = quantum_efficiency
        self.excess_noise_factor = excess_noise_factor
        self.read_noise = read_noise
        #: Electrons per pixel and frame from the background and the dark current.
        self.mean_background = quantum_efficiency * background_photons + dark_electrons
        self.photon_only = (
            self.quantum_efficiency == 1
            and self.excess_noise_factor == 1
            and self.read_noise == 0
            and self.mean_background == 0
        )

    @classmethod
    def of(cls, config) -> DetectorReadout:
        """The WFS detector of a `psisim.config.SimulationConfig`."""
        return cls(
            config.wfs_quantum_efficiency,
            config.wfs_excess_noise_factor,
            config.wfs_read_noise,
            config.wfs_background_photons,
            config.wfs_dark_electrons,
        )

    def read(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Electrons read for the expected ``photons`` of the star per pixel, the mean background
        subtracted (float)."""
        if self.photon_only:  # the paper's photon noise, drawn as it always was
            return rng.poisson(photons).astype(float)
        electrons = rng.poisson(self.quantum_efficiency * photons + self.mean_background)
        electrons = electrons.astype(float)
        if self.excess_noise_factor > 1:
            excess = self.excess_noise_factor - 1
            electrons = rng.gamma(electrons / excess, excess)
        if self.read_noise > 0:
            electrons += rng.normal(0.0, self.read_noise, electrons.shape)
        return electrons - self.mean_background
