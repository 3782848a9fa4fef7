"""The closed loop at the paper's PSI-Red sampling (1.3 WFS pixels per actuator), scaled to 40
actuators: with the optics sampled at the detector's pixels it diverges (the README's known
problem); with the optics sampled twice as finely and the pyramid's images binned onto the same
detector, it holds its residual."""

import numpy as np
import pytest

from psidesign.definitions import split_overrides
from psidesign.scenario import scenario_for
from psidesign.system import load_system
from psisim.calibration import CalibrationStore
from psisim.config import simulation_config
from psisim.fast import FastEngine
from psisim.run import loop_health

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
    engine = FastEngine(config, CalibrationStore(tmp_path))
    assert engine.wfs.reference_slopes.size == 2 * 2128  # the same 52 px detector either way
    return np.array([engine.step()["wfe_nm"] for _ in range(steps)])


@pytest.mark.slow
@pytest.mark.parametrize(("oversampling", "diverges"), [(1, True), (2, False)])
def test_the_paper_sampling_needs_finer_optics_than_the_detector(tmp_path, oversampling, diverges):
    wfe = _residuals(tmp_path, oversampling)
    health = loop_health(wfe)
    assert health["diverged"] == diverges
    if not diverges:  # about 125 nm measured, as at 2 detector pixels per actuator
        assert health["wfe_nm_last_tenth"] < 200
