"""The cost of knowing where the residual lives: `ResidualSubspaces.columns_of` (the petal modes,
segment pistons, low orders, bands and regions of one residual) and `ResidualMaps.add`, per step,
on a system's pupil, as medians over repeats (issue 29). Stock HCIPy has no such telemetry: the
comparison is with the loop's own step (`psisim bench`).

    .venv/bin/python bench/residual_subspaces.py --system psi-red
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.engines.assembly import pupil_of
from psisim.optics.residual_subspaces import ResidualMaps, ResidualSubspaces
from psisim.products.run import machine_description
from psisim.studies.bench import median_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    system = load_system(args.system)
    config = simulation_config(system, scenario_for(system, None), 0.01)
    grid, aperture, modes = pupil_of(config)
    started = time.perf_counter()
    subspaces = ResidualSubspaces.of(config, grid, aperture, modes)
    built = time.perf_counter() - started
    residual = np.random.default_rng(1).normal(size=grid.size) * 1e-7
    maps = ResidualMaps(modes.weights, 11000)
    strokes = np.zeros(11000)
    columns, _ = median_seconds(lambda: subspaces.columns_of(residual), args.repeats)
    accumulate, _ = median_seconds(lambda: maps.add(residual, strokes), args.repeats)
    print(f"{config.system}, {config.optics_px} px pupil, {machine_description()['processor']}")
    print(f"  built in {built:.1f} s (the segments' supersampled matrix most of it)")
    print(f"  columns_of: {columns * 1e3:.2f} ms median of {args.repeats}")
    print(f"  maps.add:   {accumulate * 1e3:.2f} ms median of {args.repeats}")


if __name__ == "__main__":
    main()
