"""The photon noise of the two tip/tilt measurements, per axis, as angles on the sky, and the
wavefront error of an image motion.

- **The pyramid's mean slopes.** A modulated pyramid reads a tilt theta within its modulation
  radius alpha = m lambda / D as the slope (2 / pi) arcsin(theta / alpha) in every pupil pixel
  (Ragazzoni 1996, J. Mod. Opt. 43, 289; Verinaud 2004, Opt. Commun. 233, 27); photon noise gives
  each pixel's slope a variance 1 / n for its n photons, so the mean over the pupil has 1 / N for
  all N photons: an angle of RMS (pi / 2) alpha / sqrt(N). Tip/tilt is where this slope-regime
  response holds (within the modulation radius).
- **A separate sensor**, the centroid of a diffraction-limited full-aperture image of N photons: a
  phase difference across the aperture of variance pi^2 / (2 N) (Rousset 1999, in Roddier (ed.),
  Adaptive Optics in Astronomy, chapter 5), an angle of RMS lambda / (2 sqrt(2 N) D).
"""

from __future__ import annotations

import math

import astropy.units as u

from psidesign.thermal.photometry import PHOTOMETRIC_BANDS, photons_per_frame


def pyramid_tilt_noise(
    modulation_lambda_d: float, wavelength: float, photons: float, diameter: float
) -> float:
    """RMS per axis [rad on the sky] of the pyramid's mean slopes read as a tilt."""
    return math.pi / 2 * modulation_lambda_d * wavelength / diameter / math.sqrt(photons)


def centroid_noise(wavelength: float, photons: float, diameter: float) -> float:
    """RMS per axis [rad on the sky] of a diffraction-limited centroid of ``photons``."""
    return wavelength / (2 * math.sqrt(2 * photons) * diameter)


def tilt_wavefront_nm(angle_rms: float, diameter: float) -> float:
    """The wavefront error [nm] of an image motion of RMS ``angle_rms`` [rad on the sky]: a tilt
    theta across the pupil is the plane theta x, of RMS theta D / 4 over a disk."""
    return angle_rms * diameter / 4 * 1e9


def separate_sensor_photons(loop, magnitude: float, diameter: float, wfs_frame_rate) -> float:
    """Photons a separate tip/tilt sensor (a ``[tip_tilt]`` table) gets in one of its frames
    from a guide star of ``magnitude`` in its band, over the full aperture of ``diameter`` [m]."""
    area = math.pi / 4 * diameter**2 * u.m**2
    exposure = 1 / loop.frame_rate(wfs_frame_rate)
    return photons_per_frame(
        magnitude, PHOTOMETRIC_BANDS[loop.band], area, loop.throughput, exposure
    )
