"""`psidesign relay` run as a user runs it: a subprocess in an empty folder."""

import csv
import io
import json

import pytest

CONTRACT_KEYS = {
    "dm_pupil_diameter_mm",
    "projected_actuator_pitch_m",
    "ellipse_focal_length_mm",
    "object_distance_mm",
    "image_distance_mm",
    "output_f_number",
    "pupil_image_distance_m",
    "pupil_to_focus_m",
    "wfs_f_number",
    "wfs_pupil_px",
    "wfs_pupil_separation_px",
    "detector_px",
    "fov_arcsec",
    "requirements",
}


def test_json_contract(run_cli):
    result = run_cli("psidesign", "relay", "--format", "json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert CONTRACT_KEYS <= set(document)
    expected = {
        "dm_pupil_diameter_mm": 180.0,
        "projected_actuator_pitch_m": 0.25,
        "ellipse_focal_length_mm": 2700.0,
        "object_distance_mm": 4050.0,
        "image_distance_mm": 8100.0,
        "output_f_number": 30.0,
        "pupil_image_distance_m": 2.7,
        "pupil_to_focus_m": 5.4,
        "reference_pupil_to_focus_m": 5.1,
        "wfs_f_number": 60.0,
        "wfs_pupil_px": 156,
        "wfs_pupil_separation_px": 234,
        "detector_px": 512,
        "fov_arcsec": 10.0,
    }
    for key, value in expected.items():
        assert document[key] == pytest.approx(value), key
    assert document["exit_pupil_distance_m"] is None
    assert document["exit_pupil_at_infinity"] is True
    for requirement in document["requirements"]:
        assert set(requirement) >= {"name", "required", "achieved", "passed"}
        assert requirement["passed"] is True
    assert document["detector_layouts"]["4-sided"]["fits"] is True


def test_what_if_from_the_command_line(run_cli):
    result = run_cli("psidesign", "relay", "--set", "dm.actuators_across=128", "--format", "json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["dm_pupil_diameter_mm"] == pytest.approx(192.0)


def test_keck_says_what_it_lacks(run_cli):
    result = run_cli("psidesign", "relay", "--system", "keck2", "--format", "json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert CONTRACT_KEYS <= set(document)
    assert document["ellipse_focal_length_mm"] is None
    assert document["dm_pupil_diameter_mm"] is None
    assert document["wfs_pupil_px"] == 40
    table = run_cli("psidesign", "relay", "--system", "keck2").stdout
    assert "no [relay] in the definition" in table
    assert "2700" not in table


def test_table_csv_and_markdown_carry_the_same_numbers(run_cli):
    table = run_cli("psidesign", "relay").stdout
    assert "2700" in table and "8100" in table and "the paper quotes 5.1 m" in table
    assert "pass" in table and "FAIL" not in table
    rows = list(
        csv.DictReader(io.StringIO(run_cli("psidesign", "relay", "--format", "csv").stdout))
    )
    by_key = {row["key"]: row for row in rows if row["key"]}
    assert float(by_key["ellipse_focal_length_mm"]["value"]) == pytest.approx(2700.0)
    assert by_key["ellipse_focal_length_mm"]["unit"] == "mm"
    assert sum(row["section"] == "requirements" for row in rows) == 6
    markdown = run_cli("psidesign", "relay", "--format", "markdown").stdout
    assert markdown.startswith("| section | quantity | value | unit | note |")
    assert "| relay | ellipse focal length | 2700 | mm |" in markdown


def test_plot_writes_a_png(run_cli, tmp_path):
    result = run_cli("psidesign", "relay", "--plot", "layout.png")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "layout.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert [p.name for p in tmp_path.iterdir()] == ["layout.png"]  # no temporary left behind


@pytest.mark.parametrize(
    "args",
    [
        ["--system", "no-such-system"],
        ["--system", "missing.toml"],
        ["--set", "dm.colour=red"],
        ["--set", "scenario.atmosphere.seeing=0.7 arcsec"],  # the relay uses no scenario
        ["--set", "wfs.pupil_px=0"],
        ["--set", "wfs.pupil_px=300"],
        ["--set", "telescope.diameter=30"],
        ["--format", "yaml"],
        ["--system", "keck2", "--plot", "layout.png"],
    ],
)
def test_bad_input_is_one_line_and_status_2_and_keeps_existing_files(run_cli, tmp_path, args):
    existing = tmp_path / "layout.png"
    existing.write_bytes(b"an earlier figure")
    result = run_cli("psidesign", "relay", "--plot", "layout.png", *args)
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert existing.read_bytes() == b"an earlier figure"


def test_plot_into_a_missing_folder_is_refused(run_cli, tmp_path):
    result = run_cli("psidesign", "relay", "--plot", "no/such/folder/layout.png")
    assert result.returncode == 2
    assert "does not exist" in result.stderr


def test_psisim_command_is_installed(run_cli):
    assert run_cli("psisim", "--version").returncode == 0


def test_relay_check_exits_1_when_a_requirement_fails(run_cli):
    # 128 actuators at 1.5 mm: the relay's field and the WFS sampling fail (two FAILs).
    failing = run_cli("psidesign", "relay", "--set", "dm.actuators_across=128", "--check")
    assert failing.returncode == 1
    assert failing.stderr.strip() == (
        "psidesign: requirement failed: unvignetted field of view; WFS pixels per actuator "
        "across the pupil"
    )
    assert failing.stdout.count("FAIL") == 2  # the table is still printed
    table_only = run_cli("psidesign", "relay", "--set", "dm.actuators_across=128")
    assert table_only.returncode == 0 and table_only.stdout == failing.stdout
    assert run_cli("psidesign", "relay", "--check").returncode == 0  # PSI-Red meets all six


@pytest.mark.parametrize(
    "key, expected",
    [
        ("dm.actuatros_across", "did you mean 'dm.actuators_across'"),
        ("dmm.actuators_across", "did you mean 'dm.actuators_across'"),
        ("scenario.atmosphere.seeeing", "did you mean 'seeing'?"),
        ("colour", "no close match among"),
    ],
)
def test_an_unknown_key_names_the_closest_keys_not_all_of_them(run_cli, key, expected):
    result = run_cli("psidesign", "budget", "--set", f"{key}=1")
    assert result.returncode == 2
    assert expected in result.stderr
    assert len(result.stderr) < 400, result.stderr  # not the 57 known keys one by one
    assert "dm.actuator_pitch, dm.actuators_across" not in result.stderr


def test_relay_refuses_a_scenario_key_naming_the_commands_that_take_it(run_cli):
    result = run_cli("psidesign", "relay", "--set", "scenario.atmosphere.seeing=1 arcsec")
    assert result.returncode == 2
    assert "relay uses no scenario" in result.stderr and "budget and report" in result.stderr


def test_report_budget_takes_scenario_keys(run_cli, tmp_path):
    """The report's budget is the system's default scenario with the scenario. keys applied:
    worse seeing, a larger servo-lag and fitting error than the default report's."""
    default = run_cli("psidesign", "report", "--system", "keck2", "--out", "a.html")
    seeing = run_cli(
        "psidesign", "report", "--system", "keck2", "--out", "b.html",
        "--set", "scenario.atmosphere.seeing=1.2 arcsec",
    )  # fmt: skip
    assert default.returncode == 0 and seeing.returncode == 0, seeing.stderr
    budget = run_cli(
        "psidesign", "budget", "--system", "keck2", "--format", "json",
        "--set", "scenario.atmosphere.seeing=1.2 arcsec",
    )  # fmt: skip
    total = json.loads(budget.stdout)["total_wfe_nm"]
    assert f">{total:.4g}<" in (tmp_path / "b.html").read_text()
    assert (tmp_path / "a.html").read_text() != (tmp_path / "b.html").read_text()
