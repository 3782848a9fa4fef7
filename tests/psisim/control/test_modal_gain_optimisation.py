"""Gendron & Lena's modal gain optimisation against a time-domain replay of the integrator and
the limits it must reach: no gain for pure noise, more gain as the noise falls."""

import numpy as np
import pytest

from psisim.control.modal_gain_optimisation import GAINS, optimal_gains, pseudo_open_loop

RATE = 1000.0


def _turbulence(rng, frames, modes):
    """Slow modal sequences: random walks low-passed, like a frozen-flow mode's coefficient."""
    walk = np.cumsum(rng.normal(size=(frames + 200, modes)), axis=0)
    kernel = np.ones(20) / 20
    smooth = np.apply_along_axis(lambda x: np.convolve(x, kernel, "same"), 0, walk)
    return smooth[100:-100] - smooth[100:-100].mean(axis=0)


def _replay(sequence, gain, delay):
    """The integrator of gain ``gain`` run on a pseudo-open-loop ``sequence``: what it measures
    (turbulence and noise plus its command), frame by frame."""
    commands = np.zeros(len(sequence) + delay)
    measured = np.empty(len(sequence))
    for t, value in enumerate(sequence):
        measured[t] = value + commands[t]
        commands[t + delay] = commands[t + delay - 1] - gain * measured[t]
    return measured


def test_the_cost_is_the_replayed_loops_variance():
    rng = np.random.default_rng(7)
    frames = 8192
    sequence = _turbulence(rng, frames, 1)[:, 0] + rng.normal(scale=3.0, size=frames)
    for gain in (0.1, 0.3, 0.6):
        _, (cost,) = optimal_gains(sequence[:, None], RATE, 1, gains=np.array([gain]))
        replayed = _replay(sequence, gain, 1)[500:]  # after the loop has closed
        assert cost == pytest.approx(np.var(replayed), rel=0.1)
    # The optimum is the replay's best gain to within the grid's resolution of the minimum.
    (best,), _ = optimal_gains(sequence[:, None], RATE, 1)
    replay = {g: np.var(_replay(sequence, g, 1)[500:]) for g in GAINS}
    assert replay[best] < 1.02 * min(replay.values())


def test_noise_alone_gets_the_least_gain_and_less_noise_more_gain():
    rng = np.random.default_rng(11)
    frames = 4096
    noise = rng.normal(size=(frames, 1))
    gains, _ = optimal_gains(noise, RATE, 1)
    assert gains[0] == GAINS[0]
    signal = _turbulence(rng, frames, 1)
    scale = np.std(signal)
    levels = [1.0, 0.1, 0.01]  # noise RMS as a share of the turbulence's
    found = [optimal_gains(signal + level * scale * noise, RATE, 1)[0][0] for level in levels]
    assert found[0] < found[1] < found[2]
    # A second frame of delay asks for less gain on the same modes.
    two, _ = optimal_gains(signal + 0.01 * scale * noise, RATE, 2)
    assert two[0] < found[2]


def test_the_pseudo_open_loop_undoes_the_commands_and_short_telemetry_is_refused():
    measured = np.array([[1.0, 2.0], [3.0, 5.0]])
    commands = np.array([[0.5, -1.0], [1.0, 1.0]])
    assert np.array_equal(pseudo_open_loop(measured, commands), [[0.5, 3.0], [2.0, 4.0]])
    with pytest.raises(ValueError, match="need at least"):
        optimal_gains(np.zeros((100, 2)), RATE, 1)


SMALL = ["dm.actuators_across=12", "wfs.pupil_px=24", "wfs.modulation_steps=8"]


def _small_keck(store, magnitude, gains, seed=2):
    from psidesign.definitions.documents import split_overrides
    from psidesign.definitions.scenario import scenario_for
    from psidesign.definitions.system import load_system
    from psisim.config import simulation_config
    from psisim.engines import fast

    overrides = [*SMALL, f"control.modal_gains={gains}"]
    overrides.append(f"scenario.guide_star.magnitude={magnitude}")
    system_overrides, scenario_overrides = split_overrides(overrides)
    system = load_system("keck2", system_overrides)
    scenario = scenario_for(system, None, scenario_overrides)
    return fast.build(simulation_config(system, scenario, 0.3, seed), store)


@pytest.mark.slow
def test_the_loop_optimises_its_gains_on_its_own_telemetry_and_starts_afresh(tmp_path):
    # Measured, small Keck II (12 actuators), seeds 1-4: at magnitude 14 the median optimised
    # gain is 0.15-0.17 and the residual after the first 0.1 s 0.86-0.89 of the constant
    # 0.4's; at magnitude 6 the median gain is the largest searched, 0.8 (seeds 1-3).
    from psisim.control.calibration import CalibrationStore

    store = CalibrationStore(tmp_path)
    bright = _small_keck(store, 6, "optimised")
    assert np.median(bright.modal_gains["gain"]) > 0.6
    faint, constant = (_small_keck(store, 14, gains) for gains in ("optimised", "constant"))
    gains = faint.modal_gains
    assert len(gains) == faint.deformable_mirror.actuator_count
    assert np.median(gains["gain"]) < 0.3
    assert np.all(gains["closed_loop_nm"] <= gains["pseudo_open_loop_nm"] * 1.01)
    assert faint.step_index == 0 and constant.modal_gains is None
    residuals = [
        np.array([loop.step()["wfe_nm"] for _ in range(300)]) for loop in (faint, constant)
    ]
    assert residuals[0][0] == residuals[1][0]  # the same first frame: the run starts afresh
    optimised, fixed = (np.sqrt(np.mean(r[100:] ** 2)) for r in residuals)
    assert optimised < 0.95 * fixed
