"""Every psisim command fed an output folder or a calibration store it cannot write (an existing
file, a folder under a file, a folder where nothing can be made) refuses in one line on stderr,
with status 2, before it computes anything and with nothing written; and the other inputs issue
27 found accepted or misleading (a negative seed, a damaged calibration product, nonsense
magnitudes, figure formats, tables wider than a terminal)."""

import hashlib
import json
import math
import shutil
import zipfile
from pathlib import Path

import pytest

from psidesign.cli import main as psidesign_main
from psisim.cli import main as psisim_main

REPOSITORY = Path(__file__).resolve().parents[1]
#: A small Keck II, so that a command that wrongly goes ahead costs seconds, not minutes.
SMALL = ["--set", "dm.actuators_across=16", "--set", "wfs.pupil_px=32"]
SMALL_KECK = ["--system", "keck2", *SMALL, "--set", "wfs.modulation_steps=12"]
CURVE = "separation_lambda_d,contrast\n2,1e-2\n5,1e-3\n"

#: The commands that write into a folder, and the option that names it ("WHERE" stands for it).
WRITERS = [
    ("run", *SMALL_KECK, "--duration", "0.01", "--out", "WHERE"),
    ("figures", "RUN", "--out", "WHERE"),
    ("sweep", "SWEEP", "--out", "WHERE"),
    ("tune-piston", *SMALL, "--reference", "curve.csv", "--grid", "100", "--out", "WHERE"),
    ("run", *SMALL_KECK, "--duration", "0.01", "--out", "run", "--calibration-dir", "WHERE"),
    ("calibrate", *SMALL_KECK, "--calibration-dir", "WHERE"),
    (
        "breakdown",
        *SMALL_KECK,
        "--duration",
        "0.02",
        "--burn-in",
        "0",
        "--calibration-dir",
        "WHERE",
    ),
    ("tune-piston", *SMALL, "--reference", "curve.csv", "--calibration-dir", "WHERE"),
    ("sweep", "SWEEP", "--out", "sweep", "--calibration-dir", "WHERE"),
]
#: What cannot be written into: an existing file, a folder under a file, a folder in /proc.
WHERE = {"existing file": "a-file", "under a file": "a-file/folder", "unwritable": "/proc/psisim"}


def _contents(folder):
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _one_line_refusal(capsys, status):
    captured = capsys.readouterr()
    assert status == 2, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("psisim: "), captured.err
    return lines[0]


@pytest.mark.parametrize("where", WHERE)
@pytest.mark.parametrize("command", WRITERS, ids=lambda c: f"{c[0]}-{c[-2]}")
def test_a_folder_that_cannot_be_written_is_refused_first(
    tmp_path, monkeypatch, capsys, small_keck_run, command, where
):
    (tmp_path / "a-file").write_text("not a folder\n")
    (tmp_path / "curve.csv").write_text(CURVE)
    shutil.copy(REPOSITORY / "examples/sweep-smoke.toml", tmp_path / "sweep.toml")
    run = tmp_path / "small-run"
    shutil.copytree(small_keck_run, run)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PSISIM_CALIBRATION_DIR", str(tmp_path / "store"))
    before = _contents(tmp_path)
    names = {"WHERE": WHERE[where], "RUN": str(run), "SWEEP": "sweep.toml"}
    line = _one_line_refusal(capsys, psisim_main([names.get(a, a) for a in command]))
    assert WHERE[where] in line
    assert _contents(tmp_path) == before  # nothing computed, nothing written


@pytest.mark.parametrize("where", WHERE)
def test_a_calibration_store_named_by_the_environment_is_refused_by_that_name(
    tmp_path, monkeypatch, capsys, where
):
    (tmp_path / "a-file").write_text("not a folder\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PSISIM_CALIBRATION_DIR", WHERE[where])
    arguments = ["run", *SMALL_KECK, "--duration", "0.01", "--out", "run"]
    line = _one_line_refusal(capsys, psisim_main(arguments))
    assert line.startswith("psisim: $PSISIM_CALIBRATION_DIR ")
    assert not (tmp_path / "run").exists()


def test_a_missing_parent_of_a_run_folder_is_made(tmp_path, monkeypatch, capsys):
    """As ``mkdir -p``: a run's --out may name folders that do not exist yet."""
    monkeypatch.chdir(tmp_path)
    arguments = ["run", *SMALL_KECK, "--duration", "0.005", "--out", "new/parent/run"]
    assert psisim_main([*arguments, "--calibration-dir", "new/store"]) == 0
    assert json.loads((tmp_path / "new/parent/run/run.json").read_text())["status"] == "complete"


