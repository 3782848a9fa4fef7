"""The AO error budget: each term by hand, its scaling laws, Marechal, the Keck comparison."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg

from psidesign.budget import static_aberrations, turbulence
from psidesign.budget.error_budget import compute_budget
from psidesign.definitions.documents import split_overrides
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psidesign.thermal.photometry import PHOTOMETRIC_BANDS

NM_PER_RAD_500 = 500 / (2 * math.pi)
CATALAN = 0.915965594177219


def _budget(name="psi-red", overrides=(), magnitude=None):
    system_overrides, scenario_overrides = split_overrides(overrides)
    system = load_system(name, system_overrides)
    return compute_budget(system, scenario_for(system, None, scenario_overrides), magnitude)


def _terms(budget):
    return {term.name: term.wfe_nm for term in budget.terms}


@pytest.fixture(scope="module")
def psi_red():
    return _budget()


def test_fitting_lies_between_the_ideal_mirror_and_the_simulated_one(psi_red):
    """The DM's own least-squares fit (`psidesign.budget.dm_fitting`) for PSI-Red: above the
    ideal square band's 45.7 nm, within 25% of psisim's breakdown on the TMT pupil (57.6 nm,
    `psisim breakdown --system psi-red --duration 1 --burn-in 0.2`), close to Hudgin's 50.3."""
    r0 = 0.98 * 500e-9 / (0.5 / 206264.806)
    assert psi_red.r0_500nm_m == pytest.approx(r0, rel=1e-6)
    ideal = math.sqrt(turbulence.square_band_residual_variance(r0, 80.0, 2.0)) * NM_PER_RAD_500
    fitting = _terms(psi_red)["DM fitting"]
    assert ideal < fitting < 57.6
    assert fitting == pytest.approx(57.6, rel=0.25)


def test_servo_lag_by_hand(psi_red):
    """Issue 19: the servo-lag term is the turbulence inside the DM's band through the
    integrator's exact rejection, integrated here by quadrature over the square band (wind along
    x at 10 m/s): 22 nm, against Greenwood's (f_G/f_3dB)^(5/3), 36 nm, which counts the spatial
    frequencies beyond the cut-off that the fitting term holds."""
    from scipy import integrate

    r0, fc, gain, rate = psi_red.r0_500nm_m, 1 / (2 * 0.25), 0.4, 1000.0

    def integrand(fy, fx):
        omega = 2 * math.pi * fx * 10 / rate
        left = (2 - 2 * math.cos(omega)) / (1 + (1 - gain) ** 2 - 2 * (1 - gain) * math.cos(omega))
        return 0.022896 * r0 ** (-5 / 3) * (fx**2 + fy**2 + 80.0**-2) ** (-11 / 6) * left

    variance, _ = integrate.dblquad(integrand, -fc, fc, -fc, fc, epsabs=1e-9)
    expected = math.sqrt(variance) * NM_PER_RAD_500
    assert _terms(psi_red)["servo-lag"] == pytest.approx(expected, rel=0.05)
    assert expected == pytest.approx(22.2, rel=0.05)
    a = 1 - gain  # Greenwood's, stated beside it: f_3dB of the integrator in closed form
    bandwidth = math.acos((a * a - 3) / (2 * a - 4)) * rate / (2 * math.pi)
    greenwood = math.sqrt((0.427 * 10 / r0 / bandwidth) ** (5 / 3)) * NM_PER_RAD_500
    formula = next(t for t in psi_red.terms if t.name == "servo-lag").formula
    assert f"would say {greenwood:.1f} nm" in formula and greenwood > 1.5 * expected


