"""How the calibrated loop sees the petal modes, at a flat wavefront (issue 29's first question).

The petal modes are the pistons of the pupil fragments the spiders cut (six for TMT). For each,
the DM's least-squares fit of a unit petal piston (how well the DM makes it), the pyramid's
sensitivity (the norm of the interaction matrix's slopes per metre RMS of wavefront, against tip,
defocus and random actuator patterns), and the calibrated reconstructor's return of it, R M
(its gain on the mode and what leaks into others). Needs the system's calibration in the store
(`psisim calibrate --system psi-red`: about 10 minutes the first time).

    .venv/bin/python bench/petal_response.py --system psi-red [--set wfs.pyramid_faces=3]
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from scipy import ndimage

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore, default_store_path
from psisim.engines import fast
from psisim.engines.assembly import pupil_of
from psisim.optics.deformable_mirror import InfluenceMirror, make_deformable_mirror


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--petals", type=int, default=6, help="largest pupil fragments measured")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    system = load_system(args.system, args.set)
    config = simulation_config(system, scenario_for(system, None), 0.01)
    grid, aperture, modes = pupil_of(config)
    influence = InfluenceMirror(make_deformable_mirror(config, grid, aperture)).influence.tocsc()
    weights = modes.weights
    inside = np.asarray(aperture) > 0.5
    labels, _ = ndimage.label(inside.reshape(grid.shape))
    labels = labels.ravel()
    sizes = np.bincount(labels)[1:]
    fragments = np.argsort(sizes)[::-1][: args.petals] + 1
    normal = (influence.T @ scipy.sparse.diags(weights) @ influence).tocsc()
    solve = scipy.sparse.linalg.factorized(normal)

    def rms(wavefront):
        return float(np.sqrt(np.sum(weights * (wavefront - np.sum(weights * wavefront)) ** 2)))

    def fit(target):  # the actuators whose surface is closest to ``target`` [m]
        return solve(influence.T @ (weights * target))

    store, key = CalibrationStore(default_store_path()), fast.KIND.store_key(config)
    interaction = store.load("interaction_matrix", key)["interaction_matrix"]
    reconstructor = store.load("reconstructor", key)["reconstructor"]

    def measured(actuators):
        surface = influence @ actuators
        slopes = interaction @ actuators.astype(interaction.dtype)
        back = influence @ (reconstructor @ slopes).astype(float)
        gain = float(np.sum(weights * surface * back) / np.sum(weights * surface**2))
        leak = rms(back - gain * surface) / rms(surface)
        return np.linalg.norm(slopes) / rms(2 * surface), gain, leak

    rows = []
    for label in fragments:
        target = (labels == label).astype(float)
        target = 1e-7 * (target - np.sum(weights * target))
        actuators = fit(target)
        rows.append(
            (f"petal {label}", rms(influence @ actuators) / rms(target), *measured(actuators))
        )
    for name, shape in (("tip", grid.x), ("defocus", grid.x**2 + grid.y**2)):
        target = np.asarray(shape, float) * inside
        target = 1e-7 * target / rms(target)
        actuators = fit(target)
        rows.append((name, rms(influence @ actuators) / rms(target), *measured(actuators)))
    rng = np.random.default_rng(1)
    random = [measured(rng.normal(size=influence.shape[1]) * 1e-9) for _ in range(5)]
    rows.append(("random actuators", 1.0, *np.median(random, axis=0)))
    print(f"{config.system}: {len(fragments)} largest pupil fragments of {len(sizes)}")
    print(f"{'mode':<18} {'DM fit':>7} {'slopes per m RMS':>17} {'R M gain':>9} {'leak':>8}")
    for name, fitted, sensitivity, gain, leak in rows:
        print(f"{name:<18} {fitted:7.4f} {sensitivity:17.3e} {gain:9.4f} {leak:8.1e}")


if __name__ == "__main__":
    main()
