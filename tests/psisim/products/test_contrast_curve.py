"""The student-t corrected raw contrast curve (Mawet et al. 2014) on synthetic frames."""

import math

import numpy as np
import pytest

from psisim.products.contrast import (
    aperture_flux,
    aperture_stamp,
    contrast_curve,
    median_contrast,
    student_t_factor,
)


@pytest.mark.parametrize(("n", "expected"), [(6, 34.4), (12, 10.68), (62, 5.63)])
def test_student_t_factor_against_tabulated_values(n, expected):
    assert student_t_factor(n) == pytest.approx(expected, abs=0.01 * expected)


def test_student_t_factor_tends_to_five_sigma():
    assert student_t_factor(100000) == pytest.approx(5.0, abs=1e-3)
    with pytest.raises(ValueError):
        student_t_factor(1)


def test_aperture_stamp_covers_the_circle_area():
    rows, columns, fraction = aperture_stamp((64, 64), (31.3, 30.8), 4.0)
    assert fraction.sum() == pytest.approx(math.pi * 16, rel=2e-3)
    assert fraction.max() == 1.0 and fraction.min() == 0.0
    frame = np.zeros((64, 64))
    frame[rows, columns] = 1.0
    assert aperture_flux(frame, (31.3, 30.8), 4.0) == pytest.approx(math.pi * 16, rel=2e-3)


def test_white_noise_frame_against_the_analytic_contrast():
    # Independent Gaussian pixels of standard deviation s on a constant halo: an aperture's flux
    # has variance s^2 sum w^2 (w: the pixel fractions inside it, which depend on where the
    # aperture falls), so the curve is t_n s sqrt(<sum w^2>) / F; the constant halo does not
    # enter it. The std of n samples (ddof = 0, as VIP) is biased low by about 1 / (2n): < 1% here.
    rng = np.random.default_rng(4)
    fwhm, sigma_pixel, halo = 4.0, 1.0, 50.0
    frames = [halo + sigma_pixel * rng.normal(size=(257, 257)) for _ in range(24)]
    separations = np.array([40.0, 80.0, 110.0])
    stellar_flux = 1000.0
    curves = [contrast_curve(f, stellar_flux, fwhm, separations) for f in frames]
    n = curves[0].resolution_elements
    assert list(n) == [math.floor(2 * math.pi * r / fwhm) for r in separations]

    def aperture_variance(r, count):
        centres = [
            (128 + r * math.sin(a), 128 + r * math.cos(a)) for a in np.arange(count) * fwhm / r
        ]
        return np.mean([np.sum(aperture_stamp((257, 257), c, fwhm / 2)[2] ** 2) for c in centres])

    aperture_noise = sigma_pixel * np.sqrt(
        [aperture_variance(r, k) for r, k in zip(separations, n, strict=True)]
    )
    expected = aperture_noise * np.array([student_t_factor(k) for k in n]) / stellar_flux
    measured = np.mean([c.contrast for c in curves], axis=0)
    assert measured == pytest.approx(expected, rel=0.05)
    area = math.pi * (fwhm / 2) ** 2
    assert np.mean([c.mean for c in curves], axis=0) == pytest.approx(
        np.full(3, halo * area), rel=2e-3
    )


def test_the_student_t_correction_dominates_close_in():
    # The same noise at 1 and 10 FWHM: the threshold close in is 34.4 / 5.0 ... times higher.
    rng = np.random.default_rng(5)
    frame = rng.normal(size=(129, 129))
    curve = contrast_curve(frame, 1.0, 4.0, np.array([4.0, 40.0]))
    factors = curve.contrast / curve.noise
    assert factors[0] == pytest.approx(student_t_factor(6), rel=1e-12)
    assert factors[0] / factors[1] > 5


def test_median_and_spread_of_exposures():
    rng = np.random.default_rng(6)
    psf = np.zeros((64, 64))
    psf[32, 32] = 1.0  # all the star's flux in one pixel of the FWHM aperture
    exposures = np.array([s * rng.normal(size=(64, 64)) for s in (1.0, 3.0, 9.0, 27.0, 81.0)])
    result = median_contrast(exposures, psf, np.ones(5), 0.5, 0.01, 1.0)
    single = [
        contrast_curve(e, 1.0, 2.0, result.separation_lambda_d * 2).contrast for e in exposures
    ]
    assert result.median == pytest.approx(single[2])  # the median exposure's noise
    assert np.all(result.p16 < result.median) and np.all(result.median < result.p84)
    assert result.separation_arcsec == pytest.approx(result.separation_lambda_d * 0.02)
    document = result.to_dict()
    lengths = {len(document[key]) for key in document if key.startswith(("sep", "contrast"))}
    assert lengths == {len(result.separation_lambda_d)}
    assert document["n_exposures"] == 5 and document["exposure_s"] == 1.0


def test_the_mean_intensity_is_the_halo_over_the_companion_s_peak():
    """A halo falling as r^-3 (a Kolmogorov-like residual) over an off-axis PSF of peak 4,
    summed over 10 frames: the mean intensity at each separation is the halo there over 40,
    within what the annulus of 1 lambda/D averages of its curvature and pixels (3.3% at 10 px)."""
    y, x = np.indices((128, 128)) - 64
    radius = np.hypot(y, x)
    halo = 1e-3 * np.maximum(radius, 1.0) ** -3.0
    psf = np.zeros((128, 128))
    psf[64, 64] = 4.0
    result = median_contrast(10 * halo[None], psf, np.array([10]), 0.5, 0.01, 1.0)
    expected = 1e-3 * (result.separation_lambda_d * 2) ** -3.0 / 4
    far = result.separation_lambda_d >= 5
    assert result.halo_median[far] == pytest.approx(expected[far], rel=0.04)
    assert result.halo_at(10.0) == pytest.approx(1e-3 * 20.0**-3 / 4, rel=0.02)
