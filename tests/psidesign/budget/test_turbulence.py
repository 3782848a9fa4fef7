"""Turbulence and the integrator loop against analytic results."""

import math

import astropy.units as u
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from psidesign.budget import control_loop, turbulence
from psidesign.errors import DesignError


def test_fried_parameter_from_seeing():
    assert turbulence.fried_parameter(0.5 * u.arcsec).to_value(u.m) == pytest.approx(0.2021, 1e-3)
    assert turbulence.fried_parameter(0.66 * u.arcsec).to_value(u.m) == pytest.approx(0.1531, 1e-3)
    r0_h = turbulence.fried_parameter(0.5 * u.arcsec, 1.65 * u.um)
    assert (r0_h / turbulence.fried_parameter(0.5 * u.arcsec)).to_value(u.one) == pytest.approx(
        3.3 ** (6 / 5)
    )


def test_kolmogorov_coefficient():
    assert turbulence.PHASE_PSD_COEFFICIENT == pytest.approx(0.022896, abs=2e-6)


def _radial_integral(r0, outer_scale, f_min, f_max):
    f = np.geomspace(f_min, f_max, 200001)
    return np.trapezoid(turbulence.phase_psd(f, r0, outer_scale) * 2 * np.pi * f, f)


def test_kolmogorov_variance_beyond_a_cutoff():
    # The integral of 0.0229 r0^(-5/3) f^(-11/3) beyond f_c is 0.0229 2 pi (3/5) (f_c r0)^(-5/3):
    # for f_c = 1/(2d) this is 0.275 (d/r0)^(5/3), the ideal-corrector fitting coefficient.
    r0, d = 0.2, 0.25
    numeric = _radial_integral(r0, np.inf, 1 / (2 * d), 1e5)
    expected = turbulence.PHASE_PSD_COEFFICIENT * 2 * np.pi * 0.6 * (2 * d / r0) ** (5 / 3)
    assert numeric == pytest.approx(expected, rel=1e-4)
    assert expected / (d / r0) ** (5 / 3) == pytest.approx(0.2745, abs=1e-3)


def test_von_karman_total_variance_is_finite():
    # int_0^inf (f^2 + 1/L0^2)^(-11/6) 2 pi f df = 2 pi (3/5) L0^(5/3).
    r0, outer_scale = 0.15, 80.0
    numeric = _radial_integral(r0, outer_scale, 1e-7, 1e4)
    expected = turbulence.PHASE_PSD_COEFFICIENT * 2 * np.pi * 0.6 * (outer_scale / r0) ** (5 / 3)
    assert numeric == pytest.approx(expected, rel=1e-3)


def test_greenwood_frequency():
    assert turbulence.greenwood_frequency(0.2 * u.m, 10 * u.m / u.s).to_value(u.Hz) == (
        pytest.approx(21.35)
    )


def test_rejection_bandwidth_of_an_integrator_with_one_frame_delay():
    # |E|^2 = 1/2 where cos(w) = (a^2 - 3) / (2a - 4), a = 1 - g.
    for gain in (0.2, 0.4, 0.8):
        a = 1 - gain
        expected = math.acos((a * a - 3) / (2 * a - 4)) * 1000 / (2 * math.pi)
        assert control_loop.rejection_bandwidth(1000, gain, 1) == pytest.approx(expected, 1e-9)


@given(st.floats(0.01, 1.9))
def test_noise_gain_of_an_integrator_with_one_frame_delay(gain):
    assert control_loop.noise_gain(1000, gain, 1) == pytest.approx(gain / (2 - gain), rel=1e-6)


def test_rejection_and_noise_transfer_add_up():
    f = np.linspace(1, 499, 50)
    e = np.sqrt(control_loop.rejection(f, 1000, 0.4, 2))
    n = np.sqrt(control_loop.noise_transfer(f, 1000, 0.4, 2))
    # E + N = 1 as complex numbers, so | |E| - |N| | <= 1 <= |E| + |N|.
    assert np.all(e + n >= 1 - 1e-12) and np.all(np.abs(e - n) <= 1 + 1e-12)


@pytest.mark.parametrize(
    ("gain", "delay", "stable"),
    [(1.99, 1, True), (2.01, 1, False), (0.99, 2, True), (1.01, 2, False)],
)
def test_stability_limits(gain, delay, stable):
    if stable:
        control_loop.check_stable(1000, gain, delay)
    else:
        with pytest.raises(DesignError, match="unstable"):
            control_loop.check_stable(1000, gain, delay)


def test_kolmogorov_tilt_variance_is_nolls():
    # Noll 1976: Delta_1 - Delta_3 = 1.0299 - 0.134 = 0.896 (D/r0)^(5/3) for tip and tilt, with
    # the spectrum's constant rounded to 0.023; with 0.022896 it is 0.448 x 0.022896 / 0.023.
    per_axis = turbulence.tilt_variance(10.0, 0.1, math.inf) / (10.0 / 0.1) ** (5 / 3)
    assert per_axis == pytest.approx(0.896 / 2 * 0.022896 / 0.023, rel=2e-3)


