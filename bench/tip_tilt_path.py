"""What the tip/tilt path costs a step: its pieces alone, and whole steps with and without it.

    .venv/bin/python bench/tip_tilt_path.py [--system keck2] [--steps 200] [--rounds 3]

On the system's full configuration (uncalibrated: a zero reconstructor costs what the real one
does), with tip/tilt kept, a `[tip_tilt]` loop (gain 0.5) and two vibration lines (a pure 29 Hz
line and a damped 60 Hz one, 257 sinusoids), times the pieces the path adds to a step: the
vibrations' wavefront, the tip/tilt mirror's wavefront, its controller's measure and advance, and
the tip/tilt projection the telemetry makes every step anyway; then whole steps of the same
system without the path (the paper's configuration) and with it, alternating ``--rounds`` times
(`psisim.studies.bench.time_steps`, medians). Prints JSON: microseconds for the pieces,
milliseconds for the steps, and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import timeit

import numpy as np
from study_loop import study_config

from psisim.control.calibration import CalibrationStore
from psisim.engines import fast
from psisim.engines.loop import Loop
from psisim.studies.bench import time_steps

WITH_PATH = [
    "tip_tilt.gain=0.5",
    "scenario.atmosphere.tip_tilt_removed=false",
    'scenario.vibrations=[{frequency="29 Hz", rms="4 mas"}, '
    '{frequency="60 Hz", rms="1 mas", damping=0.02}]',
]


def _loop(system_name: str, overrides, store) -> tuple[Loop, int]:
    config = study_config(system_name, overrides)
    return fast.build(config, store, calibrated=False), config.steps_per_second


def _microseconds(call, number: int = 2000) -> float:
    return min(timeit.repeat(call, number=number, repeat=5)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="keck2")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    store = CalibrationStore(tempfile.mkdtemp())
    (plain, per_second), (path, _) = (
        _loop(args.system, [], store),
        _loop(args.system, WITH_PATH, store),
    )
    loop = path.controllers[-1]
    opd = np.zeros(path.modes.weights.size)
    measurements = {loop.sensor: np.zeros(2)}

    def controller():
        loop.measure(measurements)
        loop.advance()

    pieces = {
        "vibrations_us": _microseconds(lambda: path.image_motion.wavefront(0.0123)),
        "mirror_wavefront_us": _microseconds(loop.wavefront),
        "controller_us": _microseconds(controller),
        "tip_tilt_projection_us (telemetry, every run)": _microseconds(
            lambda: path.modes.tip_tilt_mas(opd)
        ),
    }
    steps = {"without": [], "with": []}
    for _ in range(args.rounds):
        steps["without"].append(time_steps(plain, per_second, args.steps)[0] * 1e3)
        steps["with"].append(time_steps(path, per_second, args.steps)[0] * 1e3)
    medians = {name: statistics.median(values) for name, values in steps.items()}
    print(
        json.dumps(
            {
                "system": args.system,
                "pupil_samples": int(opd.size),
                "vibration_components": int(path.image_motion.vibrations.frequencies.size),
                **pieces,
                "step_ms": steps,
                "median_step_ms": medians,
                "with_over_without": medians["with"] / medians["without"],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
