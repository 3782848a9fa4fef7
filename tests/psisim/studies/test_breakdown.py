"""Issue 19: the simulation's own error breakdown (`psisim breakdown`), by variants of one run."""

import json

import numpy as np
import pytest

from psidesign.budget.error_budget import compute_budget
from psidesign.definitions.documents import split_overrides
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.cli import main
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore
from psisim.engines import fast
from psisim.studies.breakdown import DMFit

SMALL = ["dm.actuators_across=16", "wfs.pupil_px=32", "wfs.modulation_steps=12"]


def _definition(overrides):
    system_overrides, scenario_overrides = split_overrides(overrides)
    system = load_system("keck2", system_overrides)
    return system, scenario_for(system, None, scenario_overrides)


@pytest.mark.parametrize("coupling", [0.05, 0.15, 0.3])
def test_the_dm_fit_of_the_turbulence_is_the_budget_s_fitting_error(tmp_path, coupling):
    """Two least-squares fits of the same DM agree: psisim's own Gaussian influence functions
    fitted to psisim's own turbulence on Keck II's pupil (21 actuators, its optics sampling, 20
    screens 2 m apart) and the budget's Fourier-domain fit of an infinite mirror of the same
    influence (`psidesign.budget.dm_fitting`), within 7% at each coupling (measured 142 / 111 /
    105 nm against 138 / 112 / 108; Hudgin's kappa = 0.28 says 117 whatever the coupling, an
    ideal square-band mirror 106)."""
    system, scenario = _definition(
        ["scenario.atmosphere.wind_speed=20 m/s", f"dm.coupling={coupling}"]
    )
    loop = fast.build(
        simulation_config(system, scenario, 1.0), CalibrationStore(tmp_path), calibrated=False
    )
    fit = DMFit(loop.deformable_mirror.influence, loop.modes.weights)
    atmosphere = loop.disturbances["atmosphere"]
    variances = []
    for time in np.arange(0, 2.0, 0.1):
        left = fit.out_of_band(atmosphere.wavefront(time))
        variances.append(loop.modes.mean_square(left, removed=3))
    fitting = {t.name: t.wfe_nm for t in compute_budget(system, scenario).terms}["DM fitting"]
    assert np.sqrt(np.mean(variances)) * 1e9 == pytest.approx(fitting, rel=0.07)


def test_a_dm_fit_reproduces_what_the_dm_can_make(tmp_path):
    system, scenario = _definition(SMALL)
    loop = fast.build(
        simulation_config(system, scenario, 1.0), CalibrationStore(tmp_path), calibrated=False
    )
    influence = loop.deformable_mirror.influence
    fit = DMFit(influence, loop.modes.weights)
    commands = np.random.default_rng(1).normal(scale=50e-9, size=influence.shape[1])
    surface = influence @ commands
    inside = loop.modes.weights > 0
    assert np.allclose(fit.fit(surface)[inside], surface[inside], atol=1e-12)


@pytest.fixture(scope="module")
def small_breakdown(tmp_path_factory):
    calibration = tmp_path_factory.mktemp("calibration")
    args = ["breakdown", "--system", "keck2", "--duration", "0.4", "--burn-in", "0.1"]
    args += [f"--set={s}" for s in SMALL] + [
        "--format",
        "json",
        "--calibration-dir",
        str(calibration),
    ]
    return args


def test_the_breakdown_adds_up_to_the_run_and_stands_beside_the_budget(small_breakdown, capsys):
    """The five terms add in quadrature to the run's own residual: exactly when every variant
    does better without its error source (the differences telescope), not when a difference comes
    out negative and is reported as 0 (the sources interact), hence within 10%. Each term has the
    budget's value beside it under the issue's keys."""
    assert main(small_breakdown) == 0
    result = json.loads(capsys.readouterr().out)
    terms = ("fitting", "servo_lag", "aliasing", "noise", "other")
    for term in (*terms, "total"):
        assert result[f"{term}_nm"] >= 0 and result[f"budget_{term}_nm"] >= 0
    assert result["total_nm"] == pytest.approx(result["simulated_nm"], rel=0.1)
    quadrature = np.sqrt(sum(result[f"{t}_nm"] ** 2 for t in terms))
    assert result["total_nm"] == pytest.approx(quadrature)
    assert result["fitting_nm"] > result["noise_nm"]  # a bright star: noise is the least


