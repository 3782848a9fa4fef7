"""Segmented runs (`psisim run --segments N`): time segments as Dask tasks, one run folder."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits
from astropy.table import Table

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psisim.config import simulation_config
from psisim.engines import fast
from psisim.products.exposures import contrast_of_run
from psisim.studies.segments import segment_bounds, segment_path

PSISIM = str(Path(sys.executable).parent / "psisim")
#: A small Keck II (its optics at 2x, as the definition's): the segments' bookkeeping is what
#: these runs test, in a fifth of the full configuration's time.
SMALL = ["--set", "dm.actuators_across=16", "--set", "wfs.pupil_px=32"]
SMALL += ["--set", "wfs.modulation_steps=12"]


def _keck(duration=3.0, **changes):
    system = load_system("keck2")
    config = simulation_config(system, scenario_for(system, None), duration)
    return dataclasses.replace(config, **changes)


def test_segments_fall_on_whole_seconds_and_bad_counts_are_refused():
    config = _keck(duration=3.5)  # 3500 steps: four planes, the last one half a second
    assert segment_bounds(config, 2) == [(0, 2000), (2000, 3500)]
    assert segment_bounds(config, 4) == [(0, 1000), (1000, 2000), (2000, 3000), (3000, 3500)]
    for count in (0, 5):
        with pytest.raises(DesignError, match="splits into 1 to 4 segments"):
            segment_bounds(config, count)


def test_skipping_to_a_step_holds_what_stepping_there_holds():
    # Frozen flow with whole-pixel extrusions (10 m/s over 0.27 m pixels: one every ~27 steps)
    # and segment pistons redrawn every 50 ms: jumping to step 300 equals stepping there.
    config = _keck(segment_piston_refresh=0.05)
    stepped = fast.build(config, None, calibrated=False).disturbances
    skipped = fast.build(config, None, calibrated=False)
    for index in range(1, 301):
        for disturbance in stepped.values():
            disturbance.wavefront(index / config.frame_rate)
    skipped.skip_to(300)
    assert skipped.step_index == 300
    expected = stepped["atmosphere"].phase(1.0)
    after = skipped.disturbances["atmosphere"].phase(1.0)
    assert np.max(np.abs(after - expected)) < 1e-9 * np.max(np.abs(expected))
    now = 301 / config.frame_rate
    aberrations = skipped.disturbances["aberrations"]
    assert np.array_equal(aberrations.wavefront(now), stepped["aberrations"].wavefront(now))


def _run(out, *extra, calibration, check=True):
    arguments = [PSISIM, "run", "--system", "keck2", *SMALL, "--duration", "3", "--out", str(out)]
    arguments += ["--calibration-dir", str(calibration), *extra]
    return subprocess.run(arguments, capture_output=True, text=True, timeout=600, check=check)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A sequential 3 s Keck II run and the same run as 3 segments on 2 local workers."""
    root = tmp_path_factory.mktemp("segments")
    calibration = root / "calibration"
    _run(root / "sequential", calibration=calibration)
    _run(root / "segmented", "--segments", "3", "--workers", "2", calibration=calibration)
    return root


@pytest.mark.slow
def test_a_segmented_run_is_the_sequential_run_within_its_scatter(runs):
    sequential = Table.read(runs / "sequential" / "telemetry.ecsv")
    segmented = Table.read(runs / "segmented" / "telemetry.ecsv")
    assert np.array_equal(segmented["time_s"], sequential["time_s"])
    # The first segment starts at 0 as the sequential run does: the same steps, to the round-off
    # of the two processes' thread counts (the main process's BLAS threads, a worker's one),
    # until a pixel's expected photon count, changed in its last bits, takes its Poisson draw
    # another number of uniforms and the noise streams part: then the same loop under another
    # draw of the same noise. Measured (AMD EPYC, issue 27): 1.2e-13 over the first 10 steps,
    # parted at step 50-100, 0.52% at most over the first second.
    first = np.abs(segmented["wfe_nm"][:1000] / sequential["wfe_nm"][:1000] - 1)
    assert np.max(first[:10]) < 1e-9 and np.max(first) < 0.05
    per_second = [
        np.asarray(t["strehl"]).reshape(3, 1000).mean(axis=1) for t in (sequential, segmented)
    ]
    scatter = np.std(per_second[0])
    assert abs(per_second[1].mean() - per_second[0].mean()) < scatter
    first, _, _ = contrast_of_run(runs / "sequential", 1.0)
    second, _, _ = contrast_of_run(runs / "segmented", 1.0)
    assert first.n_exposures == second.n_exposures == 3
    assert np.all((second.median >= first.p16) & (second.median <= first.p84))
    record = json.loads((runs / "segmented" / "run.json").read_text())
    assert record["status"] == "complete" and record["segments"]["count"] == 3
    assert record["segments"]["burn_in_s"] == 0.1
    assert not (runs / "segmented" / "segments").exists()  # assembled, then removed


@pytest.mark.slow
def test_a_killed_segmented_run_resumes_to_the_same_products(runs):
    folder = runs / "killed"
    calibration = ["--calibration-dir", str(runs / "calibration")]
    arguments = [
        PSISIM,
        "run",
        "--system",
        "keck2",
        *SMALL,
        "--duration",
        "3",
        "--out",
        str(folder),
    ]
    arguments += [*calibration, "--segments", "3", "--workers", "1"]
    process = subprocess.Popen(arguments, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not segment_path(folder, 0).exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "continue with --resume" in stderr
    assert json.loads((folder / "run.json").read_text())["status"] == "interrupted"
    kept = sorted(p.name for p in (folder / "segments").iterdir())
    assert "000.pkl" in kept and len(kept) < 3
    resumed = subprocess.run(
        [PSISIM, "run", "--resume", "--out", str(folder), "--workers", "2", *calibration],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"segments: {len(kept)} of 3 kept, {3 - len(kept)} to run" in resumed.stderr
    # Same segments, other processes, other times: the same products to the bit.
    for name in ("telemetry.ecsv", "coronagraph.fits"):
        ours, theirs = folder / name, runs / "segmented" / name
        if name.endswith(".ecsv"):
            assert np.array_equal(Table.read(ours)["strehl"], Table.read(theirs)["strehl"])
        else:
            assert np.array_equal(fits.getdata(ours), fits.getdata(theirs))


def test_segmenting_refuses_bad_input_before_writing(tmp_path, run_cli):
    for extra, message in (
        (["--segments", "0"], "splits into 1 to 3 segments"),
        (["--segments", "2", "--burn-in", "-1"], "--burn-in -1"),
        (["--segments", "2", "--workers", "0"], "--workers 0"),
    ):
        result = run_cli(
            "psisim", "run", "--system", "keck2", "--duration", "3", "--out", "x", *extra
        )
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()
