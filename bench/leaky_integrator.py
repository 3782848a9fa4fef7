"""A leaky integrator tried on a system's loop (issue 31: does a leak hold PSI-Red's 3-sided loop?).

The system's loop (its stored calibration, the options of ``--set``) runs ``--steps`` steps with
the integrator's leak ``--leak`` (``[loop] leak``: c_k+1 = (1 - leak) c_k - g R s_k, the leak real
systems use to keep the modes the sensor sees badly from drifting). Prints the residual, the petal
modes, the region within one pitch of the spiders, the outer ring and the low orders [nm], meaned
per 50 frames. Needs the system's calibration in the store. (Before the leak was the loop's own,
this bench leaked the new command too, (1 - leak)(c_k - g R s_k): the figures it gave then differ
from today's by that.)

    .venv/bin/python bench/leaky_integrator.py --system psi-red --leak 0.02 --steps 400 \
        --set wfs.pyramid_faces=3 --set control.valid_actuator_fraction=0.6
"""

from __future__ import annotations

import argparse

from study_loop import build, print_means, run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--leak", type=float, default=0.02)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    _, _, loop = build(args.system, [*args.set, f"loop.leak={args.leak}"], args.steps, args.seed)
    print_means(run(loop, args.steps))


if __name__ == "__main__":
    main()
