"""Atmospheric turbulence: Fried parameter, von Karman phase spectrum, Greenwood frequency.

- r0 = 0.98 lambda / seeing (seeing as a FWHM at 500 nm), scaling as lambda^(6/5)
  (e.g. Hardy 1998, Adaptive Optics for Astronomical Telescopes, eq. 3.58 and 3.62).
- Phase power spectral density, von Karman form,
  W(f) = 0.0229 r0^(-5/3) (f^2 + 1/L0^2)^(-11/6)  [rad^2 m^2], f in cycles per metre
  (Kolmogorov for L0 -> infinity; the constant is
  (24/5 Gamma(6/5))^(5/6) Gamma(11/6)^2 / (2 pi^(11/3)) = 0.022896).
- Greenwood frequency of one frozen-flow layer, f_G = 0.427 v / r0 (Greenwood 1977, JOSA 67, 390).
- What an ideal mirror correcting the square band |fx|, |fy| < f_c exactly leaves: W outside the
  square. In polar coordinates the radial integral is closed, int_r^inf W f df
  = (3/5) 0.0229 r0^(-5/3) (r^2 + 1/L0^2)^(-5/6), leaving 8 int_0^(pi/4) of it at
  r = f_c / cos(theta): 0.231 (d/r0)^(5/3) for Kolmogorov turbulence and f_c = 1 / (2 d).
- Tilt of the turbulence over a circular pupil of diameter D, per axis: the Zernike (Z-) tilt,
  the coefficient a of the least-squares plane 2 a x / R, has the variance
  integral of W(f) |Q(f)|^2 d^2f with |Q|^2 = 16 (J_2(pi D f) / (pi D f))^2 cos^2(theta)
  (Noll 1976, JOSA 66, 207, eq. 8 and A5), 0.448 (D/r0)^(5/3) rad^2 for Kolmogorov turbulence
  (Noll's Delta_1 - Delta_3 = 1.0299 - 0.134 = 0.896 for the two axes); a finite L0 lowers it.
  Under frozen flow a spatial frequency f of a layer moving at v is a temporal frequency f . v,
  so what a tip/tilt loop leaves is the same integral of both axes (cos^2 + sin^2 = 1) weighted
  by the loop's rejection |E(f . v)|^2, averaged over the layers by their Cn^2 fractions.
"""

from __future__ import annotations

import math

import astropy.units as u
import numpy as np
import scipy.special

REFERENCE_WAVELENGTH = 500 * u.nm

#: Coefficient of the Kolmogorov phase spectrum, 0.022896.
PHASE_PSD_COEFFICIENT = (
    (24 / 5 * math.gamma(6 / 5)) ** (5 / 6) * math.gamma(11 / 6) ** 2 / (2 * math.pi ** (11 / 3))
)


def fried_parameter(
    seeing: u.Quantity, wavelength: u.Quantity = REFERENCE_WAVELENGTH
) -> u.Quantity:
    """r0 at ``wavelength`` from the seeing FWHM at 500 nm: 0.98 lambda / seeing, x lambda^(6/5).

    0.5 arcsec gives 0.202 m at 500 nm; 0.66 arcsec gives 0.153 m.
    """
    r0_reference = 0.98 * REFERENCE_WAVELENGTH / seeing.to(u.rad, u.dimensionless_angles())
    r0 = r0_reference.to(u.m, u.dimensionless_angles())
    return r0 * (wavelength / REFERENCE_WAVELENGTH).to_value(u.one) ** (6 / 5)


def phase_psd(frequency: np.ndarray, r0: float, outer_scale: float) -> np.ndarray:
    """Von Karman phase PSD in rad^2 m^2 at spatial frequencies in cycles/m (plain SI floats).

    The phase is at the wavelength ``r0`` is given for; ``outer_scale`` may be ``inf``.
    """
    frequency = np.asarray(frequency, dtype=float)
    return PHASE_PSD_COEFFICIENT * r0 ** (-5 / 3) * (frequency**2 + outer_scale**-2) ** (-11 / 6)


def greenwood_frequency(r0: u.Quantity, wind_speed: u.Quantity) -> u.Quantity:
    """Greenwood frequency of a single frozen-flow layer, 0.427 v / r0."""
    return (0.427 * wind_speed / r0).to(u.Hz)


def _tilt_integral(diameter: float, r0: float, outer_scale: float, left) -> float:
    """Both axes of the Zernike tilt's variance [rad^2 at r0's wavelength], the spectrum weighted
    by ``left(frequency [cycles/m])`` (the fraction of each spatial frequency left), integrated
    on a logarithmic grid of x = pi D f."""
    x = np.geomspace(1e-6, 200.0, 4001)
    frequency = x / (math.pi * diameter)
    filter_ = 16 * (scipy.special.jv(2, x) / x) ** 2
    integrand = phase_psd(frequency, r0, outer_scale) * filter_ * left(frequency)
    return float(np.trapezoid(integrand * 2 * math.pi * frequency**2, np.log(frequency)))


def tilt_variance(diameter: float, r0: float, outer_scale: float) -> float:
    """Variance of the Zernike tilt of the turbulence per axis [rad^2 at r0's wavelength] over a
    circular pupil of ``diameter`` [m], for von Karman turbulence (``outer_scale`` [m], may be
    ``inf``); see the module docstring."""
    return _tilt_integral(diameter, r0, outer_scale, np.ones_like) / 2


def tilt_residual_variance(
    diameter: float, r0: float, outer_scale: float, layers, rejection
) -> float:
    """Variance [rad^2 at r0's wavelength] of both axes of the Zernike tilt left by a tip/tilt
    loop of rejection ``rejection(temporal frequency [Hz])`` = |E|^2, for frozen-flow ``layers``
    of (Cn^2 fraction, vx, vy [m/s]); with ``rejection`` = 1, twice `tilt_variance`."""
    angle = np.linspace(0, 2 * math.pi, 256, endpoint=False)[None, :]

    def left(frequency):  # the rejection at f . v, averaged over directions and layers
        f = frequency[:, None]
        return sum(
            fraction * rejection(np.abs(f * (vx * np.cos(angle) + vy * np.sin(angle))))
            for fraction, vx, vy in layers
        ).mean(axis=1)

    return _tilt_integral(diameter, r0, outer_scale, left)


def square_band_residual_variance(r0: float, outer_scale: float, cutoff: float) -> float:
    """Phase variance [rad^2 at r0's wavelength] of the von Karman spectrum outside the square
    band |fx|, |fy| < ``cutoff`` [1/m]: what an ideal mirror of that band leaves (plain floats)."""
    import scipy.integrate

    coefficient = 3 / 5 * PHASE_PSD_COEFFICIENT * r0 ** (-5 / 3)

    def beyond(theta):
        return coefficient * ((cutoff / math.cos(theta)) ** 2 + outer_scale**-2) ** (-5 / 6)

    return 8 * scipy.integrate.quad(beyond, 0, math.pi / 4)[0]
