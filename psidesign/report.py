"""The HTML design report of a system: ``psidesign report``.

One self-contained file (every figure embedded as a PNG data URI, the style sheet inline, no
script, no external link) rendered from the Jinja2 templates of ``reports/`` with autoescaping.
Every number comes from the functions behind the other commands (`psidesign.first_order`,
`psidesign.warm_optics`, `psidesign.comparison`, `psidesign.error_budget`, and for runs
`psisim.exposures` and `psisim.figures`); the templates only lay them out.

Runs are accepted when they belong to the reported system or to the system that validates it
(``validation_system`` of the definition: Keck II for PSI-Red) and are complete; anything else is
refused before anything is written, and the report is written atomically.
"""

from __future__ import annotations

import base64
import datetime
import hashlib
import json
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from psidesign.errors import DesignError
from psidesign.files import write_atomically
from psidesign.system import System, load_system, system_from_mapping
from psidesign.tables import check_columns, formatted_columns, row_columns

#: The comparison system of the emissivity section and of Table 3 (paper section 2.4).
COMPARISON_SYSTEM = "mirao"
#: Separations (lambda/D) at which run and analytic contrasts are tabulated.
CONTRAST_TABLE_SEPARATIONS = (2, 3, 5, 10)


@dataclass(frozen=True)
class HtmlTable:
    """A titled table of display strings; ``numeric`` columns are right-aligned."""

    title: str
    columns: dict[str, list[str]]
    numeric: tuple[str, ...] = ()

    @property
    def rows(self) -> list[list[tuple[str, str]]]:
        """Each row as (text, CSS class) cells: ``number``, ``pass``, ``fail`` or empty."""
        classes = ["number" if name in self.numeric else "" for name in self.columns]
        marks = {"pass": "pass", "FAIL": "fail"}
        return [
            [(cell, marks.get(cell, css)) for cell, css in zip(row, classes, strict=True)]
            for row in zip(*self.columns.values(), strict=True)
        ]


def astropy_table(table) -> HtmlTable:
    """A titled astropy Table with its column formats (as the terminal shows it)."""
    numeric = tuple(name for name in table.colnames if table[name].dtype.kind in "iuf")
    return HtmlTable(table.meta.get("title", ""), formatted_columns(table), numeric)


@dataclass(frozen=True)
class Image:
    """An embedded PNG figure."""

    caption: str
    data_uri: str


