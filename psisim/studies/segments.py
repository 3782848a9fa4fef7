"""A long run as contiguous time segments run as Dask tasks, assembled into one run folder.

`segment_bounds` cuts the run's steps into N segments on whole seconds (the per-second image
planes). Segment k records steps ``(start, end]``. It starts at ``start`` minus the burn-in from
the atmosphere and the non-atmospheric errors as the sequential run holds them there
(`psisim.engines.loop.Loop.skip_to`: frozen flow, the layers moved without the optics) and a
flat DM, closes the loop over the burn-in, discards those frames and records its own. The first
segment starts at 0 as the sequential run does and is the same as its first part. Photon noise: the
first segment draws the sequential run's; segment k > 0 its own stream, seeded by (seed, k).

All segments share one calibration (made before any segment starts). Each finished segment is
kept as ``RUN/segments/NNN.pkl`` (its telemetry, image planes and last frame), so a run that is
interrupted resumes with the segments not yet kept; when all are there, they are assembled in
time order into the ordinary products of the run folder (`psisim.products.run.Run`), ``run.json``
records the segments and the burn-in, and the kept segments are removed.
"""

from __future__ import annotations

import itertools
import pickle
import shutil
import time
from pathlib import Path

import numpy as np

from psidesign.errors import DesignError
from psidesign.files import write_atomically
from psisim.products.run import Accumulator, Run, held_interrupts, read_checkpoint

SEGMENTS_FOLDER = "segments"
_POLL_S = 0.5  # how often the client looks at its segments and at interrupts


def segment_bounds(config, count: int) -> list[tuple[int, int]]:
    """The (start, end] steps of ``count`` segments on whole seconds of the run."""
    per_plane = config.steps_per_second
    planes = -(-config.steps // per_plane)
    if not 1 <= count <= planes:
        raise DesignError(
            f"--segments {count}: a run of {planes} s splits into 1 to {planes} segments "
            "(each a whole number of seconds)"
        )
    edges = [min(config.steps, round(k * planes / count) * per_plane) for k in range(count + 1)]
    return list(itertools.pairwise(edges))


def segment_path(folder, index: int) -> Path:
    """Where finished segment ``index`` of the run in ``folder`` is kept."""
    return Path(folder) / SEGMENTS_FOLDER / f"{index:03d}.pkl"


def run_segment(
    config, folder: str, store_root: str, engine_name: str, index: int, bounds, burn_in_steps: int
) -> str:
    """Run segment ``index`` of ``bounds`` (start, end] and keep it; a kept segment is reused.
    Runs on a Dask worker; returns the path of the kept segment."""
    from psisim.control.calibration import CalibrationStore
    from psisim.engines.assembly import engine_kind

    path = segment_path(folder, index)
    if path.exists():
        return str(path)
    start, end = bounds
    wall_start = time.perf_counter()
    loop = engine_kind(engine_name).build(config, CalibrationStore(store_root))
    if index > 0:
        loop.reseed_noise("pyramid", np.random.default_rng([config.seed, index]))
    loop.skip_to(max(0, start - burn_in_steps))
    accumulator = Accumulator(loop.camera.shape, config.steps_per_second)
    with loop.stepping():
        while loop.step_index < end:
            frame = loop.step()
            if loop.step_index > start:
                accumulator.add(frame)
    accumulator.close_plane()
    kept = {"bounds": (start, end), "accumulator": accumulator}
    kept["wall_time_s"] = time.perf_counter() - wall_start
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda tmp: tmp.write_bytes(pickle.dumps(kept, protocol=5)))
    return str(path)


def assembled(parts: list[dict], shape, steps_per_plane: int) -> Accumulator:
    """One accumulator of the kept segments, in time order."""
    whole = Accumulator(shape, steps_per_plane)
    for part in sorted(parts, key=lambda p: p["bounds"]):
        accumulator = part["accumulator"]
        for column, values in accumulator.telemetry.items():
            whole.telemetry[column].extend(values)
        whole.psf_planes += accumulator.psf_planes
        whole.coronagraph_planes += accumulator.coronagraph_planes
        whole.plane_steps += accumulator.plane_steps
        whole.last = accumulator.last
        if whole.maps is None:
            whole.maps = accumulator.maps
        else:
            whole.maps.include(accumulator.maps)
    return whole


def execute_segmented(
    run: Run, loop, config, store_root, client, count: int, burn_in: float, report=print
) -> dict:
    """Run (or finish) ``run`` as ``count`` segments on ``client`` and write its products.

    ``loop`` is the run's loop of ``config``, built (and so calibrated, into the store at
    ``store_root``) in this process before any segment starts: the segments find the
    calibration there, and the products are written with its camera and pyramid."""
    record = run.record
    bounds = segment_bounds(config, count)
    burn_in_steps = round(burn_in * config.frame_rate)
    record["segments"] = {"count": count, "burn_in_s": burn_in, "bounds": bounds}
    # Absolute paths: a worker's working folder is its own, not this process's.
    folder, store_root = str(run.folder.resolve()), str(Path(store_root).resolve())
    wall_start, wall_before = time.perf_counter(), record.get("wall_time_s", 0.0)
    run.write_record(record)  # before any segment: a resumed run is segmented the same way
    futures = [
        client.submit(
            run_segment,
            config,
            folder,
            store_root,
            record["engine"],
            index,
            segment,
            burn_in_steps,
            key=f"segment-{config.config_hash}-{index}",
            pure=False,
        )
        for index, segment in enumerate(bounds)
        if not segment_path(folder, index).exists()
    ]
    done = count - len(futures)
    report(f"segments: {done} of {count} kept, {len(futures)} to run")
    try:
        with held_interrupts() as interrupted:  # SIGINT or SIGTERM: stop, keep what is done
            while futures:
                for future in [f for f in futures if f.done()]:
                    future.result()  # a failed segment fails the run (the others stay kept)
                    futures.remove(future)
                    done += 1
                    report(f"segments: {done} of {count} kept")
                if interrupted():
                    raise KeyboardInterrupt
                time.sleep(_POLL_S)
    finally:
        record["wall_time_s"] = wall_before + time.perf_counter() - wall_start
        run.write_record(record)
    parts = []
    for index in range(count):
        parts.append(read_checkpoint(segment_path(folder, index)))
    accumulator = assembled(parts, loop.camera.shape, config.steps_per_second)
    record["segments"]["wall_time_s"] = [part["wall_time_s"] for part in parts]
    record = run.finish(loop, config, accumulator, record)
    shutil.rmtree(Path(folder) / SEGMENTS_FOLDER)  # the products now hold all of it
    return record
