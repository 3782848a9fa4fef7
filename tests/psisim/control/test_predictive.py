"""Predictive control: the local predictor under frozen flow, the controller's fallbacks and
checkpoints, and the servo-lag it removes from a closed loop against the integrator."""

import itertools

import numpy as np
import pytest

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psisim.config import simulation_config
from psisim.control.predictive import DIVERGENCE, LocalPredictor, PredictiveController

GRID = 20


def _positions():
    x, y = np.meshgrid(np.arange(GRID), np.arange(GRID))
    return np.column_stack([x.ravel(), y.ravel()]).astype(float)


def _frozen_flow(frames: int, speed=(0.06, 0.02), seed=1, noise=1e-4) -> np.ndarray:
    """A von Karman-like screen (60 plane waves, amplitudes as k^(-11/6)) moving ``speed``
    pitches a frame, sampled at the actuators, with white noise of ``noise`` of its RMS."""
    rng = np.random.default_rng(seed)
    k = rng.normal(0, 0.35, (60, 2))
    phase = rng.uniform(0, 2 * np.pi, 60)
    amplitude = np.maximum(np.hypot(*k.T), 0.05) ** (-11 / 6)
    positions, velocity = _positions(), np.asarray(speed)
    series = np.array(
        [
            (amplitude * np.cos((positions - velocity * t) @ k.T + phase)).sum(-1)
            for t in range(frames)
        ]
    )
    return series + rng.normal(0, noise * series.std(), series.shape)


def test_under_frozen_flow_the_prediction_error_falls_with_the_history():
    series = _frozen_flow(600)
    ratios = []
    for history in (1, 2, 4, 8):
        predictor = LocalPredictor(_positions(), 1.5, history, horizon=2, regularisation=1e-9)
        predictor.fit(series[:400])
        predicted, persistence = predictor.error(series[400:])  # frames it was not fitted on
        ratios.append(predicted / persistence)
    assert all(later < earlier for earlier, later in itertools.pairwise(ratios))
    assert ratios[-1] < 0.1  # the shift of 0.13 pitch in two frames, interpolated


def test_an_unfitted_predictor_is_persistence():
    series = _frozen_flow(50)
    predictor = LocalPredictor(_positions(), 1.0, 3, horizon=1)
    assert np.array_equal(predictor.predict(series[:10]), series[9])


class _Identity:
    """A reconstructor that gives back the measurements (the residual in commands)."""

    shape = (GRID * GRID, GRID * GRID)

    def __matmul__(self, vector):
        return np.asarray(vector, float)


def _controller(training=60):
    predictor = LocalPredictor(_positions(), 1.0, 4, horizon=1)
    return PredictiveController(
        _Identity(), 0.4, 1.0, 1, lambda c: c, predictor, training, 1000, training
    )


def _drive(controller, turbulence):
    """Close the toy loop: the residual's command is how much the commands exceed the
    turbulence (what R s measures)."""
    for frame in turbulence:
        controller.measure({"pyramid": controller.commands - frame})
        controller.advance()


def test_the_controller_predicts_after_training_and_stops_on_a_divergence():
    controller, series = _controller(), _frozen_flow(200)
    _drive(controller, series[:59])
    assert not controller.predicting  # the integrator until the training is done
    _drive(controller, series[59:120])
    assert controller.predicting and controller.fits[0][3]
    # Its commands follow the turbulence closer than an integrator's would.
    residual = series[120] - controller.commands
    assert np.sqrt(np.mean(residual**2)) < np.sqrt(np.mean((series[120] - series[119]) ** 2))
    jump = series[121] + 10 * DIVERGENCE * series.std()
    controller.measure({"pyramid": controller.commands - jump})
    assert not controller.predicting


def test_a_restored_controller_goes_on_as_the_first():
    first, series = _controller(), _frozen_flow(150)
    _drive(first, series[:100])
    second = _controller()
    second.restore(first.state())
    _drive(first, series[100:])
    _drive(second, series[100:])
    assert np.array_equal(first.commands, second.commands)