@pytest.fixture(scope="module")
def breakdowns(tmp_path_factory):
    """Breakdowns of the small Keck II (0.5 s, 0.1 s burn-in, seed 1) in 20 m/s wind at gains
    0.2, 0.4 and 0.6, its screens frozen, and at H = 9 and 10.5 (four times fewer photons):
    about 75 s, one calibration."""
    import dataclasses

    from psisim.studies.breakdown import breakdown

    store = CalibrationStore(tmp_path_factory.mktemp("calibration"))

    def of(*overrides, frozen=False):
        system, scenario = _definition([*SMALL, *overrides])
        config = dataclasses.replace(simulation_config(system, scenario, 0.5), seed=1)
        if frozen:
            layers = tuple((share, 0.0, 0.0) for share, _, _ in config.layers)
            config = dataclasses.replace(config, layers=layers)
        return breakdown(config, store, fast.KIND, 500, 100)

    wind = "scenario.atmosphere.wind_speed=20 m/s"
    return {
        "frozen": of(wind, frozen=True),
        "gain 0.4": of(wind),
        "gain 0.2": of(wind, "loop.gain=0.2"),
        "gain 0.6": of(wind, "loop.gain=0.6"),
        "H 9": of("scenario.guide_star.magnitude=9"),
        "H 10.5": of("scenario.guide_star.magnitude=10.5"),
    }


def test_servo_lag_is_the_lag_alone(breakdowns):
    """Servo-lag is the run against itself settled at the same screens (issue 29): frozen
    screens give none (measured 0.0, 0.4 and 0.6 nm against 38-42 nm moving, seeds 1-3), and
    it grows as the gain falls (0.6, 0.4, 0.2: 24, 38, 76 nm; 25-27, 38-42, 75-84 over seeds
    1-3), where the fitting error stays the same."""
    moving = breakdowns["gain 0.4"]["servo_lag_nm"]
    assert breakdowns["frozen"]["servo_lag_nm"] < 0.1 * moving
    lags = [breakdowns[f"gain {g}"]["servo_lag_nm"] for g in ("0.6", "0.4", "0.2")]
    assert lags[0] < lags[1] < lags[2] and lags[2] > 2 * lags[0]
    fitting = {breakdowns[f"gain {g}"]["fitting_nm"] for g in ("0.6", "0.4", "0.2")}
    assert len(fitting) == 1  # the same screens


def test_photon_noise_scales_with_the_flux(breakdowns):
    """Four times fewer photons double the photon noise's term (measured 1.98, 1.92 and 2.26,
    seeds 1-3), the other terms unchanged (the same screens and loop without noise)."""
    bright, faint = breakdowns["H 9"], breakdowns["H 10.5"]
    assert faint["noise_nm"] / bright["noise_nm"] == pytest.approx(2.0, rel=0.2)
    for term in ("fitting_nm", "servo_lag_nm", "aliasing_nm", "other_nm"):
        assert faint[term] == pytest.approx(bright[term], rel=1e-9)


def test_a_burn_in_longer_than_the_run_is_refused(small_breakdown, capsys):
    args = [a if a != "0.1" else "0.5" for a in small_breakdown]
    assert main(args) == 2
    assert "--burn-in 0.5 s" in capsys.readouterr().err


def _breakdown_file(tmp_path, **changes):
    document = {"system": "keck2", "scenario": "keck-validation", "duration_s": 1.0}
    for index, term in enumerate(("fitting", "servo_lag", "aliasing", "noise", "other", "total")):
        document[f"{term}_nm"], document[f"budget_{term}_nm"] = 10.0 + index, 20.0 + index
    document["simulated_nm"] = 16.5
    document |= changes
    path = tmp_path / "breakdown.json"
    path.write_text(json.dumps({k: v for k, v in document.items() if v is not None}))
    return path


def test_the_report_shows_a_breakdown_beside_the_budget(tmp_path):
    from psidesign.cli import main as design

    out = tmp_path / "report.html"
    assert (
        design(
            [
                "report",
                "--system",
                "keck2",
                "--breakdown",
                str(_breakdown_file(tmp_path)),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    html = out.read_text()
    assert "Error breakdown of keck2 in keck-validation (1 s)" in html
    for value in ("10.0", "22.0", "16.5"):  # fitting simulated, aliasing budget, the run's own
        assert f">{value}<" in html
    # Beside them, the budget as its definition gives it today, its ratio to the simulated
    # term and its formula with its stated limit.
    system = load_system("keck2")
    today = {t.name: t for t in compute_budget(system, scenario_for(system, None)).terms}
    fitting = today["DM fitting"]
    assert f">{fitting.wfe_nm:.1f}<" in html and f">{fitting.wfe_nm / 10.0:.2f}<" in html
    assert "Its limit: the pupil&#39;s edges" in html


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"aliasing_nm": None}, "no aliasing_nm"), ({"system": "mirao"}, "a breakdown of mirao")],
)
def test_a_bad_breakdown_file_is_refused_and_nothing_written(tmp_path, capsys, changes, message):
    from psidesign.cli import main as design

    out = tmp_path / "report.html"
    path = _breakdown_file(tmp_path, **changes)
    assert design(["report", "--system", "keck2", "--breakdown", str(path), "--out", str(out)]) == 2
    assert message in capsys.readouterr().err and not out.exists()
