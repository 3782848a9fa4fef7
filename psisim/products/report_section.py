"""What the design report shows of a run, kept in the run folder as plain data and PNG figures.

``psidesign report --run RUN_DIR`` lays out ``RUN_DIR/report/section.json`` and the figures it
names without importing the simulator: the run's telemetry summary, its contrast against the
error budget of the definition it ran (the one its record keeps), the warnings a reader needs and
the versions the run was made with. `write_report_section` makes it when a run completes
(`psisim.products.run.Run.finish`), and ``psisim section RUN_DIR`` for runs made before.

Tables are ``{"title", "columns": {name: [text, ...]}, "numeric": [name, ...]}``, all text.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from psidesign.errors import DesignError
from psidesign.files import write_atomically, written_together

#: Where the section lives in a run folder, and its format's version.
#: 2: the budget's static terms after the DM's fit, the budget's halo on its own axes.
SECTION_FOLDER, SECTION_FILE, SECTION_FORMAT = "report", "section.json", 2
#: Separations (lambda/D) at which the run's and the budget's contrasts are tabulated.
CONTRAST_TABLE_SEPARATIONS = (2, 3, 5, 10)


def section_path(run_folder) -> Path:
    """The section file of a run folder."""
    return Path(run_folder) / SECTION_FOLDER / SECTION_FILE


def _table(title: str, columns: dict, numeric=()) -> dict:
    return {"title": title, "columns": columns, "numeric": list(numeric)}


def _definition_of_run(images):
    """The system and scenario a run ran: from its record, or (runs recorded before runs kept
    their definitions) the built-in system it names, with a warning when the run changed it."""
    from psidesign.definitions.scenario import scenario_for
    from psidesign.definitions.system import load_system
    from psisim.config import definition_of_record, simulation_config

    config, warnings = images.config, []
    recorded = definition_of_record(images.record)
    if recorded is not None:
        return (*recorded, warnings)
    system = load_system(config.system)
    scenario = scenario_for(system, config.scenario)
    definition = simulation_config(system, scenario, config.duration, config.seed)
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
    return system, scenario, warnings


def _contrast_figure(images, curve, budget, path: Path, label: str):
    """The run's median contrast against the budget's analytic halo, as a (caption, path)."""
    from psisim.products.figures import plot_contrast

    return (
        "Median 5-sigma (student-t) raw contrast of the exposures and, on its own axes, the error "
        "budget's analytic mean halo (an intensity, not a 5-sigma noise level)",
        plot_contrast(
            {images.folder.name: curve},
            path,
            label,
            analytic=(
                "error budget: mean residual halo / peak (analytic, not 5 sigma)",
                budget.separation_lambda_d,
                budget.contrast,
            ),
        ),
    )


def _contrast_table(curve, budget) -> dict:
    """The run's and the budget's contrasts at `CONTRAST_TABLE_SEPARATIONS`."""
    from psisim.products.figures import exposures_label

    shown = [s for s in CONTRAST_TABLE_SEPARATIONS if s <= curve.separation_lambda_d[-1]]
    analytic = np.interp(shown, budget.separation_lambda_d, budget.contrast)
    columns = ("separation (lambda/D)", "simulated (median)", "error budget halo (analytic)")
    return _table(
        f"Contrast of {exposures_label(curve)}: simulated 5-sigma "
        "(student-t) median, and the budget's mean halo",
        dict(
            zip(
                columns,
                (
                    [f"{s:g}" for s in shown],
                    [f"{curve.at(s):.3e}" for s in shown],
                    [f"{c:.3e}" for c in analytic],
                ),
                strict=True,
            )
        ),
        columns,
    )


def report_section(images, folder: Path) -> dict:
    """The section of a run (`psisim.products.exposures.RunImages`), its figures drawn into
    ``folder``: telemetry, snapshot and contrast against the run's own error budget."""
    from psidesign.budget.error_budget import compute_budget, marechal_strehl
    from psisim.products.exposures import exposure_contrast, sum_exposures
    from psisim.products.figures import plot_snapshot, plot_telemetry
    from psisim.products.run import telemetry_means

    config, record = images.config, images.record
    system, scenario, warnings = _definition_of_run(images)
    budget = compute_budget(system, scenario, config.guide_star_magnitude)
    loop = record.get("loop")  # recorded since the loop-health check
    if loop and loop["diverged"]:
        warnings.append(
            f"the loop diverged (residual {loop['wfe_nm_best_tenth']:.0f} nm at best, "
            f"{loop['wfe_nm_last_tenth']:.0f} nm in the last tenth): its images and contrast "
            "are not predictions"
        )
    warnings += config.warnings
    try:
        curve = exposure_contrast(images, sum_exposures(images))
    except DesignError as error:  # a run whose planes make no default exposure
        curve = None
        warnings.append(f"no contrast curve: {error}")
    label = f"{config.system} in {config.scenario}"
    science_um = config.science_wavelength * 1e6
    figures = [
        (
            f"Strehl ratio at {science_um:g} um and residual wavefront error against time",
            plot_telemetry(images.folder, folder / "telemetry.png", label),
        ),
        (
            "The last frame: coronagraphic image, measured slopes and PSF",
            plot_snapshot(images.folder, folder / "snapshot.png", label),
        ),
    ]
    contrast = None
    if curve is not None:
        figures.append(_contrast_figure(images, curve, budget, folder / "contrast.png", label))
        contrast = _contrast_table(curve, budget)
    means = telemetry_means(images.folder)
    summary = _table(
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
    return {
        "format": SECTION_FORMAT,
        "system": config.system,
        "description": system.description,
        "scenario": config.scenario,
        "config_hash": config.config_hash,
        "calibration_key": config.calibration_key,
        "engine": record["engine"],
        "finished": record.get("finished"),
        "software": record.get("software", {}),
        "summary": summary,
        "contrast": contrast,
        "figures": [
            {"caption": caption, "file": f"{SECTION_FOLDER}/{Path(path).name}"}
            for caption, path in figures
        ],
        "warnings": warnings,
    }


def write_report_section(run_folder) -> Path:
    """Make (or remake) a complete run's report section; returns the section file."""
    from psisim.products.exposures import read_run_images

    images = read_run_images(run_folder)
    path = section_path(images.folder)
    with written_together(path.parent) as drawn:  # a file failing to read part-way loses nothing
        section = report_section(images, drawn)
    write_atomically(path, lambda tmp: tmp.write_text(json.dumps(section, indent=1) + "\n"))
    return path
