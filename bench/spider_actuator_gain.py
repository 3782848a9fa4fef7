"""The loop's gain on the actuators under the spiders, at a flat wavefront and about its residual.

Issue 31: PSI-Red's 3-sided loop runs away through its petal modes and the actuators under the
spiders. Here the system's loop (its stored calibration, the options of ``--set``) runs to each of
``--steps``; about the residual it holds there (and about a flat wavefront) the pyramid's Jacobian
is measured for the actuators whose influence peaks within one actuator pitch of a spider arm
(`psisim.optics.pupils.spider_shadows`) and for ``--others`` actuators drawn elsewhere, and the
loop's reconstructor is applied to it: the block G = R J of those actuators is what the loop's
integrator multiplies their error by each frame. At a flat wavefront it is the identity (G = 1);
an eigenvalue of G above 1 / gain, or with a negative real part, makes the integrator with one
frame of delay unstable (z^2 - z + g lambda = 0). Prints each block's diagonal and the real parts
of its eigenvalues. Needs the system's calibration in the store.

    .venv/bin/python bench/spider_actuator_gain.py --system psi-red --set wfs.pyramid_faces=3 \
        --steps 10,30
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from operating_point_calibration import _jacobian
from study_loop import build, edge_actuators, spider_actuators

from psisim.engines.assembly import illuminated_fraction


def _loop_block(reconstructor, jacobian: np.ndarray, actuators: np.ndarray) -> np.ndarray:
    """G = R J restricted to ``actuators`` (rows and columns), column by column (the loop's
    reconstructor is a matrix-vector product; the columns scaled to nm so that the float16
    storage's rebias does not overflow)."""
    return np.array(
        [
            1e9 * np.asarray(reconstructor @ (1e-9 * column).astype(np.float32), float)[actuators]
            for column in jacobian.T
        ]
    ).T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--steps", default="10,30", help="comma-separated loop steps")
    parser.add_argument("--others", type=int, default=200)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument(
        "--region",
        choices=("spider", "edge"),
        default="spider",
        help="the actuators probed: under the spiders, or at the outer edge",
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    steps = sorted(int(step) for step in args.steps.split(","))
    config, parts, loop = build(args.system, args.set, steps[-1], args.seed)
    print(loop.calibration)
    mirror = parts.mirror
    probed = (spider_actuators if args.region == "spider" else edge_actuators)(config, parts)
    rest = np.setdiff1d(np.arange(mirror.actuator_count), probed)
    others = np.random.default_rng(1).choice(rest, min(args.others, rest.size), replace=False)
    print(f"{probed.size} actuators within one pitch of the {args.region}, {others.size} elsewhere")
    residuals = {0: np.zeros(parts.grid.size)}
    with loop.stepping():
        for index in range(1, steps[-1] + 1):
            frame = loop.step()
            if index in steps:
                residuals[index] = np.array(frame["residual"])
                print(
                    f"step {index}: residual {frame['wfe_nm']:.0f} nm, petal "
                    f"{frame['petal_nm']:.0f} nm, spider region {frame['spider_nm']:.0f} nm"
                )
    reconstructor = loop.controllers[0].reconstructor
    lit = illuminated_fraction(mirror.influence, parts.aperture)
    print(
        f"{'step':>4} {'actuators':<8} {'diag median':>11} {'diag min':>8} {'diag max':>8} "
        f"{'eig re min':>10} {'eig re max':>10} {'eig re<0':>8}"
    )
    for index, residual in residuals.items():
        for name, actuators in ((args.region, probed), ("others", others)):
            started = time.perf_counter()
            block = _loop_block(reconstructor, _jacobian(parts, residual, actuators), actuators)
            diagonal, real = np.diag(block), np.linalg.eigvals(block).real
            print(
                f"{index:>4} {name:<8} {np.median(diagonal):11.3f} {diagonal.min():8.3f} "
                f"{diagonal.max():8.3f} {real.min():10.3f} {real.max():10.3f} "
                f"{np.mean(real < 0):8.3f}  ({time.perf_counter() - started:.0f} s)"
            )
            worst = np.argsort(diagonal)[:5]
            print(
                "     lowest diagonals (actuator, lit, gain): "
                + ", ".join(
                    f"{actuators[i]} {lit[actuators[i]]:.2f} {diagonal[i]:+.2f}" for i in worst
                )
            )


if __name__ == "__main__":
    main()
