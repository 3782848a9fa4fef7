"""A non-editable `pip install .` into a fresh environment gives working commands anywhere."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parents[1]
SHIPPED = ["pyproject.toml", "README.md", "psidesign", "psisim", "budgets", "reports"]


def test_wheel_install_runs_from_any_directory(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    for name in SHIPPED:
        origin = REPOSITORY / name
        if origin.is_dir():
            shutil.copytree(origin, source / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(origin, source / name)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", venv], check=True)
    # The fresh environment borrows this one's third-party packages through a .pth file. Only
    # the paths are added: the .pth files there (this checkout's editable install) stay inactive.
    site_packages = next(venv.glob("lib/python*/site-packages"))
    borrowed = [p for p in sys.path if p.endswith("site-packages")]
    (site_packages / "borrowed.pth").write_text("\n".join(borrowed) + "\n")
    python = venv / "bin" / "python"
    install = [sys.executable, "-m", "pip", "--python", python, "install", "--quiet"]
    install += ["--no-deps", "--no-build-isolation", "--disable-pip-version-check", source]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    shutil.rmtree(source)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    located = subprocess.run(
        [python, "-c", "import psidesign, psisim; print(psidesign.__file__, psisim.__file__)"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for path in located:
        assert Path(path).is_relative_to(site_packages), path
    result = subprocess.run(
        [venv / "bin" / "psidesign", "relay", "--system", "keck2", "--format", "json"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["wfs_pupil_px"] == 40
    psi_red = subprocess.run(
        [venv / "bin" / "psidesign", "relay", "--format", "json"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(psi_red.stdout)["ellipse_focal_length_mm"] == pytest.approx(2700.0)
    assert subprocess.run([venv / "bin" / "psisim", "--version"], cwd=elsewhere).returncode == 0
    # The report's templates come from the wheel, not from this checkout.
    report = subprocess.run(
        [venv / "bin" / "psidesign", "report", "--system", "keck2", "--out", "keck2.html"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
    )
    assert report.returncode == 0, report.stderr
    assert "<h1>keck2 design report</h1>" in (elsewhere / "keck2.html").read_text()
