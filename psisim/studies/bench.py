"""Timing of full-fidelity loop steps, stage by stage, against the FFTs a step cannot avoid.

A full-fidelity step is what a run does every 1 ms: all modulation positions of the pyramid, the
slopes and the reconstruction, the DM, the turbulence, the science PSF and the coronagraphic image,
and adding the images to the exposure sums (``io``). The floor is what a step cannot avoid at the
chosen grids: the bare FFTs of the fast engine's grids and pruning (`fft_passes`) plus one read of
the reconstructor at its storage precision (`psisim.control.reconstructor.stream_seconds`), each
measured in the same run on the same backend.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from psisim.control.predictive import PredictiveController
from psisim.engines.loop import STAGES, StageTimer
from psisim.products.run import Accumulator


def median_seconds(work, repeats: int):
    """The median wall time of ``repeats`` calls of ``work()`` [s], and what the last returned."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = work()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def time_steps(loop, steps_per_second: int, steps: int) -> tuple[float, dict]:
    """Median step time and median time per stage over ``steps`` steps (after a warm-up), the
    images added to exposures of ``steps_per_second`` frames as a run adds them."""
    accumulator = Accumulator(loop.camera.shape, steps_per_second)
    timer = StageTimer()
    totals = []
    with loop.stepping():  # as a run steps
        loop.step(timer)  # warm-up: caches, FFT plans
        timer.seconds.clear()
        for _ in range(steps):
            start = time.perf_counter()
            frame = loop.step(timer)
            with timer("io"):
                accumulator.add(frame)
            totals.append(time.perf_counter() - start)
    stages = {name: statistics.median(timer.seconds[name]) for name in (*STAGES, "io")}
    return statistics.median(totals), stages


def prime_predictors(loop, fit: bool = True, seed: int = 0) -> dict | None:
    """Make a loop's predictive controller (if it has one) predict from its first step, so that
    `time_steps` times the prediction, from a window of random telemetry; with ``fit``, its
    predictor fitted on that window first, the fit timed (it runs once a refresh; a prediction
    costs the same whatever its coefficients, so a second engine need not fit again). Returns
    the fit's seconds and the frames between fits, or None for a loop without one or no fit."""
    controller = next((c for c in loop.controllers if isinstance(c, PredictiveController)), None)
    if controller is None:
        return None
    rng = np.random.default_rng(seed)
    telemetry = rng.normal(size=(controller.window, len(controller.commands)))
    fitted = None
    if fit:
        fit_seconds, _ = median_seconds(lambda: controller.predictor.fit(telemetry), 1)
        fitted = {"predictor_fit_s": fit_seconds, "predictor_refresh_frames": controller.refresh}
    controller.predict_from_now(telemetry)
    return fitted


def fft_passes(loop) -> list[tuple[tuple[int, ...], int]]:
    """The 1-D FFT batches of one fast-engine step at its grids, as (array shape, axis): what a
    step cannot avoid once its grids and its pruning are chosen.

    Pyramid: the pupil field to the focal plane (along x over the N_in input rows, along y over
    all M columns), the row pass of each distinct row factor (M x M; of each position for masks
    that are not separable), the column pass of each modulation position over the detector
    columns kept. PSF and coronagraphic image: the pupil (or Lyot) field to the image (N_in rows,
    then the N_out columns kept). Vortex: its coarse filter forward and back (N rows and all S
    columns, each way).
    """
    wfs, camera = loop.pyramid.optics, loop.camera
    pupil, focal = wfs.to_focal.input_size, wfs.to_focal.size
    image, kept = camera.to_image.size, camera.to_image.output_size
    vortex = camera.vortex.size
    image_passes = [((pupil, image), 1), ((image, kept), 0)]
    return [
        ((pupil, focal), 1),
        ((focal, focal), 0),
        ((wfs.row_transforms, focal, focal), 2),
        ((wfs.positions, wfs.kept_columns, focal), 2),
        *image_passes,
        ((pupil, vortex), 1),
        ((vortex, vortex), 0),
        ((vortex, vortex), 0),
        ((pupil, vortex), 1),
        *image_passes,
    ]


def fft_floor(loop, repeats: int = 20) -> float:
    """Median time of the bare FFTs of one fast-engine step (`fft_passes`), same backend."""
    backend = loop.pyramid.optics.backend
    xp = backend.xp
    rng = np.random.default_rng(0)

    def array(shape):
        return xp.asarray(rng.normal(size=shape) + 1j * rng.normal(size=shape), np.complex64)

    inputs = [(array(shape), axis) for shape, axis in fft_passes(loop)]

    def passes():
        for data, axis in inputs:
            backend.fft_in_place(data, axis=axis)

    return median_seconds(passes, repeats)[0]
