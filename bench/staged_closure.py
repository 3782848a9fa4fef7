"""The loop closed in stages: its petal modes and the actuators under the spiders held flat first.

Issue 31: PSI-Red's 3-sided loop answers its petal modes with the wrong sign about the large
residual of its first frames. Here the system's loop (its stored calibration, the options of
``--set``) runs ``--steps`` steps; for the first ``--hold`` of them its DM commands are kept free of
the petal modes (`psisim.optics.pupil_modes.petal_modes`, taken out of each command as the
integrator takes out tip/tilt) and of the actuators whose influence peaks within one pitch of a
spider arm (set to zero), so that the rest of the residual closes first; then they are released.
Prints the residual, the petal modes, the spider region, the outer ring and the low orders [nm],
meaned per 50 frames. Needs the system's calibration in the store.

    .venv/bin/python bench/staged_closure.py --system psi-red --hold 100 --steps 400 \
        --set wfs.pyramid_faces=3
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
from psisim.control.modal_gains import mode_patterns
from psisim.engines import fast
from psisim.engines.assembly import assemble
from psisim.optics import pupils
from psisim.optics.pupil_modes import petal_modes

COLUMNS = ("wfe_nm", "petal_nm", "spider_nm", "edge_nm", "low_order_nm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--hold", type=int, default=100, help="frames the petals are held")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    system_overrides, scenario_overrides = split_overrides(args.set)
    system = load_system(args.system, system_overrides)
    config = simulation_config(system, scenario_for(system, None, scenario_overrides), 1.0)
    config = dataclasses.replace(config, duration=(args.steps + 1) / config.frame_rate)
    parts = fast.parts(config)
    loop = assemble(config, parts, CalibrationStore(default_store_path()))
    controller, mirror = loop.controllers[0], parts.mirror
    fragments = pupils.pupil_fragments(config, parts.grid, parts.aperture)
    petals = petal_modes(fragments, parts.modes)
    patterns, overlap = mode_patterns(mirror.influence, parts.modes.weights, petals)
    pitch = config.diameter / config.actuators_across
    near = pupils.spider_shadows(config, parts.grid, parts.aperture, pitch)
    spider = np.flatnonzero(near[np.asarray(mirror.matrix.tocsc().argmax(axis=0)).ravel()])
    print(f"holding {len(petals)} petal modes and {spider.size} spider actuators")
    rows = []
    with loop.stepping():
        for index in range(args.steps):
            frame = loop.step()
            if index < args.hold:
                commands = controller.commands - patterns @ (overlap @ controller.commands)
                commands[spider] = 0
                controller.commands = commands
            rows.append([frame[column] for column in COLUMNS])
    rows = np.array(rows)
    print(f"{'frames':>9} " + " ".join(f"{column:>12}" for column in COLUMNS))
    for start in range(0, args.steps, 50):
        means = rows[start : start + 50].mean(axis=0)
        print(f"{start:>4}-{start + 49:<4} " + " ".join(f"{value:12.0f}" for value in means))


if __name__ == "__main__":
    main()
