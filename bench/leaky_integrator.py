"""A leaky integrator tried on a system's loop (issue 31: does a leak hold PSI-Red's 3-sided loop?).

The loop's integrator has no leak. Here the system's loop (its stored calibration, the options of
``--set``) runs ``--steps`` steps with its DM commands multiplied by 1 - ``--leak`` after each
frame, c_k+1 = (1 - leak) c_k - g R s_k, the leak real systems use to keep the modes the sensor
sees badly from drifting. Prints the residual, the petal modes, the region within one pitch of the
spiders, the outer ring and the low orders [nm], meaned per 50 frames. Needs the system's
calibration in the store.

    .venv/bin/python bench/leaky_integrator.py --system psi-red --leak 0.02 --steps 400 \
        --set wfs.pyramid_faces=3 --set control.valid_actuator_fraction=0.6
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from psidesign.definitions.documents import split_overrides
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore, default_store_path
from psisim.engines import fast
from psisim.engines.assembly import assemble

COLUMNS = ("wfe_nm", "petal_nm", "spider_nm", "edge_nm", "low_order_nm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--leak", type=float, default=0.02)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    system_overrides, scenario_overrides = split_overrides(args.set)
    system = load_system(args.system, system_overrides)
    config = simulation_config(system, scenario_for(system, None, scenario_overrides), 1.0)
    config = dataclasses.replace(config, duration=(args.steps + 1) / config.frame_rate)
    loop = assemble(config, fast.parts(config), CalibrationStore(default_store_path()))
    controller = loop.controllers[0]
    rows = []
    with loop.stepping():
        for _ in range(args.steps):
            frame = loop.step()
            controller.commands = (1 - args.leak) * controller.commands
            rows.append([frame[column] for column in COLUMNS])
    rows = np.array(rows)
    print(f"{'frames':>9} " + " ".join(f"{column:>12}" for column in COLUMNS))
    for start in range(0, args.steps, 50):
        means = rows[start : start + 50].mean(axis=0)
        print(f"{start:>4}-{start + 49:<4} " + " ".join(f"{value:12.0f}" for value in means))


if __name__ == "__main__":
    main()
