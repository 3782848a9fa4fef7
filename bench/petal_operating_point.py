"""How the closed loop sees the petal modes at its operating point (issue 29's second question).

`bench/petal_response.py` found the petal modes made by the DM, seen by the pyramid and returned
by the reconstructor at a flat wavefront. Here the loop of the system's defaults runs
``--steps`` steps; then, at the residual it holds, each petal mode (the DM's fit of one pupil
fragment's piston), a defocus and a mid-frequency ripple are probed by +/- ``--probe`` [m of
wavefront] with noiseless pyramid frames, and the reconstructor's answer is projected back on the
probed mode: the loop's gain on it there (its optical gain times the reconstructor's), against
the same probe at a flat wavefront. With ``--residual-set`` the residual is another loop's (the
system with those options, run the same steps on the same turbulence): one sensor probed about
the other's residual. Needs the systems' calibrations in the store.

    .venv/bin/python bench/petal_operating_point.py --system psi-red --steps 400
    .venv/bin/python bench/petal_operating_point.py --system psi-red --steps 5 \
        --residual-set wfs.pyramid_faces=3
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse.linalg
from study_loop import build

from psisim.optics import pupils
from psisim.optics.pupil_modes import petal_modes
from psisim.studies.breakdown import DMFit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--probe", type=float, default=20e-9, help="m of wavefront RMS")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--residual-set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="probe about the residual of another loop, the system's with these options",
    )
    args = parser.parse_args()
    started = time.perf_counter()
    config, _, loop = build(args.system, args.set, args.steps, args.seed)
    print(f"built in {time.perf_counter() - started:.0f} s; {loop.calibration}")
    source = loop
    if args.residual_set is not None:
        *_, source = build(args.system, args.residual_set, args.steps, args.seed)
        print(f"the residual from the loop of {args.residual_set}: {source.calibration}")
    weights = loop.modes.weights
    mirror = loop.deformable_mirror
    influence = mirror.influence.tocsc()
    grid = loop.subspaces.grid
    aperture = np.asarray(weights) > 0
    fragments = pupils.pupil_fragments(config, grid, aperture).toarray()
    normal = (influence.T @ scipy.sparse.diags(weights) @ influence).tocsc()
    solve = scipy.sparse.linalg.factorized(normal)

    def fit(target):  # the strokes whose surface is closest to ``target`` [m]
        return solve(influence.T @ (weights * target))

    def unit(shape):  # zero mean, 1 m RMS over the aperture
        shape = shape - np.sum(weights * shape)
        return shape / np.sqrt(np.sum(weights * shape**2))

    probes = {f"petal {k}": unit(fragments[:, k]) for k in range(fragments.shape[1])}
    probes["defocus"] = unit(np.asarray(grid.x**2 + grid.y**2))
    probes["ripple 20 c/p"] = unit(np.cos(2 * np.pi * 20 * np.asarray(grid.x) / config.diameter))
    strokes = {name: fit(shape) for name, shape in probes.items()}  # 1 m RMS of surface each
    controller = loop.controllers[0]

    def gain_at(wavefront, name):
        """The loop's answer to a probe of ``name``: the reconstructed surface's projection on
        the probed surface, per probed surface (1: the reconstructor returns what it sees)."""
        surface = mirror.surface(strokes[name] * args.probe / 2)  # wavefront 2x the surface
        slopes = [
            loop.pyramid.measure(wavefront + sign * 2 * surface, None)["pyramid"]
            for sign in (1, -1)
        ]
        answer = controller.reconstructor @ ((slopes[0] - slopes[1]) / 2).astype(controller.dtype)
        back = mirror.surface(np.asarray(answer, float))
        return float(np.sum(weights * back * surface) / np.sum(weights * surface**2))

    flat = {name: gain_at(np.zeros(grid.size), name) for name in probes}
    petal_rms = []
    with loop.stepping():
        for _ in range(args.steps):
            frame = source.step()
            petal_rms.append(frame["petal_nm"])
        residual = frame["residual"]
        print(
            f"after {args.steps} steps: residual {frame['wfe_nm']:.1f} nm, petal "
            f"{frame['petal_nm']:.1f} nm (RMS over the last half "
            f"{np.sqrt(np.mean(np.square(petal_rms[len(petal_rms) // 2 :]))):.1f} nm)"
        )
        # What the loop reads as petals from a residual that has none: the petal signal of the
        # residual with its petal modes taken out, of its part the DM can make and of the rest.
        petal_basis = petal_modes(fragments, loop.modes)
        mirror_fit = DMFit(influence, weights)

        def nm(wavefront):
            return 1e9 * np.sqrt(np.sum(weights * wavefront**2))

        for label, basis in (("petal modes", petal_basis), ("tip/tilt", loop.modes.tip_tilt)):

            def part(wavefront, basis=basis):
                return (basis @ (weights * wavefront)) @ basis

            def read(wavefront, part=part):  # the modes' wavefront the loop's command takes out
                slopes = loop.pyramid.measure(wavefront, None)["pyramid"]
                answer = controller.reconstructor @ slopes.astype(controller.dtype)
                return 2 * part(mirror.surface(np.asarray(answer, float)))

            true = part(residual)
            without = residual - true
            in_band = mirror_fit.fit(without)
            print(f"residual's {label}: {nm(true):.1f} nm; the loop reads from")
            for name, shown in (
                ("the residual", residual),
                (f"its {label} alone", true),
                (f"all but its {label}", without),
                ("that, in band", in_band),
                ("that, out of band", without - in_band),
            ):
                print(f"  {name:<26} {nm(read(shown)):7.1f} nm of {label}")
        print(f"{'probe':<16} {'flat':>8} {'in loop':>8} {'ratio':>7}")
        for name in probes:
            there = gain_at(residual, name)
            print(f"{name:<16} {flat[name]:8.3f} {there:8.3f} {there / flat[name]:7.3f}")


if __name__ == "__main__":
    main()
