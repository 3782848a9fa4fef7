"""`psidesign emissivity` and `psidesign compare` as a user runs them."""

import json

import pytest
from astropy.table import Table


def test_json_contract(run_cli):
    result = run_cli("psidesign", "emissivity", "--format", "json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    for name, surfaces, total in (("psi-red", 5, 0.12), ("mirao", 7, 0.16)):
        entry = document[name]
        assert entry["warm_surfaces"] == surfaces
        assert entry["emissivity_sum"] == total
        assert entry["emissivity_cascade"] < total
        assert 0 < entry["throughput"] < 1
        assert set(entry["background"]) == {"L", "M", "N"}
        assert entry["background"]["L"]["photons_per_s_per_arcsec2"] > 0
    assert document["time_ratio_sum"] == 0.75
    assert document["time_ratio_with_throughput"] == pytest.approx(0.7062, abs=1e-4)


def _blocks(text):
    return [block for block in text.split("\n\n") if block.strip()]


def test_csv_and_latex_parse_back(run_cli):
    csv_text = run_cli("psidesign", "emissivity", "--format", "csv").stdout
    surfaces, summary, ratios = (Table.read(b, format="ascii.csv") for b in _blocks(csv_text))
    assert len(surfaces) == 12
    assert list(summary["system"]) == ["psi-red", "mirao"]
    assert list(summary["emissivity, first-order sum"]) == [0.12, 0.16]
    assert ratios["value"][0] == 0.75
    latex = run_cli("psidesign", "emissivity", "--band", "L", "--format", "latex").stdout
    tables = [Table.read(b, format="ascii.latex") for b in _blocks(latex)]
    assert tables[1]["emissivity, cascade"][0] == pytest.approx(0.1145, abs=1e-4)
    assert "\\caption{" in latex


def test_html_and_markdown(run_cli):
    html = run_cli("psidesign", "emissivity", "--format", "html").stdout
    assert html.startswith("<!DOCTYPE html>") and html.count("<table>") == 3
    markdown = run_cli("psidesign", "emissivity", "--format", "markdown").stdout
    assert "| psi-red | M1 | telescope | paper-primary | 275.0 | 0.0400 |" in markdown


def test_custom_band_and_single_system(run_cli):
    result = run_cli(
        "psidesign",
        "emissivity",
        "--systems",
        "keck2",
        "--band",
        "Lp=3.4-4.1 um",
        "--format",
        "json",
    )
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert set(document) == {"keck2"}  # no pair, no ratio
    assert document["keck2"]["emissivity_sum"] == pytest.approx(0.08)
    assert document["keck2"]["background"]["Lp"]["wavelength_min_um"] == pytest.approx(3.4)


def test_table_3_is_computed_from_the_definitions(run_cli, definition_copy):
    result = run_cli("psidesign", "compare", "mirao", "psi-red", "--format", "json")
    rows = {row["parameter"]: row for row in json.loads(result.stdout)}
    assert rows["field of view"] == {
        "parameter": "field of view",
        "mirao": "60 arcsec",
        "psi-red": "10 arcsec",
    }
    assert rows["number of warm optics (after the telescope)"]["psi-red"] == "2"
    assert rows["number of warm optics (after the telescope)"]["mirao"] == "4"
    assert rows["expected emissivity (first-order sum)"]["mirao"] == "16 %"
    assert rows["expected emissivity (first-order sum)"]["psi-red"] == "12 %"
    assert rows["beam footprint on the relay optic (computed)"]["psi-red"] == "0.29 m"
    # One more warm fold in a user's PSI-Red: the computed rows follow.
    extra = '[[surfaces]]\nname = "fold"\ngroup = "relay"\ncoating = "paper-warm"\n'
    extra += 'temperature = "275 K"\n\n[requirements]'
    path = definition_copy(replace={"[requirements]": extra})
    changed = json.loads(run_cli("psidesign", "compare", str(path), "--format", "json").stdout)
    changed = {row["parameter"]: row for row in changed}
    assert changed["number of warm optics (after the telescope)"]["psi-red"] == "3"
    assert changed["expected emissivity (first-order sum)"]["psi-red"] == "14 %"


@pytest.mark.parametrize(
    ("replace", "args"),
    [
        ({'coating = "paper-primary"': "emissivity = -0.04"}, []),
        ({'coating = "paper-primary"': "emissivity = 1.5"}, []),
        ({'coating = "paper-primary"': 'coating = "unobtainium"'}, []),
        ({'temperature = "275 K"': 'temperature = "275 kg"'}, []),
        ({}, ["--band", "Q"]),
        ({}, ["--band", "L", "--band", "L"]),
    ],
)
def test_bad_input_is_one_line_and_status_2(run_cli, definition_copy, replace, args):
    path = definition_copy(replace=replace)
    result = run_cli("psidesign", "emissivity", "--systems", f"{path},mirao", *args)
    assert result.returncode == 2, result.stdout
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr


def test_a_system_without_surfaces_is_refused(run_cli, definition_copy):
    path = definition_copy("keck2")
    path.write_text(path.read_text().split("# Warm surfaces")[0])
    result = run_cli("psidesign", "emissivity", "--systems", str(path))
    assert result.returncode == 2
    assert "lists no [[surfaces]]" in result.stderr