def _image(caption: str, plot: Callable[[Path], object]) -> Image:
    """Draw ``plot(path)`` into a temporary PNG and embed it."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "figure.png"
        plot(path)
        encoded = base64.b64encode(path.read_bytes()).decode("ascii")
    return Image(caption, f"data:image/png;base64,{encoded}")


@dataclass(frozen=True)
class RunSection:
    """What the report shows of one simulated run."""

    title: str
    folder: str
    role: str  # "run of <system>" or "validation run (<system>)"
    summary: HtmlTable
    contrast: HtmlTable
    images: list[Image]
    warnings: list[str]
    config_hash: str
    calibration_key: str
    record: dict = field(repr=False)


def read_run(folder, system: System):
    """The images of a complete run of ``system`` or of its validation system, else refused."""
    from psisim.exposures import read_run_images

    images = read_run_images(folder)
    accepted = [system.name, *([system.validation_system] if system.validation_system else [])]
    if images.config.system not in accepted:
        raise DesignError(
            f"{folder}: a run of {images.config.system}, not of {' or '.join(accepted)}: "
            f"it does not belong in a report of {system.name}"
        )
    return images


def run_section(images, system: System) -> RunSection:
    """Telemetry, images and the contrast curve of a run, against its system's error budget."""
    from psidesign.error_budget import compute_budget, marechal_strehl
    from psidesign.scenario import scenario_for
    from psisim.config import simulation_config
    from psisim.exposures import exposure_contrast, sum_exposures
    from psisim.figures import plot_contrast, plot_snapshot, plot_telemetry
    from psisim.run import telemetry_means

    config, record = images.config, images.record
    run_system = load_system(config.system)
    scenario = scenario_for(run_system, config.scenario)
    budget = compute_budget(run_system, scenario, config.guide_star_magnitude)
    warnings = []
    definition = simulation_config(run_system, scenario, config.duration, config.seed)
    if definition.config_hash != config.config_hash:
        defined = definition.to_dict()
        changed = [
            key
            for key, value in config.to_dict().items()
            if defined.get(key) != value and key != "exposure"
        ]
        warnings.append(
            f"the run changes the definition's {', '.join(changed) or 'exposure'}; the error "
            f"budget is that of the definition of {config.system}"
        )
    loop = record.get("loop")  # recorded since the loop-health check
    if loop and loop["diverged"]:
        warnings.append(
            f"the loop diverged (residual {loop['wfe_nm_best_tenth']:.0f} nm at best, "
            f"{loop['wfe_nm_last_tenth']:.0f} nm in the last tenth): its images and contrast "
            "are not predictions"
        )
    if config.sampling_warning:
        warnings.append(config.sampling_warning)
    exposures = sum_exposures(images)
    curve = exposure_contrast(images, exposures)
    label = f"{config.system} in {config.scenario}"
    science_um = config.science_wavelength * 1e6
    figures = [
        _image(
            f"Strehl ratio at {science_um:g} um and residual wavefront error against time",
            lambda path: plot_telemetry(images.folder, path, label),
        ),
        _image(
            "The last frame: coronagraphic image, measured slopes and PSF",
            lambda path: plot_snapshot(images.folder, path, label),
        ),
        _image(
            "Median 5-sigma (student-t) raw contrast of the exposures, with the error budget's "
            "analytic mean halo (an intensity, not a 5-sigma noise level)",
            lambda path: plot_contrast(
                {images.folder.name: curve},
                path,
                label,
                analytic=(
                    "error budget: mean residual halo / peak (analytic, not 5 sigma)",
                    budget.separation_lambda_d,
                    budget.contrast,
                ),
            ),
        ),
    ]
    shown = [s for s in CONTRAST_TABLE_SEPARATIONS if s <= curve.separation_lambda_d[-1]]
    simulated = [curve.at(s) for s in shown]
    analytic = np.interp(shown, budget.separation_lambda_d, budget.contrast)
    contrast = HtmlTable(
        f"Contrast of {curve.n_exposures} exposure(s) of {curve.exposure_s:g} s: simulated 5-sigma "
        "(student-t) median, and the budget's mean halo",
        {
            "separation (lambda/D)": [f"{s:g}" for s in shown],
            "simulated (median)": [f"{c:.3e}" for c in simulated],
            "error budget halo (analytic)": [f"{c:.3e}" for c in analytic],
        },
        ("separation (lambda/D)", "simulated (median)", "error budget halo (analytic)"),
    )
    means = telemetry_means(images.folder)
    summary = HtmlTable(
        "Run",
        {
            "quantity": [
                "duration",
                "frames",
                f"mean Strehl at {science_um:g} um",
                "mean residual WFE",
                f"Strehl at {science_um:g} um, error budget",
                "total WFE, error budget",
                "engine",
                "wall time",
            ],
            "value": [
                f"{config.duration:g} s",
                f"{config.steps}",
                f"{means['mean_strehl']:.3f}",
                f"{means['mean_wfe_nm']:.1f} nm",
                f"{marechal_strehl(budget.total_wfe_nm, science_um * 1e3):.3f}",
                f"{budget.total_wfe_nm:.1f} nm",
                record["engine"],
                f"{record['wall_time_s']:.0f} s",
            ],
        },
        ("value",),
    )
    validation = config.system != system.name
    return RunSection(
        title=f"{'Validation: ' if validation else ''}{run_system.description}",
        folder=str(images.folder),
        role=f"validation run ({config.system})" if validation else f"run of {config.system}",
        summary=summary,
        contrast=contrast,
        images=figures,
        warnings=warnings,
        config_hash=config.config_hash,
        calibration_key=config.calibration_key,
        record=record,
    )


def _definition_table(raw: dict, source: str) -> HtmlTable:
    """The definition as written: one row per key, ``[[surfaces]]`` one row per surface."""
    sections, keys, values = [], [], []
    for name, value in raw.items():
        if isinstance(value, dict):
            for key, item in value.items():
                sections.append(name)
                keys.append(key)
                values.append(json.dumps(item) if isinstance(item, dict) else str(item))
        elif isinstance(value, list):
            for index, item in enumerate(value, start=1):
                sections.append(f"{name} #{index}")
                keys.append(str(item.get("name", "")))
                values.append(", ".join(f"{k} = {v}" for k, v in item.items() if k != "name"))
        else:
            sections.append("")
            keys.append(name)
            values.append(str(value))
    return HtmlTable(
        f"System definition ({source})", {"section": sections, "key": keys, "value": values}
    )