def test_photon_noise_by_hand(psi_red):
    """Issue 19: the pyramid's phase sensitivity (2/pi) f D / m saturates at 1 above
    f_s = (pi/2) m / D, so the noise is the slope sensor's below f_s and flat above it."""
    # H = 5 through pi 15^2 m^2, throughput 0.5, 1 ms; one sub-aperture of (30/156 m)^2.
    band = PHOTOMETRIC_BANDS["H"]
    area = math.pi * 15**2
    photons = 9.77e9 * 10 ** (-0.4 * 5) * band.width.value * area * 0.5 * 1e-3
    per_subaperture = photons * (30 / 156) ** 2 / area
    assert psi_red.photons_per_subaperture == pytest.approx(per_subaperture, rel=1e-9)
    sigma_g = math.pi**2 * 5 / (30 * math.sqrt(per_subaperture))
    # Integral of 1/min(f, f_s)^2 over the square band |fx|,|fy| < fc outside the disk |f| < 1/D,
    # f_s = (pi/2) 5 / 30 inside the band: 2 pi ln(f_s D) within the disk of radius f_s, and the
    # rest of the square's area over f_s^2.
    fc, f_s = 1 / (2 * 0.25), math.pi / 2 * 5 / 30
    integral = 2 * math.pi * math.log(f_s * 30) + ((2 * fc) ** 2 - math.pi * f_s**2) / f_s**2
    variance = 0.25 * sigma_g**2 * (30 / 156) ** 2 / (4 * math.pi**2) * integral  # rad^2 at H
    expected = math.sqrt(variance) * 1650 / (2 * math.pi)
    assert _terms(psi_red)["WFS photon noise"] == pytest.approx(expected, rel=0.03)
    assert expected == pytest.approx(4.4, abs=0.3)  # the slope regime's alone said 1.5


def test_static_terms_add_in_quadrature():
    extra = _budget("psi-red", ["budget.static={ncpa = '30 nm', calibration = '10 nm'}"])
    terms = _terms(extra)
    assert (terms["ncpa"], terms["calibration"]) == (30.0, 10.0)
    assert extra.total_wfe_nm**2 == pytest.approx(_budget().total_wfe_nm ** 2 + 30**2 + 10**2)


def test_tip_tilt_is_stated_as_excluded(psi_red):
    term = next(t for t in psi_red.terms if t.name == "tip/tilt")
    assert term.wfe_nm == 0 and "excluded" in term.formula


def test_total_and_strehl_by_marechal(psi_red):
    total = math.sqrt(sum(t.wfe_nm**2 for t in psi_red.terms))
    assert psi_red.total_wfe_nm == pytest.approx(total)
    assert psi_red.total_on_primary_nm == pytest.approx(total / 2)
    assert set(psi_red.strehl) == {1.65, 2.2}
    for wavelength_um, strehl in psi_red.strehl.items():
        assert strehl == pytest.approx(
            math.exp(-((2 * math.pi * total / (wavelength_um * 1e3)) ** 2))
        )


def test_fitting_scales_as_pitch_to_the_five_sixths():
    # Up to the outer scale and the pupil's lowest frequencies, which print through the finer
    # mirror's replicas more (measured 1.72 against 2^(5/6) = 1.78).
    coarse = _terms(_budget("psi-red", ["dm.actuators_across=60", "wfs.pupil_px=78"]))
    ratio = coarse["DM fitting"] / _terms(_budget())["DM fitting"]
    assert ratio == pytest.approx(2 ** (5 / 6), rel=0.05)


def test_servo_lag_grows_as_the_wind_while_the_band_is_slow_for_the_loop():
    """Under frozen flow the corrected band reaches only v / (2d): while that is well below the
    loop's bandwidth, |E|^2 ~ (2 pi f / (g F))^2 and the servo-lag error grows as v (Greenwood's
    formula, counting all frequencies, would say v^(5/6)), and falls as 1 / F."""
    values = [
        _terms(_budget("psi-red", [f"scenario.atmosphere.wind_speed={v} m/s"]))["servo-lag"]
        for v in (1, 2)
    ]
    assert values[1] / values[0] == pytest.approx(2, rel=0.02)
    faster = _terms(
        _budget("psi-red", ["scenario.atmosphere.wind_speed=1 m/s", "loop.frame_rate=2 kHz"])
    )
    assert values[0] / faster["servo-lag"] == pytest.approx(2, rel=0.02)