def _keck(*overrides):
    system = load_system("keck2", overrides)
    return simulation_config(system, scenario_for(system, None))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["control.modal_gains=optimised"], "takes neither"),
        (["loop.leak=0.01"], "takes neither"),
        (["loop.predictor.window=0.01 s"], "too short to learn"),
    ],
)
def test_a_predictor_it_cannot_run_is_refused(overrides, message):
    with pytest.raises(DesignError, match=message):
        _keck("loop.controller=predictive", *overrides)


SMALL = ["dm.actuators_across=16", "wfs.pupil_px=32", "wfs.modulation_steps=12"]
FAST_WIND = ["aberrations.segment_piston_rms_on_primary=1 nm", "atmosphere.wind_speed=30 m/s"]


@pytest.mark.slow
def test_predictive_control_removes_most_of_the_integrators_servo_lag(tmp_path):
    """Keck II scaled down (16 actuators) in a 30 m/s wind, where the integrator's lag is its
    largest loop error, the same seed for both: measured 61 nm of servo-lag for the
    integrator and 2 nm for the predictor (1.5 s, the last 0.7 s), and 158 nm against 141 of
    residual (AMD EPYC). Over seeds 1, 2, 3 and 2020 the integrator's servo-lag was 56-65 nm
    and the predictor's 1.6-2.1 (27x at the least), the residuals 157-163 and 141-143 nm (14
    nm apart at the least, each spread over 6). Asserted, well inside that: at least 2x less
    servo-lag and a lower residual. The budget's model of the predictor
    (`psidesign.budget.prediction`) says 2.8 nm, 1.3-1.7x the measured over those seeds, and
    its integrator's 64.0 nm: both asserted within 3x."""
    from psidesign.budget.error_budget import compute_budget
    from psisim.control.calibration import CalibrationStore
    from psisim.engines import fast
    from psisim.studies.breakdown import breakdown

    store = CalibrationStore(tmp_path)
    terms, budgeted = {}, {}
    for controller in ("integrator", "predictive"):
        system = load_system(
            "keck2",
            [
                *SMALL,
                f"loop.controller={controller}",
                "loop.predictor.training=0.6 s",
                "loop.predictor.window=0.6 s",
            ],
        )
        scenario = scenario_for(system, None, FAST_WIND)
        config = simulation_config(system, scenario, duration=1.5)
        terms[controller] = breakdown(config, store, fast.KIND, config.steps, 800)
        budgeted[controller] = {
            term.name: term.wfe_nm for term in compute_budget(system, scenario).terms
        }
    integrator, predictive = terms["integrator"], terms["predictive"]
    assert predictive["servo_lag_nm"] < integrator["servo_lag_nm"] / 2
    assert predictive["simulated_nm"] < integrator["simulated_nm"]
    for controller, simulated in terms.items():  # the integrator's: 64.0 nm against 56-65
        assert 1 / 3 < budgeted[controller]["servo-lag"] / simulated["servo_lag_nm"] < 3


def test_bench_times_the_prediction_and_states_the_fit_it_shares_out(run_cli):
    """`psisim bench` with the predictive controller: its loop predicts from the first timed
    step (the integrator would cost less), and the fit, once a refresh, is stated a step."""
    import json

    result = run_cli(
        "psisim",
        "bench",
        "--system",
        "keck2",
        *(f"--set={s}" for s in SMALL),
        "--set=loop.controller=predictive",
        "--steps",
        "2",
        "--format",
        "json",
    )
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["predictor_fit_s"] > 0
    assert document["predictor_refresh_frames"] == 5000  # the default 5 s at 1 kHz
    assert document["predictor_fit_per_step_s"] == pytest.approx(document["predictor_fit_s"] / 5000)


def test_a_primed_controller_predicts_from_its_first_frame():
    from psisim.engines import fast
    from psisim.studies.bench import prime_predictors, time_steps

    system = load_system("keck2", [*SMALL, "loop.controller=predictive"])
    config = simulation_config(system, scenario_for(system, None), duration=0.01)
    loop = fast.build(config, None, calibrated=False)
    controller = loop.controllers[0]
    assert prime_predictors(loop) is not None and controller.predicting
    time_steps(loop, config.steps_per_second, 3)
    assert controller.predicting and controller.fits == []  # no refresh, no fallback
