"""Telescope vibrations as the image's tip and tilt on the sky, a function of time.

Each disturbance is a sum of sinusoids with random phases, so its value at any time needs no state
(a resumed or segmented run gets the same motion): a pure line is one sinusoid of amplitude
sqrt(2) x its RMS; a damped line and each axis of a measured PSD are ``COMPONENTS`` sinusoids of
equal power at stratified random quantiles of the spectrum's cumulative power (the spectra of
`psidesign.budget.vibrations`, the ones the budget integrates), which reproduces the spectrum
ever more closely as components are added and has exactly its variance. Lines move the image
along their direction (tip and tilt together); a measured PSD's tip and tilt are independent.
"""

from __future__ import annotations

import numpy as np

from psidesign.budget.vibrations import line_spectrum
from psisim.optics.pupil_modes import RAD_TO_MAS

#: Sinusoids that represent one damped line or one axis of a measured spectrum.
COMPONENTS = 256


def _quantile_frequencies(frequency, psd, count, rng) -> np.ndarray:
    """``count`` frequencies at stratified random quantiles of the cumulative power of ``psd``."""
    cumulative = np.concatenate(([0.0], np.cumsum(np.diff(frequency) * (psd[1:] + psd[:-1]) / 2)))
    cumulative /= cumulative[-1]
    quantiles = (np.arange(count) + rng.uniform(size=count)) / count
    return np.interp(quantiles, cumulative, frequency)


class Vibrations:
    """The image motion of a configuration's vibrations.

    Parameters
    ----------
    lines : sequence of (frequency [Hz], rms [rad], direction [rad], damping)
        Vibration lines (damping 0: a pure sinusoid).
    spectrum : sequence of (frequency [Hz], tip PSD, tilt PSD) [rad^2/Hz]
        A tabulated PSD (empty: none).
    frame_rate : float
        The loop's [Hz]: the lines' spectra are drawn up to its Nyquist frequency.
    rng : numpy.random.Generator
        Draws the phases and frequencies, once.
    """

    def __init__(self, lines, spectrum, frame_rate: float, rng: np.random.Generator):
        nyquist = frame_rate / 2
        frequencies, amplitudes = [], []  # amplitudes: (tip, tilt) [rad on the sky]
        for frequency, rms, direction, damping in lines:
            along = np.array([np.cos(direction), np.sin(direction)])
            if damping > 0:
                f, psd = line_spectrum(frequency, damping, nyquist)
                frequencies.append(_quantile_frequencies(f, psd, COMPONENTS, rng))
                amplitudes.append(np.tile(rms * np.sqrt(2 / COMPONENTS) * along, (COMPONENTS, 1)))
            else:
                frequencies.append(np.array([frequency]))
                amplitudes.append(rms * np.sqrt(2) * along[None, :])
        if spectrum:
            f, *axes = (np.array(column) for column in zip(*spectrum, strict=True))
            for axis, psd in enumerate(axes):
                variance = np.trapezoid(psd, f)
                if variance <= 0:
                    continue
                frequencies.append(_quantile_frequencies(f, psd, COMPONENTS, rng))
                amplitude = np.zeros((COMPONENTS, 2))
                amplitude[:, axis] = np.sqrt(2 * variance / COMPONENTS)
                amplitudes.append(amplitude)
        self.frequencies = np.concatenate(frequencies) if frequencies else np.zeros(0)
        self.amplitudes = np.concatenate(amplitudes) if amplitudes else np.zeros((0, 2))
        self.phases = rng.uniform(0, 2 * np.pi, self.frequencies.size)

    @classmethod
    def of(cls, config, rng: np.random.Generator) -> Vibrations:
        """The vibrations of a `psisim.config.SimulationConfig`."""
        return cls(config.vibrations, config.vibration_spectrum, config.frame_rate, rng)

    def __bool__(self) -> bool:
        return self.frequencies.size > 0

    def tip_tilt(self, time) -> np.ndarray:
        """Tip and tilt of the image on the sky [rad] at ``time`` [s] (a scalar: shape (2,);
        times of shape (T,): (T, 2))."""
        time = np.asarray(time, dtype=float)
        argument = 2 * np.pi * np.multiply.outer(time, self.frequencies) + self.phases
        return np.sin(argument) @ self.amplitudes


class ImageMotion:
    """The vibrations as a wavefront: the tip and tilt modes with the coefficients that tilt the
    image by their angles on the sky.

    Parameters
    ----------
    vibrations : Vibrations
    modes : psisim.optics.pupil_modes.PupilModes
    """

    def __init__(self, vibrations: Vibrations, modes):
        self.vibrations, self.modes = vibrations, modes

    def angles(self, time) -> np.ndarray:
        """The image's tip and tilt on the sky [rad] at ``time`` [s]."""
        return self.vibrations.tip_tilt(time)

    def wavefront(self, time: float) -> np.ndarray:
        """The wavefront [m] of the image motion at ``time``."""
        return self.modes.wavefront_of_angles(self.vibrations.tip_tilt(time) * RAD_TO_MAS)