SMALL_KECK_IN_WIND = [
    "dm.actuators_across=16",
    "wfs.pupil_px=32",
    "scenario.atmosphere.wind_speed=30 m/s",
    "loop.controller=predictive",
]


def test_a_predictors_servo_lag_falls_with_its_history_far_below_the_integrators():
    """Under frozen flow a longer history predicts better (`psidesign.budget.prediction`);
    measured for Keck II at 16 actuators in a 30 m/s wind: 64.0 nm for the integrator, 2.8 nm
    for the predictor of 8 frames."""
    integrator = _terms(_budget("keck2", SMALL_KECK_IN_WIND[:-1]))
    lags = [
        _terms(_budget("keck2", [*SMALL_KECK_IN_WIND, f"loop.predictor.history={history}"]))
        for history in (1, 2, 8)
    ]
    servo = [terms["servo-lag"] for terms in lags]
    assert servo[0] > servo[1] > servo[2]
    assert servo[2] < integrator["servo-lag"] / 10
    assert lags[2]["DM fitting"] == integrator["DM fitting"]  # the band the DM holds is the same


def test_noise_falls_as_the_square_root_of_the_flux():
    bright, faint = _budget(magnitude=5.0), _budget(magnitude=7.5)  # 10 times fainter
    ratio = _terms(faint)["WFS photon noise"] / _terms(bright)["WFS photon noise"]
    assert ratio == pytest.approx(math.sqrt(10), rel=1e-9)


def test_aliasing_scales_with_r0_like_turbulence():
    # With L0 -> infinity every aliased spectrum is proportional to r0^(-5/3): nm ~ r0^(-5/6).
    kolmogorov = "scenario.atmosphere.outer_scale=1e12 m"
    good = _terms(_budget("psi-red", [kolmogorov, "scenario.atmosphere.seeing=0.5 arcsec"]))
    bad = _terms(_budget("psi-red", [kolmogorov, "scenario.atmosphere.seeing=1.0 arcsec"]))
    assert bad["WFS aliasing"] / good["WFS aliasing"] == pytest.approx(2 ** (5 / 6), rel=1e-9)
    assert 0 < good["WFS aliasing"] < good["DM fitting"]


def test_contrast_beyond_the_control_radius_is_the_uncorrected_halo(psi_red):
    # Beyond the corners of the square control region (60 sqrt 2 = 85 lambda/D) the residual is
    # the turbulence itself, C = W(s/D) (2 pi / lambda)^2 / A, and the print-through of the
    # mirror's actuator grid there (`psidesign.budget.dm_fitting`: 11% more at 90 lambda/D).
    index = int(np.nonzero(psi_red.separation_lambda_d == 90)[0][0])
    frequency = 90 / 30
    psd_nm2 = turbulence.phase_psd(frequency, psi_red.r0_500nm_m, 80.0) * NM_PER_RAD_500**2
    expected = psd_nm2 * (2 * math.pi / 2200) ** 2 / (math.pi * 15**2)
    assert expected < psi_red.contrast[index] < 1.2 * expected
    # Inside the control radius the AO digs the halo far below the uncorrected level.
    inside = int(np.nonzero(psi_red.separation_lambda_d == 10)[0][0])
    uncorrected = turbulence.phase_psd(10 / 30, psi_red.r0_500nm_m, 80.0) * NM_PER_RAD_500**2
    assert psi_red.contrast[inside] < 0.1 * uncorrected * (2 * math.pi / 2200) ** 2 / (
        math.pi * 15**2
    )


def test_segment_pistons_raise_the_contrast():
    with_piston = _budget("psi-red", ["scenario.aberrations.segment_piston_rms_on_primary=120 nm"])
    assert np.all(with_piston.contrast > _budget().contrast)


