"""The 4- and the 3-sided loop calibrated about their operating point (issue 31's mitigation).

The loop's interaction matrix is the pyramid's Jacobian at a flat wavefront. Closed on
turbulence, the sensor works about a residual instead, where its response is smaller (the optical
gain) and, for three faces, shaped differently. Here each sensor's loop (Keck II's defaults) runs
``--steps`` steps with its flat calibration; at ``--snapshots`` residuals of the second half the
pyramid's Jacobian is measured again (each actuator's first-order frame change about that
residual, `psisim.wavefront_sensing.fast_pyramid.FastPyramid.set_linearisation_point`), averaged,
inverted as the loop's own matrix is (slaving, the modal or zonal inverse, tip/tilt filtered), and
a second loop on the same turbulence (same seed) runs the same steps with it. Prints the mean
residual over the last two thirds of each run and the ratio 3/4 for both calibrations. Needs the
calibrations in the store.

    .venv/bin/python bench/operating_point_calibration.py --steps 1000 --snapshots 4
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from study_loop import study_config

from psisim.control.calibration import CalibrationStore, default_store_path, invert_interaction
from psisim.engines import fast
from psisim.engines.assembly import _modal_factors, assemble, inverse_of, slaving_of


def _jacobian(parts, residual: np.ndarray, actuators=None) -> np.ndarray:
    """The interaction matrix (slopes, actuators) about the residual wavefront [m], of all the
    DM's actuators or of the indices ``actuators``."""
    pyramid, estimator, mirror = parts.optics, parts.estimator, parts.mirror
    xp, backend = pyramid.backend.xp, pyramid.backend
    field = pyramid.field.fields(residual[None], pyramid.parameters.wavelength)[0]
    pyramid.set_linearisation_point(field)
    image = backend.to_numpy(pyramid.image_of_fields(field[None]))[0]
    wavenumber = np.float32(4 * np.pi / pyramid.parameters.wavelength)  # surface: reflected
    actuators = np.arange(mirror.actuator_count) if actuators is None else np.asarray(actuators)
    columns = []
    for start in range(0, actuators.size, 16):
        indices = actuators[start : start + 16]
        influence = xp.asarray(mirror.matrix[:, indices].toarray().T)
        changes = ((1j * wavenumber) * influence * field.ravel()).reshape(
            len(indices), *field.shape
        )
        frames = backend.to_numpy(pyramid.linear_image_of_fields(changes.astype(np.complex64)))
        columns.append(estimator.slopes_derivative(image, frames))
    return np.concatenate(columns, axis=1)


def _reconstructor(config, parts, interaction: np.ndarray):
    """The loop's reconstructor of an interaction matrix, made as `assemble` makes its own."""
    slaving = slaving_of(config, parts) if config.valid_actuator_fraction > 0 else None
    inverse = inverse_of(config, parts, slaving)
    matrix = invert_interaction(interaction, config.rcond, slaving, inverse).astype(np.float32)
    _modal_factors(config, parts, matrix)
    return parts.loop_reconstructor(matrix)


def _run(loop, steps: int, keep_at=()) -> tuple[float, list]:
    wfe, kept = [], []
    for index in range(1, steps + 1):
        out = loop.step()
        wfe.append(out["wfe_nm"])
        if index in keep_at:
            kept.append(np.array(out["residual"]))
    return float(np.mean(wfe[steps // 3 :])), kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--snapshots", type=int, default=4)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    store = CalibrationStore(default_store_path())
    keep_at = np.linspace(args.steps // 2, args.steps, args.snapshots).astype(int).tolist()
    result = {}
    for faces in (4, 3):
        started = time.perf_counter()
        config = study_config("keck2", [f"wfs.pyramid_faces={faces}"], args.seed)
        parts = fast.parts(config)
        flat, residuals = _run(assemble(config, parts, store), args.steps, keep_at)
        interaction = np.mean([_jacobian(parts, r) for r in residuals], axis=0)
        loop = assemble(config, parts, store)  # afresh: the same turbulence from t = 0
        loop.controllers[0].reconstructor = _reconstructor(config, parts, interaction)
        operating, _ = _run(loop, args.steps)
        result[f"{faces}-sided"] = {"flat_nm": flat, "operating_point_nm": operating}
        print(
            f"{faces}-sided: calibrated flat {flat:.1f} nm, about the operating point"
            f" {operating:.1f} nm ({time.perf_counter() - started:.0f} s)"
        )
    for name in ("flat_nm", "operating_point_nm"):
        ratio = result["3-sided"][name] / result["4-sided"][name]
        result[f"ratio_{name}"] = ratio
        print(f"3/4 {name[:-3].replace('_', ' ')}: {ratio:.3f}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