def test_a_negative_seed_is_refused_before_a_run_folder_is_made(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    arguments = ["run", *SMALL_KECK, "--duration", "0.01", "--seed", "-1", "--out", "run"]
    line = _one_line_refusal(capsys, psisim_main(arguments))
    assert "--seed -1" in line
    assert not (tmp_path / "run").exists()


def test_a_truncated_calibration_product_is_named_and_no_run_is_started(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    store = ["--calibration-dir", "store"]
    assert psisim_main(["calibrate", *SMALL_KECK, *store]) == 0
    capsys.readouterr()
    (product,) = (tmp_path / "store/reconstructor").glob("*.npz")
    product.write_bytes(product.read_bytes()[: product.stat().st_size // 2])
    with pytest.raises(zipfile.BadZipFile):
        zipfile.ZipFile(product)
    arguments = ["run", *SMALL_KECK, "--duration", "0.01", "--out", "run", *store]
    line = _one_line_refusal(capsys, psisim_main(arguments))
    assert str(product.name) in line and "damaged calibration product" in line
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_dry_run_needs_no_folder_and_says_first_what_it_does(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    arguments = ["run", *SMALL_KECK, "--duration", "2", "--dry-run", "--calibration-dir", "store"]
    assert psisim_main(arguments) == 0
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert "2,000 steps" in lines[0] and "a dry run" in lines[0]
    assert "holds no calibration of this configuration: making it first" in lines[1]
    assert "no run written" in captured.out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store"]


def test_ctrl_c_of_a_dry_run_gives_no_resume_hint(tmp_path, monkeypatch, capsys):
    from psisim.cli import runs

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runs, "dry_run", interrupted)
    arguments = ["run", *SMALL_KECK, "--dry-run", "--calibration-dir", "store"]
    assert psisim_main(arguments) == 130
    assert capsys.readouterr().err.strip() == "psisim: interrupted"
    monkeypatch.setattr(runs, "built_loop", interrupted)  # a run stopped while it calibrates
    assert psisim_main(["run", *SMALL_KECK, "--out", "run", "--calibration-dir", "store"]) == 130
    assert capsys.readouterr().err.strip().endswith("continue with --resume --out run")


def test_a_run_of_another_configuration_is_refused_without_naming_make(
    tmp_path, monkeypatch, capsys, small_keck_run
):
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    shutil.copytree(small_keck_run, run)
    line = _one_line_refusal(capsys, psisim_main(["run", "--out", str(run), "--reuse"]))
    assert "another configuration" in line and "make" not in line


def test_a_negative_burn_in_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    status = psisim_main(["breakdown", *SMALL_KECK, "--burn-in", "-1", "--calibration-dir", "s"])
    assert "--burn-in -1" in _one_line_refusal(capsys, status)
    assert not (tmp_path / "s").exists()


# --- psidesign ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "arguments",
    [
        ["budget", "--magnitude", "40"],
        ["budget", "--magnitude", "-100"],
        ["budget", "--set", "scenario.guide_star.magnitude=30"],
        ["budget", "--set", "scenario.guide_star.science_magnitude=-9"],
    ],
)
def test_a_magnitude_no_star_has_is_refused(capsys, arguments):
    try:
        status = psidesign_main(arguments)
    except SystemExit as exit:  # argparse refuses by exiting
        status = exit.code
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1
    assert "expected a magnitude from -2 to 25" in err


def test_a_star_too_faint_to_close_the_loop_is_said_so():
    """The noise term alone a radian at the WFS wavelength is where the budget stops: PSI-Red's
    1 kHz loop crosses it between H = 13 and 14 (its noise grows as 10^(0.2 H))."""
    from psidesign.budget.error_budget import NOISE_TERM, compute_budget
    from psidesign.definitions.scenario import scenario_for
    from psidesign.definitions.system import load_system
    from psidesign.errors import DesignError

    system = load_system("psi-red")
    scenario = scenario_for(system, None)
    closed, open_ = compute_budget(system, scenario, 13), compute_budget(system, scenario, 14)
    radian_nm = 1650 / (2 * math.pi)  # at the 1.65 um WFS wavelength
    noise = {
        b.magnitude: next(t.wfe_nm for t in b.terms if t.name == NOISE_TERM)
        for b in (closed, open_)
    }
    assert noise[13] < radian_nm < noise[14]
    assert closed.too_faint is None and closed.require_closed_loop() is closed
    assert "too faint to close psi-red's loop at 1000 Hz" in open_.too_faint
    with pytest.raises(DesignError, match="too faint"):
        open_.require_closed_loop()


def test_the_budget_command_says_too_faint_instead_of_terms(run_cli):
    result = run_cli("psidesign", "budget", "--magnitude", "18")
    assert result.returncode == 2 and result.stdout == ""
    assert "H = 18 is too faint to close psi-red's loop" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(("name", "magic"), [("layout.pdf", b"%PDF"), ("layout.svg", b"<?xml")])
def test_a_plot_is_written_in_the_format_its_name_says(run_cli, tmp_path, name, magic):
    result = run_cli("psidesign", "relay", "--plot", name)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / name).read_bytes()[: len(magic)] == magic
    assert name in result.stderr  # where it was written


@pytest.mark.parametrize("name", ["layout.txt", "layout.xyz", "layout"])
def test_a_plot_of_another_format_is_refused_before_anything_is_written(run_cli, tmp_path, name):
    result = run_cli("psidesign", "relay", "--plot", name)
    assert result.returncode == 2 and result.stdout == ""
    assert ".png, .pdf, .svg" in result.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "arguments",
    [
        ["relay"],
        ["relay", "--system", "keck2"],
        ["budget"],
        ["budget", "--system", "keck2"],
        ["emissivity"],
        ["compare", "psi-red", "mirao"],
    ],
)
def test_tables_fit_a_terminal_of_100_columns(run_cli, arguments):
    table = run_cli("psidesign", *arguments).stdout
    assert max(len(line) for line in table.splitlines()) <= 100
    markdown = run_cli("psidesign", *arguments, "--format", "markdown").stdout

    def words(text: str) -> set[str]:
        return set(text.replace("\\|", " ").replace("|", " ").replace("**", " ").split())

    assert words(markdown) - {"---"} <= words(table)  # wrapped, never cut: every word is there