def test_keck_budget_beside_the_published_estimate(run_cli):
    result = run_cli("psidesign", "budget", "--system", "keck2")
    assert result.returncode == 0, result.stderr
    assert "published total" in result.stdout and "230" in result.stdout
    document = json.loads(
        run_cli("psidesign", "budget", "--system", "keck2", "--format", "json").stdout
    )
    assert document["reference_total_wfe_nm"] == 230.0
    assert document["total_wfe_nm"] == pytest.approx(
        math.sqrt(sum(t["wfe_nm"] ** 2 for t in document["terms"]))
    )
    assert set(document["strehl"]) == {"1.65", "3.776"}
    assert {"separation_lambda_d", "contrast"} == set(document["contrast_curve"][0])
    assert document["r0_500nm_m"] == pytest.approx(0.1531, rel=1e-3)


def test_magnitude_option(run_cli):
    faint = json.loads(
        run_cli("psidesign", "budget", "--magnitude", "10", "--format", "json").stdout
    )
    bright = json.loads(run_cli("psidesign", "budget", "--format", "json").stdout)
    noise = {
        d["guide_star_magnitude"]: next(
            t["wfe_nm"] for t in d["terms"] if t["name"] == "WFS photon noise"
        )
        for d in (faint, bright)
    }
    assert noise[10.0] == pytest.approx(noise[5.0] * 10, rel=1e-9)  # 5 mag: 100x fewer photons


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "loop.frame_rate=0 Hz"], "expected a positive frequency"),
        (["--set", "loop.gain=2.5"], "unstable"),
        (["--set", "scenario.aberrations.segment_piston_rms_on_primary=-5 nm"], "0 or more"),
        (["--set", "budget.static={ncpa = '-3 nm'}"], "0 or more"),
        (["--set", "scenario.atmosphere.wind_speed=10 km"], "expected a speed"),
        (["--magnitude", "nan"], "not a finite number"),
        (["--system", "mirao"], "no default_scenario"),
        (["--system", "mirao", "--scenario", "psi-red-demo"], "an error budget needs"),
        (["--scenario", "no-such-scenario"], "unknown scenario"),
        (["--set", "scenario.atmosphere.colour=red"], "unknown key"),
    ],
)
def test_bad_input(run_cli, args, message):
    result = run_cli("psidesign", "budget", *args)
    assert result.returncode == 2
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_unstable_loop_in_the_library():
    with pytest.raises(DesignError, match="unstable"):
        _budget("psi-red", ["loop.delay_frames=3", "loop.gain=0.9"])


def test_band_fraction_of_sinc_squared_is_the_closed_form():
    # Integral of sinc^2 over (-u, u) = (2 / pi) (Si(2 pi u) - sin^2(pi u) / (pi u)).
    from scipy.special import sici

    for u in (0.3, 1.6, 2.4, 7.0):
        closed = (
            2 / math.pi * (sici(2 * math.pi * u)[0] - math.sin(math.pi * u) ** 2 / (math.pi * u))
        )
        assert static_aberrations.sinc2_band_fraction(u) == pytest.approx(closed, rel=1e-6)


def _least_squares_residual_nm(engine_parts, wavefront):
    """RMS [nm] of a wavefront [m] over the pupil after its least-squares fit by the DM."""
    aperture, influence = engine_parts
    inside = np.asarray(aperture) > 0.5
    matrix = scipy.sparse.csc_matrix(influence)[inside]
    target = np.asarray(wavefront)[inside]
    normal = (matrix.T @ matrix).tocsc()
    fit = matrix @ scipy.sparse.linalg.spsolve(normal, matrix.T @ target)
    return float(np.std(target - fit) * 1e9)


