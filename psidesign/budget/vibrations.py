"""Telescope vibrations: the spectrum of each line and what a tip/tilt loop leaves of them.

A vibration line of RMS a on the sky at f0 is either a pure sinusoid (damping 0) or the response
of a damped oscillator driven by white noise, the second-order model of telescope vibrations of
Meimon et al. 2010 (JOSA A 27, A122), whose one-sided PSD is

    S(f) = C / ((f0^2 - f^2)^2 + (2 zeta f0 f)^2),   with  int_0^inf S = 1 for C = 4 zeta f0^3 / pi,

of full width at half maximum ~ 2 zeta f0. A measured PSD (`psidesign.definitions.scenario.
VibrationSpectrum`) is taken as tabulated. Everything here is one axis at a time, in the angle
units it is given in; the simulation (`psisim.disturbances.vibrations`) synthesises its time series
from these same spectra, so the budget and the run see the same disturbance.
"""

from __future__ import annotations

import numpy as np

#: Frequency samples of a damped line's spectrum between 0 and the Nyquist frequency.
SPECTRUM_SAMPLES = 200_001


def line_spectrum(
    frequency: float, damping: float, nyquist: float
) -> tuple[np.ndarray, np.ndarray]:
    """The normalised one-sided PSD of a damped line at ``frequency`` [Hz] on a grid from 0 to
    ``nyquist`` [Hz]: (frequencies, PSD [1/Hz]), integrating to 1 over the grid (what lies beyond
    the Nyquist frequency, a fraction ~ damping f0 / nyquist, is given back to the band)."""
    if damping <= 0:
        raise ValueError("a pure line (damping 0) has no spectrum to sample: it is one sinusoid")
    f = np.linspace(0.0, nyquist, SPECTRUM_SAMPLES)
    psd = (
        4
        * damping
        * frequency**3
        / np.pi
        / ((frequency**2 - f**2) ** 2 + (2 * damping * frequency * f) ** 2)
    )
    return f, psd / np.trapezoid(psd, f)


def residual_variance(
    rms: float, frequency: float, damping: float, nyquist: float, rejection
) -> float:
    """The variance a loop of power rejection ``rejection(f)`` (|E(f)|^2) leaves of one line of RMS
    ``rms``: rms^2 |E(f0)|^2 for a pure line, the PSD through |E|^2 for a damped one."""
    if damping <= 0:
        return float(rms**2 * rejection(frequency))
    f, psd = line_spectrum(frequency, damping, nyquist)
    return float(rms**2 * np.trapezoid(psd * rejection(f), f))


def spectrum_residual_variance(frequency: np.ndarray, psd: np.ndarray, rejection) -> float:
    """The variance a loop leaves of a tabulated one-sided PSD (trapezoids)."""
    return float(np.trapezoid(psd * rejection(frequency), frequency))
