"""How linearly the 4- and the 3-sided pyramid measure a DM shape: random actuator strokes of a
given RMS through the fast engine's sensor and the calibrated reconstructor, at Keck II's
defaults. Prints, per pyramid and stroke, the best scalar gain k of the reconstructed commands on
the strokes and the relative error left after it (means over 5 draws).

Usage: python bench/pyramid_linearity.py [--calibration-dir DIR]
"""

import argparse

import numpy as np

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore, default_store_path
from psisim.engines import fast
from psisim.engines.assembly import assemble, calibration_frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calibration-dir", default=None)
    args = parser.parse_args()
    store = CalibrationStore(args.calibration_dir or default_store_path())
    for faces in (4, 3):
        system = load_system("keck2", [f"wfs.pyramid_faces={faces}"])
        config = simulation_config(system, scenario_for(system, None), 0.01)
        parts = fast.parts(config)
        loop = assemble(config, parts, store)
        frames, reconstructor = calibration_frames(parts), loop.controllers[0].reconstructor
        rng = np.random.default_rng(0)
        for stroke in (5e-9, 50e-9):
            fits = []
            for _ in range(5):
                strokes = rng.normal(size=parts.mirror.actuator_count) * stroke
                slopes = parts.estimator.slopes(frames(strokes[None])[0])
                commands = reconstructor @ slopes.astype(parts.reconstructor_dtype)
                gain = np.dot(commands, strokes) / np.dot(strokes, strokes)
                error = np.linalg.norm(commands - gain * strokes) / np.linalg.norm(gain * strokes)
                fits.append((gain, error))
            gain, error = np.mean(fits, axis=0)
            print(f"{faces}-sided, {stroke * 1e9:g} nm strokes: gain {gain:.3f}, error {error:.3f}")


if __name__ == "__main__":
    main()