def _keck_dm(actuators, pupil_px):
    from psisim.optics import pupils
    from psisim.optics.deformable_mirror import make_deformable_mirror

    config = SimpleNamespace(
        aperture="keck",
        diameter=10.95,
        actuators_across=actuators,
        optics_px=pupil_px,
        dm_coupling=0.15,
    )
    grid = pupils.make_pupil_grid(config)
    aperture = pupils.telescope_aperture(config, grid)
    dm = make_deformable_mirror(config, grid, aperture)
    return config, grid, aperture, dm.influence_functions.transformation_matrix


def test_keck_segment_piston_term_is_what_the_dm_fit_leaves():
    """Issue 17: the budget counted all 240 nm of Keck II's pistons as uncorrected. The term is
    now the part of their spectrum outside the DM's band, on segments of the pupil's own area
    (issue 30: HCIPy's 1.8 m hexagons, 2.10 m^2, not the circle's area over 36, 2.62), their
    own spectrum (as squares of that area: 93.5 nm): 85.0 nm.
    Psisim's own pistons projected on its 21 x 21 Gaussian influence functions over the
    segmented pupil (160 px, 0.07 m pixels, five draws) leave 69 nm; the band-limited model is
    the upper of the two (the simulation's pupil resolves the segments' edges poorly: it sees less
    of them at coarser sampling, the validation page; and a Gaussian mirror bends across a
    segment edge a little faster than its band), within 30%."""
    from psisim.disturbances.aberrations import segment_pistons
    from psisim.optics import pupils

    area = load_system("keck2").telescope.segment_area
    assert area == pytest.approx(3 * math.sqrt(3) / 8 * 1.8**2)
    term = static_aberrations.segment_piston_residual(240, area, 10.95 / 21, 1.8)
    assert 80 < term < 100  # far below the 240 nm the pistons put in
    assert _terms(_budget("keck2"))["segment piston (static)"] > term  # and what is aliased
    config, grid, aperture, influence = _keck_dm(21, 160)
    segments = pupils.segment_matrix(config, grid)
    visible = np.asarray(segments.sum(axis=0)).ravel() > 0  # 36 of HCIPy's 37
    residuals = [
        _least_squares_residual_nm(
            (aperture, influence),
            2 * (segments @ segment_pistons(37, 120e-9, np.random.default_rng(seed), visible)),
        )
        for seed in range(5)
    ]
    assert 0.7 * term < np.mean(residuals) < term


@pytest.mark.parametrize("exponent", [-2, -3])
def test_power_law_screen_term_is_what_the_dm_fit_leaves(exponent):
    """A 3000 nm peak-to-valley power-law screen on a small Keck II (12 actuators, 24 px): the
    budget's term against the least-squares fit of psisim's own screens by psisim's DM over the
    segmented pupil, mean of eight draws, within 20%."""
    from psisim.disturbances.aberrations import power_law_screen

    aberration = [
        "dm.actuators_across=12",
        "wfs.pupil_px=24",
        "scenario.aberrations.phase_peak_to_valley=3000 nm",
        f"scenario.aberrations.phase_psd_exponent={exponent}",
    ]
    term = _terms(_budget("keck2", aberration))["power-law phase screen (static)"]
    _, _, aperture, influence = _keck_dm(12, 24)
    inside = np.asarray(aperture) > 0.5
    rng = np.random.default_rng(3)
    residuals = []
    for _ in range(8):
        screen = power_law_screen((24, 24), exponent, rng).ravel()
        screen = (screen - screen[inside].mean()) * 3000e-9 / np.ptp(screen[inside])
        residuals.append(_least_squares_residual_nm((aperture, influence), screen))
    assert np.mean(residuals) == pytest.approx(term, rel=0.2)


