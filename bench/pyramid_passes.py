"""The fast pyramid's frame, pass by pass, against the bare FFTs of each pass, in the same run.

    .venv/bin/python bench/pyramid_passes.py [--system psi-red] [--repeats 15] [--sweep]
        [--reference]

Times, on the system's full configuration and one random pupil field: the whole frame
(`FastPyramid.image_of_fields`), the focal transform, the row pass and the column pass
(`psisim.compute.kernels.row_pass`, `column_pass`), and ducc0's FFTs alone over the same lines (the
row pass's 1-D transforms of every row for each distinct row factor, the column pass's of every kept
column for each modulation position), on all cores. ``--sweep`` also times the passes over a
range of block sizes (lines per compiled task); ``--reference`` the same frame by stock HCIPy's
shifted-mask pyramid (`PyramidOptics`, ``method="shifted"``; about 2 s at PSI-Red's 312 px,
so 3 repeats). Prints JSON, milliseconds, medians.
"""

from __future__ import annotations

import argparse
import json

import hcipy
import numpy as np

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.compute import kernels
from psisim.compute.backend import make_backend
from psisim.config import simulation_config
from psisim.optics import pupils
from psisim.studies.bench import median_seconds
from psisim.wavefront_sensing.fast_pyramid import FastPyramid
from psisim.wavefront_sensing.pyramid import PyramidOptics


def median_ms(function, repeats: int) -> float:
    function()  # warm-up: compilation, FFT plans
    return 1e3 * median_seconds(function, repeats)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--sweep", action="store_true", help="also sweep the block sizes")
    parser.add_argument("--reference", action="store_true", help="also stock HCIPy's frame")
    args = parser.parse_args()
    system = load_system(args.system)
    config = simulation_config(system, scenario_for(system, None))
    grid = pupils.make_pupil_grid(config)
    backend = make_backend("cpu")
    wfs = FastPyramid.of(config, grid, backend)
    rng = np.random.default_rng(1)
    phase = rng.normal(scale=0.3, size=(1, *grid.shape))
    field = np.exp(1j * phase).astype(np.complex64)
    focal = wfs.to_focal.transform_padded(field) * wfs._common
    rows = wfs._row_pass(focal)
    power = np.zeros((1, wfs._columns.size, wfs._rows.size), np.float32)
    unused = np.empty((len(wfs._groups), wfs._columns.size, 0), np.complex64)
    size = focal.shape[-1]
    row_lines = np.ones((len(wfs._row_factors), size, size), np.complex64)
    column_lines = np.ones((len(wfs._groups), wfs._columns.size, size), np.complex64)

    def row_pass(block):
        return lambda: kernels.row_pass(focal, wfs._row_factors, wfs._columns, block, rows)

    def column_pass(block):
        arguments = (wfs._groups, wfs._column_factors, wfs._row_starts, wfs._band, block)
        return lambda: kernels.column_pass(rows, *arguments, kernels.POWER, unused, power)

    result = {
        "system": config.system,
        "focal_grid": size,
        "row_block": wfs.row_block,
        "column_block": wfs.column_block,
        "frame_ms": median_ms(lambda: wfs.image_of_fields(field), args.repeats),
        "focal_ms": median_ms(lambda: wfs.to_focal.transform_padded(field), args.repeats),
        "row_pass_ms": median_ms(row_pass(wfs.row_block), args.repeats),
        "row_fft_ms": median_ms(lambda: backend.fft_in_place(row_lines, axis=2), args.repeats),
        "column_pass_ms": median_ms(column_pass(wfs.column_block), args.repeats),
        "column_fft_ms": median_ms(
            lambda: backend.fft_in_place(column_lines, axis=2), args.repeats
        ),
    }
    if args.reference:
        stock = PyramidOptics.of(config, grid, method="shifted")
        wavefront = hcipy.Wavefront(
            hcipy.Field(field[0].ravel().astype(complex), grid), config.wfs_wavelength
        )
        result["reference_frame_ms"] = median_ms(lambda: stock.image(wavefront), 3)
        result["speedup"] = result["reference_frame_ms"] / result["frame_ms"]
    if args.sweep:
        result["row_pass_ms_by_block"] = {
            b: median_ms(row_pass(b), args.repeats) for b in (8, 16, 32, 64, 128, 256)
        }
        result["column_pass_ms_by_block"] = {
            b: median_ms(column_pass(b), args.repeats) for b in (4, 8, 16, 32, 64)
        }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