def test_a_finite_outer_scale_lowers_the_tilt_the_most_on_the_largest_pupil():
    keck = turbulence.tilt_variance(10.95, 0.153, 80.0) / turbulence.tilt_variance(
        10.95, 0.153, math.inf
    )
    tmt = turbulence.tilt_variance(30.0, 0.153, 80.0) / turbulence.tilt_variance(
        30.0, 0.153, math.inf
    )
    assert 0 < tmt < keck < 1


def test_tilt_of_fft_screens_is_the_formula():
    """Z-tilt of von Karman screens made by FFT (an independent route: the spectrum itself,
    filtered white noise on an 800 m grid, far larger than L0 = 80 m) over a 10.95 m pupil."""
    diameter, r0, outer_scale = 10.95, 0.153, 80.0
    n, size = 1024, 800.0
    step = size / n
    frequency = np.fft.fftfreq(n, step)
    radius = np.hypot(*np.meshgrid(frequency, frequency))
    amplitude = np.sqrt(turbulence.phase_psd(radius, r0, outer_scale)) / size * n * n
    amplitude[0, 0] = 0
    across = int(diameter / step) + 2
    axis = (np.arange(across) - (across - 1) / 2) * step
    x, y = np.meshgrid(axis, axis)
    inside = np.hypot(x, y) <= diameter / 2
    radius_m = diameter / 2
    plane = np.stack([np.ones(inside.sum()), 2 * x[inside] / radius_m, 2 * y[inside] / radius_m], 1)
    rng = np.random.default_rng(1)
    tilts = []
    for _ in range(8):
        noise = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
        screen = np.fft.ifft2(noise * amplitude).real
        for i in range(0, n - across, 4 * across):
            for j in range(0, n - across, 4 * across):
                fit = np.linalg.lstsq(plane, screen[i : i + across, j : j + across][inside])[0]
                tilts += [fit[1] ** 2, fit[2] ** 2]
    expected = turbulence.tilt_variance(diameter, r0, outer_scale)
    assert len(tilts) == 4096  # 2048 pupils, 50 m apart: not all independent at L0 = 80 m
    assert np.mean(tilts) == pytest.approx(expected, rel=0.1)


def test_tilt_left_by_a_loop_is_between_none_and_all():
    diameter, r0, outer_scale, layers = 10.95, 0.153, 80.0, [(0.6, 8.8, 0.0), (0.4, 0.0, 20.0)]
    both_axes = 2 * turbulence.tilt_variance(diameter, r0, outer_scale)
    unit = turbulence.tilt_residual_variance(
        diameter, r0, outer_scale, layers, lambda f: np.ones_like(f)
    )
    assert unit == pytest.approx(both_axes, rel=1e-9)

    def left(gain):
        return turbulence.tilt_residual_variance(
            diameter, r0, outer_scale, layers, lambda f: control_loop.rejection(f, 1000, gain, 1)
        )

    assert left(1e-5) == pytest.approx(both_axes, rel=0.1)  # a loop of ~0.002 Hz: almost all
    assert left(0.6) < left(0.3) < left(0.1) < 0.01 * both_axes


def test_an_ideal_square_band_mirror_leaves_kappa_0_23():
    """Issue 19: the fitting error's lower bound, the Kolmogorov spectrum outside the square band
    |fx|, |fy| < 1/(2d), by Cartesian quadrature between that square and one 30 times larger,
    the rest from self-similarity (outside a square of side s the variance scales as s^(-5/3)),
    against the closed radial form of `square_band_residual_variance`."""
    from scipy import integrate

    r0, d = 0.2, 0.25
    cutoff, outer = 1 / (2 * d), 30 / (2 * d)

    def psd(fy, fx):
        return turbulence.PHASE_PSD_COEFFICIENT * r0 ** (-5 / 3) * (fx**2 + fy**2) ** (-11 / 6)

    # Between the squares, by symmetry: 8 x the wedge 0 < fy < fx, cutoff < fx < outer.
    wedge, _ = integrate.dblquad(psd, cutoff, outer, 0, lambda fx: fx, epsabs=1e-12)
    kolmogorov = 8 * wedge / (1 - 30 ** (-5 / 3))
    closed = turbulence.square_band_residual_variance(r0, math.inf, cutoff)
    assert closed == pytest.approx(kolmogorov, rel=1e-4)
    assert closed / (d / r0) ** (5 / 3) == pytest.approx(0.231, abs=0.001)
    # A finite outer scale lowers it, by little at a DM's cut-off.
    assert turbulence.square_band_residual_variance(r0, 80.0, cutoff) < closed