def test_tip_tilt_kept_counts_the_turbulence_tilt_as_an_upper_bound():
    """Issue 18: kept in the turbulence, tip/tilt is no longer 'inside the servo-lag term' (a 3 s
    psisim run of Keck II leaves 140-400 nm of it): the budget counts the turbulence's own, both
    axes of Noll's Z-tilt, and says it is an upper bound."""
    kept = _budget("keck2", ["scenario.atmosphere.tip_tilt_removed=false"])
    term = next(t for t in kept.terms if t.name == "tip/tilt")
    per_axis = turbulence.tilt_variance(10.95, kept.r0_500nm_m, 80.0)
    assert term.wfe_nm == pytest.approx(math.sqrt(2 * per_axis) * NM_PER_RAD_500, rel=1e-9)
    assert 1300 < term.wfe_nm < 1600 and "upper bound" in term.formula
    # On the sky per axis: the plane 2 a x / R tilts the wavefront by 4 a / D radians of phase
    # per metre, lambda / (2 pi) of it an angle: 77 mas at 0.66 arcsec seeing and L0 = 80 m.
    mas = math.sqrt(per_axis) * 4 / 10.95 * 500e-9 / (2 * math.pi) * 206264806.2
    assert f"{mas:.0f} mas RMS per axis" in term.formula and 70 < mas < 85


def test_tip_tilt_kept_with_a_tip_tilt_loop_is_what_its_rejection_leaves():
    kept = ["scenario.atmosphere.tip_tilt_removed=false", "tip_tilt.gain=0.5"]
    term = next(t for t in _budget("keck2", kept).terms if t.name == "tip/tilt")
    assert 1 < term.wfe_nm < 20 and "through the tip/tilt loop's rejection" in term.formula
    faster = next(
        t for t in _budget("keck2", [*kept[:1], "tip_tilt.gain=0.8"]).terms if t.name == "tip/tilt"
    )
    assert faster.wfe_nm < term.wfe_nm
    with pytest.raises(DesignError, match=r"\[tip_tilt\]"):
        _budget("keck2", [*kept[:1], "tip_tilt.gain=3"])  # an unstable integrator


def test_the_hexagons_transform_is_the_sampled_hexagons():
    """`hexagon_transform` (Lee & Mittra's polygon formula) against the FFT of a hexagon sampled
    at 1/128 of its size (corners on the x axis, as HCIPy's segments), to the sampling's 0.5%,
    and its area at f = 0."""
    size, samples, spacing = 1.44, 1024, 1.44 / 128
    axis = (np.arange(samples) - samples / 2) * spacing
    x, y = np.meshgrid(axis, axis)
    radius = size / 2
    inside = (np.abs(y) <= math.sqrt(3) / 2 * radius) & (
        math.sqrt(3) * np.abs(x) + np.abs(y) <= math.sqrt(3) * radius
    )
    sampled = np.fft.fftshift(np.fft.fft2(np.fft.ifftshift(inside.astype(float)))) * spacing**2
    frequencies = np.fft.fftshift(np.fft.fftfreq(samples, spacing))
    area = 3 * math.sqrt(3) / 8 * size**2
    assert static_aberrations.hexagon_transform(0.0, 0.0, size) == pytest.approx(area)
    for i, j in [(3, 0), (0, 3), (5, 7), (-4, 2), (40, -25)]:
        expected = sampled[samples // 2 + j, samples // 2 + i].real
        value = static_aberrations.hexagon_transform(
            frequencies[samples // 2 + i], frequencies[samples // 2 + j], size
        )
        assert value == pytest.approx(expected, abs=0.005 * area)


def test_square_segments_numerically_are_the_analytic_band_fraction():
    """Without a segment size the pistons' band share, integrated numerically, is the square's
    analytic F(a / (2d))^2; hexagons of the same area leave less outside the band (their
    spectrum is rounder)."""
    area, pitch = 1.35, 0.25
    numeric = static_aberrations.segment_piston_residual(240, area, pitch)
    fraction = static_aberrations.sinc2_band_fraction(math.sqrt(area) / (2 * pitch)) ** 2
    assert numeric == pytest.approx(240 * math.sqrt(1 - fraction), rel=1e-4)
    size = math.sqrt(area / (3 * math.sqrt(3) / 8))
    assert static_aberrations.segment_piston_residual(240, area, pitch, size) < 0.95 * numeric
