"""Parameter sweeps on a real dask.distributed LocalCluster of 2 worker processes: the summary
agrees with running the points one by one, calibrations are shared, a failing point does not stop
the others, and a sweep killed midway resumes without redoing its finished points."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from astropy.table import Table

from psisim.control.calibration import CalibrationStore
from psisim.products.run import simulate
from psisim.studies.sweep import load_sweep, make_client, point_seed, run_sweep, summarise_run

SMALL = '["dm.actuators_across=16", "wfs.pupil_px=32", "wfs.modulation_steps=12", '
SMALL += '"scenario.duration={duration}"]'


def _sweep_file(tmp_path, body: str, duration: str = "20 ms") -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(
        f'name = "tiny"\nsystem = "keck2"\nseed = 11\nset = {SMALL.format(duration=duration)}\n'
        + body
    )
    return path


GRID = '[grid]\n"scenario.guide_star.magnitude" = [4, 9]\nseed = [1, 2]\n'


@pytest.fixture(scope="module")
def client():
    client = make_client(None, 2)
    yield client
    client.close()
    client.cluster.close()


@pytest.mark.slow
def test_the_summary_matches_the_points_run_one_by_one(tmp_path, client):
    sweep = load_sweep(_sweep_file(tmp_path, GRID))
    store = tmp_path / "calibration"
    lines = []
    rows = run_sweep(sweep, tmp_path / "out", client, store, lines.append)
    assert [row["status"] for row in rows] == ["done"] * 4
    assert lines[-1] == "points: 4/4 done, 0 running or queued, 0 failed"
    # One calibration for the four points (they share the calibration key).
    assert len(list((store / "reconstructor").glob("*.npz"))) == 1
    seeds = [point.config.seed for point in sweep.points]
    assert len(set(seeds)) == 4
    assert seeds[0] == point_seed(11, {"scenario.guide_star.magnitude": 4, "seed": 1})
    for point, row in zip(sweep.points, rows, strict=True):
        alone = tmp_path / "alone" / point.name
        simulate(point.config, alone, CalibrationStore(store))
        expected = summarise_run(alone, point.assignments)
        # Dask's workers run BLAS on one thread: float32 sums may differ in their last bits.
        for key in ("mean_strehl", "mean_wfe_nm", "contrast_2_lambda_d", "contrast_5_lambda_d"):
            assert row[key] == pytest.approx(expected[key], rel=1e-6), key
    csv = Table.read(tmp_path / "out" / "summary.csv", format="ascii.csv")
    parquet = Table.read(tmp_path / "out" / "summary.parquet", format="parquet")
    assert list(csv["point"]) == [p.name for p in sweep.points] == list(parquet["point"])
    assert list(csv["seed"]) == [1, 2, 1, 2]
    assert np.allclose(csv["mean_strehl"], [row["mean_strehl"] for row in rows], rtol=1e-12)
    assert np.allclose(parquet["contrast_5_lambda_d"], csv["contrast_5_lambda_d"], rtol=1e-12)
    for key in ("scenario_guide_star_magnitude", "seed"):
        assert (tmp_path / "out" / f"contrast_vs_{key}.png").read_bytes()[:4] == b"\x89PNG"


def test_a_failing_point_is_reported_and_the_others_finish(tmp_path, client):
    points = (
        '[[points]]\n"scenario.guide_star.magnitude" = 4\n'
        '[[points]]\n"dm.actuators_across" = 600\n"wfs.pupil_px" = 800\n'  # beyond this machine
        '[[points]]\n"scenario.guide_star.magnitude" = 6\n'
    )
    sweep = load_sweep(_sweep_file(tmp_path, points))
    rows = run_sweep(sweep, tmp_path / "out", client, tmp_path / "calibration", lambda _: None)
    assert [row["status"] for row in rows] == ["done", "failed", "done"]
    assert "the fast engine needs an estimated" in rows[1]["error"] and "GiB" in rows[1]["error"]
    csv = Table.read(tmp_path / "out" / "summary.csv", format="ascii.csv")
    assert list(csv["status"]) == ["done", "failed", "done"]
    assert np.isnan(csv["mean_strehl"][1]) and csv["mean_strehl"][0] > 0


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('[grid]\n"dm.actuators_across" = []\n', "expected a non-empty list"),
        ('[grid]\n"dm.no_such_key" = [1]\n', "point 0 (dm.no_such_key=1)"),
        ("", "give either a [grid] or a list of [[points]]"),
        ('[grid]\n"scenario.atmosphere.seeing" = ["-1 arcsec"]\n', "positive angle"),
    ],
)
def test_bad_sweep_files_are_refused_before_a_cluster_starts(tmp_path, run_cli, body, message):
    result = run_cli("psisim", "sweep", str(_sweep_file(tmp_path, body)), "--out", "out")
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_killed_sweep_resumes_without_redoing_finished_points(tmp_path):
    path = _sweep_file(tmp_path, GRID, duration="0.4 s")
    out, store = tmp_path / "out", tmp_path / "calibration"
    command = [str(Path(sys.executable).parent / "psisim"), "sweep", str(path), "--out", str(out)]
    command += ["--workers", "1", "--calibration-dir", str(store)]
    process = subprocess.Popen(
        command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    finished = {}
    deadline = time.monotonic() + 240
    while not finished and time.monotonic() < deadline:
        for record in out.glob("point-*/run.json"):
            document = json.loads(record.read_text())
            if document.get("status") == "complete":
                finished[record.parent.name] = document["finished"]
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)  # the sweep and its worker processes
    process.wait()
    assert finished, "no point finished before the deadline"
    assert not (out / "summary.csv").exists()
    again = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    lines = again.stderr.splitlines()
    first_progress = next(line for line in lines if line.startswith("points:"))
    assert int(first_progress.split()[1].split("/")[0]) >= len(finished)
    for name, stamp in finished.items():  # not run again
        assert json.loads((out / name / "run.json").read_text())["finished"] == stamp
    csv = Table.read(out / "summary.csv", format="ascii.csv")
    assert list(csv["status"]) == ["done"] * 4


def test_the_smoke_example_is_four_20_ms_points_of_the_full_keck_configuration():
    sweep = load_sweep(Path(__file__).resolve().parents[3] / "examples" / "sweep-smoke.toml")
    assert [p.assignments for p in sweep.points] == [
        {"scenario.guide_star.magnitude": m, "seed": s} for m in (4, 8) for s in (1, 2)
    ]
    for point in sweep.points:
        config = point.config
        assert (config.system, config.duration, config.steps) == ("keck2", 0.02, 20)
        assert (config.actuators_across, config.pupil_px, config.modulation_steps) == (21, 40, 24)
    assert len({p.config.calibration_key for p in sweep.points}) == 1


def test_a_sweep_runs_on_an_existing_scheduler(tmp_path, client, run_cli):
    points = "[[points]]\nseed = 1\n[[points]]\nseed = 2\n"
    path = _sweep_file(tmp_path, points)
    result = run_cli(
        "psisim", "sweep", str(path), "--scheduler", client.scheduler.address,
        "--out", "out", "--calibration-dir", str(tmp_path / "calibration"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "out/summary.csv: 2 points done, 0 failed"
    # The relative --out is the sweep's folder, not a folder of the workers' working directory.
    assert sorted(p.name for p in (tmp_path / "out").glob("point-*")) == [
        point.name for point in load_sweep(path).points
    ]
    assert "points: 2/2 done, 0 running or queued, 0 failed" in result.stderr
    assert client.submit(sum, [1, 2]).result() == 3  # the sweep left the cluster it was lent up
