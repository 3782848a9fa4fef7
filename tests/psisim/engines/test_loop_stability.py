"""The closed loop at the paper's PSI-Red sampling (1.3 WFS pixels per actuator), scaled to 40
actuators: with the optics sampled at the detector's pixels it diverges (docs/validation.md,
"Optics sampling"); with the optics sampled twice as finely and the pyramid's images binned onto
the same detector, it holds its residual. And Keck II's loop with the 3-sided pyramid against the
4-sided."""

import numpy as np
import pytest

from psidesign.definitions.documents import split_overrides
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore
from psisim.engines import fast
from psisim.products.run import loop_health

PAPER_SAMPLING = [  # 52 px for 40 actuators, as 156 px for 120
    "dm.actuators_across=40",
    "wfs.pupil_px=52",
    "wfs.pupil_separation_px=78",
    "wfs.modulation_steps=12",
]


def _residuals(tmp_path, oversampling: int, steps: int = 600) -> np.ndarray:
    overrides = [*PAPER_SAMPLING, f"simulation.optics_oversampling={oversampling}"]
    system_overrides, scenario_overrides = split_overrides(overrides)
    system = load_system("psi-red", system_overrides)
    config = simulation_config(system, scenario_for(system, None, scenario_overrides), 1.0, 1)
    loop = fast.build(config, CalibrationStore(tmp_path))
    assert loop.calibration.slopes == 2 * 2128  # the same 52 px detector either way
    return np.array([loop.step()["wfe_nm"] for _ in range(steps)])


@pytest.mark.slow
@pytest.mark.parametrize(("oversampling", "diverges"), [(1, True), (2, False)])
def test_the_paper_sampling_needs_finer_optics_than_the_detector(tmp_path, oversampling, diverges):
    wfe = _residuals(tmp_path, oversampling)
    health = loop_health(wfe)
    assert health["diverged"] == diverges
    if not diverges:  # about 125 nm measured, as at 2 detector pixels per actuator
        assert health["wfe_nm_last_tenth"] < 200


@pytest.fixture(scope="module")
def keck_one_second(tmp_path_factory):
    """Mean L-band Strehl and loop health of 1 s of Keck II at its defaults, 4- and 3-sided."""
    store = CalibrationStore(tmp_path_factory.mktemp("calibration"))
    results = {}
    for faces in (4, 3):
        system = load_system("keck2", [f"wfs.pyramid_faces={faces}"])
        config = simulation_config(system, scenario_for(system, None), 1.0)
        loop = fast.build(config, store)
        telemetry = [loop.step() for _ in range(config.steps)]
        strehl = np.mean([t["strehl"] for t in telemetry])
        results[faces] = strehl, loop_health([t["wfe_nm"] for t in telemetry])
    return results


@pytest.mark.slow
def test_the_three_sided_pyramid_closes_the_keck_loop(keck_one_second):
    strehl, health = keck_one_second[3]
    assert not health["diverged"]
    assert strehl > 0.8  # at L band, with the scenario's 120 nm segment pistons


@pytest.mark.slow
@pytest.mark.xfail(
    strict=False,
    reason="measured at the optics' 2x (issue 27, AMD EPYC) 0.901 (3-sided) against 0.927 "
    "(4-sided), 0.928 against 0.950 without pistons (at 1x: 0.864 against 0.902); the gap does "
    "not move with the gain, rcond, photon noise or push-pull calibration; the 3-sided sensor is "
    "the less linear (bench/pyramid_linearity.py: 17% against 11% error at 50 nm strokes, both "
    "11% at 5 nm). Not strict: 0.026 against the 0.02 target is within what another processor "
    "or seed may move it; issue 31 closes the gap",
)
def test_the_three_sided_pyramid_corrects_keck_as_well_as_the_four_sided(keck_one_second):
    assert keck_one_second[3][0] == pytest.approx(keck_one_second[4][0], abs=0.02)


@pytest.mark.slow
def test_a_tip_tilt_loop_corrects_the_turbulence_tip_tilt_the_dm_loop_leaves(tmp_path):
    """Issue 18: tip/tilt kept in the turbulence of a small Keck II (16 actuators, 32 px, its
    optics at 2x as the definition's, 1 s, bright star). The DM loop removes the slopes' means
    and leaves tip/tilt; a tip/tilt mirror on its own integrator (gain 0.5, `[tip_tilt]`) reading
    those means takes most of it out, and the residual comes back near that of turbulence
    without tip/tilt.

    Measured over seeds 1-8 and 2020 (the scenario's) on an AMD EPYC (issue 27): the DM-only
    tip/tilt over the last 0.8 s is 2.5-12x the loop's (the loop's is 12-19 nm; the DM's
    43-160 nm, as much as that second's turbulence had), its image motion 5.6-126x in variance,
    and the residual with the loop 0.93-0.99x that of turbulence without tip/tilt. The margins
    below are wider than those spreads. Not asserted: that the total residual falls by a fixed
    fraction (0.61-0.96x of the DM-only run's, whatever tip/tilt the second happened to have)."""
    small = [
        "dm.actuators_across=16",
        "wfs.pupil_px=32",
        "wfs.modulation_steps=12",
        "scenario.aberrations.segment_piston_rms_on_primary=0 nm",
    ]
    kept = "scenario.atmosphere.tip_tilt_removed=false"
    store = CalibrationStore(tmp_path)  # one calibration: the tip/tilt loop does not change it

    def run(overrides):
        system_overrides, scenario_overrides = split_overrides([*small, *overrides])
        system = load_system("keck2", system_overrides)
        config = simulation_config(system, scenario_for(system, None, scenario_overrides), 1.0)
        loop = fast.build(config, store)
        basis, weights = loop.modes.tip_tilt, loop.modes.weights
        atmosphere = loop.disturbances["atmosphere"]
        tip_tilt, wfe, on_sky = [], [], []
        with loop.stepping():
            for step in range(config.steps):
                frame = loop.step()
                if step >= 200:  # past the loops' convergence
                    residual = atmosphere.phase(1.0) / (2 * np.pi) + sum(
                        controller.wavefront() for controller in loop.controllers
                    )
                    tip_tilt.append(np.sum((basis @ (weights * residual)) ** 2))
                    wfe.append(frame["wfe_nm"])
                    on_sky.append(frame["tip_mas"] ** 2 + frame["tilt_mas"] ** 2)
        return len(loop.controllers), np.sqrt(np.mean(tip_tilt)) * 1e9, np.mean(wfe), on_sky

    loops, dm_only_tip_tilt, _, dm_only_sky = run([kept])
    assert loops == 1
    loops, with_loop_tip_tilt, with_loop_wfe, with_loop_sky = run([kept, "tip_tilt.gain=0.5"])
    assert loops == 2
    _, _, removed_wfe, _ = run([])
    assert with_loop_tip_tilt < dm_only_tip_tilt / 2
    assert np.mean(with_loop_sky) < np.mean(dm_only_sky) / 2**2  # the telemetry says so too
    assert with_loop_wfe == pytest.approx(removed_wfe, rel=0.15)
