"""Time full-fidelity steps of the reference engine (stock HCIPy) on the built-in systems.

    .venv/bin/python bench/reference_step.py [--system keck2] [--steps 30]

Prints the median wall time of one 1 ms loop step (24 modulation steps, PSF and coronagraph every
step) and the calibration time (0 when the calibration store already had it). Record the figures in
BENCHMARKS.md with the command.
"""

from __future__ import annotations

import argparse
import time

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore, default_store_path
from psisim.engines import reference
from psisim.studies.bench import time_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="keck2")
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()
    system = load_system(args.system)
    config = simulation_config(system, scenario_for(system, None))
    start = time.perf_counter()
    loop = reference.build(config, CalibrationStore(default_store_path()))
    built = time.perf_counter() - start
    step, _ = time_steps(loop, config.steps_per_second, args.steps)
    print(
        f"{args.system}: build and calibration {built:.1f} s "
        f"(calibration {'reused' if loop.calibration.reused else 'computed'}); "
        f"median step {step:.3f} s over {args.steps} steps"
    )


if __name__ == "__main__":
    main()