def definition_hash(raw: dict) -> str:
    """SHA-256 (first 16 hex digits) of the definition as parsed, overrides applied."""
    text = json.dumps(raw, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _software_versions() -> dict:
    import jinja2
    import matplotlib
    import scipy

    from psisim.run import software_versions

    return software_versions() | {
        "scipy": scipy.__version__,
        "matplotlib": matplotlib.__version__,
        "jinja2": jinja2.__version__,
    }


def build_report(raw: dict, source: str, run_folders: Sequence = (), command: str = "") -> str:
    """The HTML report of the system defined by ``raw`` (from `psidesign.system.read_system`),
    with a section per run folder. Runs are checked before anything is computed."""
    from psidesign.bands import DEFAULT_BANDS, parse_band
    from psidesign.comparison import comparison_table
    from psidesign.error_budget import budget_tables, compute_budget
    from psidesign.first_order import design_first_order, relay_rows
    from psidesign.plots import plot_detector_layouts, plot_error_budget, plot_warm_optics
    from psidesign.scenario import scenario_for
    from psidesign.warm_optics import (
        analyse_warm_optics,
        ratio_table,
        summary_table,
        surface_table,
        time_ratios,
    )

    system = system_from_mapping(raw, source)
    runs = [read_run(folder, system) for folder in run_folders]
    design = design_first_order(system)
    rows = relay_rows(design)
    relay = HtmlTable(
        "First-order design", row_columns([r for r in rows if r.section != "WFS"]), ("value",)
    )
    wfs = HtmlTable(
        "WFS reimager and detector",
        row_columns([r for r in rows if r.section == "WFS"]),
        ("value",),
    )
    requirements = HtmlTable("Requirements", check_columns(design.requirements), ("achieved",))
    figures = {}
    if design.wfs is not None and design.wfs.layouts:
        figures["wfs"] = _image(
            "The pyramid's pupil images on the detector",
            lambda path: plot_detector_layouts(
                design.wfs.layouts, f"{system.name}: WFS pupils on the detector", path
            ),
        )
    emissivity, comparison = [], None
    if system.surfaces:
        compared = [system] + (
            [load_system(COMPARISON_SYSTEM)] if system.name != COMPARISON_SYSTEM else []
        )
        bands = [parse_band(text) for text in DEFAULT_BANDS]
        analyses = [analyse_warm_optics(s, bands) for s in compared]
        emissivity = [
            astropy_table(surface_table(analyses)),
            astropy_table(summary_table(analyses)),
        ]
        if len(analyses) == 2:
            emissivity.append(astropy_table(ratio_table(time_ratios(*analyses))))
        figures["emissivity"] = _image(
            "Warm-surface emissivity and throughput", lambda path: plot_warm_optics(analyses, path)
        )
        comparison = astropy_table(comparison_table(compared))
    budget = []
    if system.default_scenario is not None:
        errors = compute_budget(system, scenario_for(system, None))
        figures["budget"] = _image(
            "Error terms and the analytic raw contrast",
            lambda path: plot_error_budget(errors, path),
        )
        budget = [astropy_table(table) for table in budget_tables(errors)]
    sections = [run_section(images, system) for images in runs]
    environment = _environment()
    document = environment.get_template("report.html.j2").render(
        system=system,
        definition=_definition_table(raw, source),
        definition_hash=definition_hash(raw),
        requirements=requirements,
        relay=relay,
        wfs=wfs,
        figures=figures,
        emissivity=emissivity,
        comparison=comparison,
        budget=budget,
        runs=sections,
        versions=_software_versions(),
        created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        command=command,
    )
    return document


def _environment():
    import jinja2

    templates = resources.files("psidesign.reports")
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates)),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def write_report(path, document: str) -> Path:
    """Write the report atomically (a failed report leaves no file, or the previous one)."""
    return write_atomically(path, lambda temporary: temporary.write_text(document, "utf-8"))
