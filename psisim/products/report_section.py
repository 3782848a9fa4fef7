"""What the design report shows of a run, kept in the run folder as plain data and PNG figures.

``psidesign report --run RUN_DIR`` lays out ``RUN_DIR/report/section.json`` and the figures it
names without importing the simulator: the run's telemetry summary, its contrast against the
error budget of the definition it ran (the one its record keeps), the warnings a reader needs and
the versions the run was made with. `write_report_section` makes it when a run completes
(`psisim.products.run.Run.finish`), and ``psisim section RUN_DIR`` for runs made before.

Tables are ``{"title", "columns": {name: [text, ...]}, "numeric": [name, ...]}``, all text;
``tables`` holds those beyond the summary and the contrast (tip/tilt, a comparison with another
run), absent from sections made before them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from psidesign.errors import DesignError
from psidesign.files import write_atomically, written_together
from psidesign.report.document import SECTION_FORMAT

#: Where the section lives in a run folder; its format's version is the design report's, which
#: reads it (`psidesign.report.document.SECTION_FORMAT`).
SECTION_FOLDER, SECTION_FILE = "report", "section.json"
#: Separations (lambda/D) at which the run's and the budget's contrasts are tabulated.
CONTRAST_TABLE_SEPARATIONS = (2, 3, 5, 10)
#: Separations (lambda/D) of the report's one-screen summary.
HEADLINE_SEPARATIONS = (2, 5, 10)
#: Separations (lambda/D) at which a run is compared with another (``psisim section --against``):
#: where tip/tilt shows (paper section 3.2).
AGAINST_SEPARATIONS = (1, 1.5, 2, 2.5, 3)


def section_path(run_folder) -> Path:
    """The section file of a run folder."""
    return Path(run_folder) / SECTION_FOLDER / SECTION_FILE


def _table(title: str, columns: dict, numeric=()) -> dict:
    return {"title": title, "columns": columns, "numeric": list(numeric)}


def _contrast_figure(images, curve, budget, path: Path, label: str):
    """The run's median contrast against the budget's analytic halo, as a (caption, path)."""
    from psisim.products.figures import plot_contrast

    return (
        "Median 5-sigma (student-t) raw contrast of the exposures and, beside it, their mean "
        "coronagraphic intensity with the error budget's analytic halo over it (both mean "
        "intensities over the peak)",
        plot_contrast(
            {images.folder.name: curve},
            path,
            label,
            analytic=(
                "error budget: mean residual halo / peak (analytic)",
                budget.separation_lambda_d,
                budget.contrast,
            ),
        ),
    )


def _contrast_table(curve, budget) -> dict:
    """The run's contrasts (5-sigma, and its mean intensity when kept) and the budget's halo at
    `CONTRAST_TABLE_SEPARATIONS`."""
    from psisim.products.figures import exposures_label

    shown = [s for s in CONTRAST_TABLE_SEPARATIONS if s <= curve.separation_lambda_d[-1]]
    analytic = np.interp(shown, budget.separation_lambda_d, budget.contrast)
    columns = {
        "separation (lambda/D)": [f"{s:g}" for s in shown],
        "simulated 5-sigma (median)": [f"{curve.at(s):.3e}" for s in shown],
    }
    if curve.halos is not None:
        columns["simulated mean intensity"] = [f"{curve.halo_at(s):.3e}" for s in shown]
    columns["error budget halo (analytic)"] = [f"{c:.3e}" for c in analytic]
    return _table(
        f"Contrast of {exposures_label(curve)}: simulated 5-sigma (student-t) median and mean "
        "intensity, and the budget's mean halo (intensities over the off-axis peak)",
        columns,
        tuple(columns),
    )


def _keeps_tip_tilt(config) -> bool:
    """Whether the run has image motion for a tip/tilt part to show."""
    vibrating = bool(config.vibrations or config.vibration_spectrum)
    return config.tip_tilt_gain > 0 or vibrating or not config.tip_tilt_removed


def _tip_tilt_part(images, budget, path: Path, label: str):
    """The residual tip/tilt spectra with the vibration lines marked, as a (caption, path), and a
    table of the simulated residual against the budget's tip/tilt terms and, line by line, what
    the tip/tilt loop's rejection leaves (`psidesign.budget.vibrations`); (None, None) when the
    run has no image motion or kept no tip/tilt telemetry."""
    import astropy.units as u

    from psidesign.budget import control_loop, tip_tilt_sensing, vibrations
    from psisim.products.figures import plot_tip_tilt, tip_tilt_spectra

    config = images.config
    spectra = tip_tilt_spectra(images.folder) if _keeps_tip_tilt(config) else None
    if spectra is None:
        return None, None
    frequency, tip_psd, tilt_psd = spectra
    resolution = frequency[1] - frequency[0]
    rate = config.frame_rate * config.tip_tilt_rate
    if config.tip_tilt_gain > 0:

        def rejection(f):
            return control_loop.rejection(
                f, rate, config.tip_tilt_gain, config.tip_tilt_delay_frames
            )

    else:
        rejection = np.ones_like
    rad_to_mas = u.rad.to(u.mas)
    quantity, simulated, budgeted, marks = [], [], [], []
    for line_frequency, rms, _, damping in config.vibrations:
        rms_mas = rms * rad_to_mas
        left = vibrations.residual_variance(
            rms_mas, line_frequency, damping, config.frame_rate / 2, rejection
        )
        half_width = max(4 * resolution, 5 * damping * line_frequency)
        band = np.abs(frequency - line_frequency) <= half_width
        measured = np.trapezoid((tip_psd + tilt_psd)[band], frequency[band])
        quantity.append(
            f"{line_frequency:g} Hz line, {rms_mas:.3g} mas in: left within +/- {half_width:.2g} Hz"
        )
        simulated.append(f"{np.sqrt(measured):.3f} mas")
        budgeted.append(f"{np.sqrt(left):.3f} mas")
        marks.append((line_frequency, f"{line_frequency:g} Hz: {rms_mas:.3g} mas in"))
    terms = [t for t in budget.terms if t.name in ("tip/tilt", "vibrations", "tip/tilt noise")]
    budget_nm = float(np.sqrt(sum(t.wfe_nm**2 for t in terms)))
    total = images.record.get("tip_tilt_residual_mas", {}).get("total")
    if total is None:
        total = float(np.sqrt(np.trapezoid(tip_psd + tilt_psd, frequency)))
    simulated_nm = tip_tilt_sensing.tilt_wavefront_nm(total / rad_to_mas, config.diameter)
    quantity += ["residual tip/tilt, both axes"] + [f"budget: {t.name}" for t in terms]
    simulated += [f"{total:.3f} mas = {simulated_nm:.1f} nm"] + ["" for _ in terms]
    budgeted += [f"{budget_nm:.1f} nm"] + [f"{t.wfe_nm:.1f} nm" for t in terms]
    loop = (
        f"tip/tilt loop g = {config.tip_tilt_gain:g}, {config.tip_tilt_delay_frames} frame delay "
        f"at {rate:g} Hz ({config.tip_tilt_sensor} sensor)"
        if config.tip_tilt_gain > 0
        else "no tip/tilt loop"
    )
    figure = (
        f"Power spectra of the residual tip and tilt on the sky ({loop}); vibration lines dotted",
        plot_tip_tilt(spectra, path, label, marks),
    )
    table = _table(
        f"Tip/tilt: simulated against the budget ({loop})",
        {"quantity": quantity, "simulated": simulated, "budget": budgeted},
        ("simulated", "budget"),
    )
    return figure, table


def _contrast_of(folder):
    """A complete run's or a kept copy's (`psisim.products.results.is_kept_copy`) record and
    median contrast curve: (RunImages or KeptRun, MedianContrast)."""
    from psisim.products.exposures import exposure_contrast, read_run_images, sum_exposures
    from psisim.products.results import CONTRAST, is_kept_copy, read_contrast, read_kept_run

    if is_kept_copy(folder):
        kept = read_kept_run(folder)
        return kept, read_contrast(kept.folder / CONTRAST)
    images = read_run_images(folder)
    return images, exposure_contrast(images, sum_exposures(images))


def _against_part(curve, name: str, against, path: Path, label: str):
    """The run's median contrast beside another run's (``psisim section --against``), as a
    (caption, path), and their ratio at `AGAINST_SEPARATIONS`."""
    from psisim.products.figures import exposures_label, plot_contrast

    reference, other = _contrast_of(against)
    other_name = reference.folder.name
    other_label = f"{reference.config.system} in {reference.config.scenario}"
    figure = (
        f"Median 5-sigma (student-t) raw contrast against {other_name} ({other_label}, config "
        f"{reference.config.config_hash})",
        plot_contrast({name: curve, other_name: other}, path, f"{label} against {other_label}"),
    )
    high = min(curve.separation_lambda_d[-1], other.separation_lambda_d[-1])
    shown = [s for s in AGAINST_SEPARATIONS if s <= high]
    table = _table(
        f"Contrast against {other_name}: {exposures_label(curve)} against {exposures_label(other)}",
        {
            "separation (lambda/D)": [f"{s:g}" for s in shown],
            name: [f"{curve.at(s):.3e}" for s in shown],
            other_name: [f"{other.at(s):.3e}" for s in shown],
            "ratio": [f"{curve.at(s) / other.at(s):.2f}" for s in shown],
        },
        (name, other_name, "ratio"),
    )
    return (
        figure,
        table,
        {"folder": str(reference.folder), "config_hash": reference.config.config_hash},
    )


def _subspace_table(seconds, over_run: dict, budget) -> dict | None:
    """The residual's RMS in each subspace over the run (``over_run``: column -> nm), and the
    largest and smallest of its one-second values (``seconds``: `per_second_telemetry`), with
    the budget's share of the petal modes beside theirs (None for a run made before they were
    kept)."""
    from psisim.optics.residual_subspaces import COLUMNS

    if "petal_nm" not in seconds.colnames or not np.isfinite(seconds["petal_nm"]).all():
        return None
    rows = {
        "subspace": [],
        "RMS over the run": [],
        "smallest second": [],
        "largest second": [],
        "budget": [],
    }
    for column in COLUMNS:
        rows["subspace"].append(column.removesuffix("_nm").replace("_", " "))
        rows["RMS over the run"].append(f"{over_run[column]:.1f} nm")
        rows["smallest second"].append(f"{np.min(seconds[column]):.1f} nm")
        rows["largest second"].append(f"{np.max(seconds[column]):.1f} nm")
        petal = column == "petal_nm" and budget.petal is not None
        rows["budget"].append(f"{budget.petal.wfe_nm:.1f} nm" if petal else "")
    return _table(
        "Where the residual lives (subspaces overlap; only the bands add up), with the budget's "
        "share of its residual spectrum in the petal modes",
        rows,
        ("RMS over the run", "smallest second", "largest second", "budget"),
    )


def _subspace_rms(table) -> dict:
    """Each subspace column's RMS over the rows of ``table`` [nm]."""
    from psisim.optics.residual_subspaces import COLUMNS

    return {c: float(np.sqrt(np.mean(np.asarray(table[c], float) ** 2))) for c in COLUMNS}


def _run_subspace_table(run_folder, budget) -> dict | None:
    """`_subspace_table` of a run folder, its RMS over the run from every frame."""
    from psisim.products.results import per_second_telemetry
    from psisim.products.run import read_telemetry

    seconds = per_second_telemetry(run_folder)
    if "petal_nm" not in seconds.colnames:
        return None
    return _subspace_table(seconds, _subspace_rms(read_telemetry(run_folder)), budget)


def _headline(means, budget, curve, science_um) -> dict:
    """What the report's summary shows of a run: its mean residual and Strehl against the
    budget's, and its contrast at `HEADLINE_SEPARATIONS` (5-sigma, mean intensity) against the
    budget's halo."""
    from psidesign.budget.error_budget import marechal_strehl

    contrast = {}
    if curve is not None:
        for s in HEADLINE_SEPARATIONS:
            if s <= curve.separation_lambda_d[-1]:
                contrast[f"{s:g}"] = {
                    "five_sigma": curve.at(s),
                    "mean_intensity": None if curve.halos is None else curve.halo_at(s),
                    "budget": float(np.interp(s, budget.separation_lambda_d, budget.contrast)),
                }
    return {
        "mean_wfe_nm": means["mean_wfe_nm"],
        "mean_strehl": means["mean_strehl"],
        "science_um": science_um,
        "budget_wfe_nm": budget.total_wfe_nm,
        "budget_strehl": marechal_strehl(budget.total_wfe_nm, science_um * 1e3),
        "contrast": contrast,
    }


def run_budget(images):
    """The error budget of the definition a run ran (the one its record keeps; the geometry of
    the pupil it was simulated on where the definition is older than ``[telescope]
    central_obscuration``, ``pupil_fragments`` and ``segment_size``), and the warnings reading
    that definition back gave: (ErrorBudget, list of str)."""
    import dataclasses

    import astropy.units as u

    from psidesign.budget.error_budget import compute_budget
    from psisim.config import run_definition
    from psisim.optics import pupils

    system, scenario, warnings = run_definition(images.record, images.config)
    telescope = system.telescope
    if telescope.aperture is not None:
        # A definition from before its pupil's geometry was kept: the pupil it ran had it.
        geometry = pupils.pupil_geometry(telescope.aperture)
        geometry["segment_size"] *= u.m
        missing = {key: value for key, value in geometry.items() if getattr(telescope, key) is None}
        if missing:
            telescope = dataclasses.replace(telescope, **missing)
            system = dataclasses.replace(system, telescope=telescope)
    return compute_budget(system, scenario, images.config.guide_star_magnitude), warnings


def report_section(images, folder: Path, against=None) -> dict:
    """The section of a run (`psisim.products.exposures.RunImages`), its figures drawn into
    ``folder``: telemetry, snapshot and contrast against the run's own error budget, its
    tip/tilt when it has image motion, and with ``against`` (another complete run's folder) its
    contrast beside that run's."""
    from psisim.products.exposures import exposure_contrast, sum_exposures
    from psisim.products.figures import (
        plot_residual_maps,
        plot_snapshot,
        plot_subspaces,
        plot_telemetry,
    )
    from psisim.products.run import telemetry_means

    config, record = images.config, images.record
    budget, warnings = _budget_and_warnings(images)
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
            "The last frame: coronagraphic image, the pyramid's signal (slopes or each face's "
            "intensity) and PSF",
            plot_snapshot(images.folder, folder / "snapshot.png", label),
        ),
    ]
    tables, compared = [], None
    where = _run_subspace_table(images.folder, budget)
    if where is not None:
        tables.append(where)
    for caption, drawn in (
        (
            "Where the residual lives: its RMS in the petal modes, tip/tilt, the segments' "
            "pistons, the low orders and the bands of spatial frequency against time",
            plot_subspaces(images.folder, folder / "subspaces.png", label),
        ),
        (
            "The residual's RMS over time at each pupil pixel, and each DM actuator's RMS and "
            "peak stroke over the run",
            plot_residual_maps(images.folder, folder / "residual_maps.png", label),
        ),
    ):
        if drawn is not None:
            figures.append((caption, drawn))
    if curve is not None:
        figures.append(_contrast_figure(images, curve, budget, folder / "contrast.png", label))
    tip_tilt_figure, tip_tilt_table = _tip_tilt_part(images, budget, folder / "tip_tilt.png", label)
    if tip_tilt_figure is not None:
        figures.append(tip_tilt_figure)
        tables.append(tip_tilt_table)
    if against is not None:
        if curve is None:
            raise DesignError(f"{images.folder}: no contrast curve to compare with {against}")
        figure, table, compared = _against_part(
            curve, images.folder.name, against, folder / "against.png", label
        )
        figures.append(figure)
        tables.append(table)
    means = telemetry_means(images.folder)
    figures = [
        {"caption": caption, "file": f"{SECTION_FOLDER}/{Path(path).name}"}
        for caption, path in figures
    ]
    return _document(config, record, budget, means, curve, figures, tables, compared, warnings)


def _budget_and_warnings(run) -> tuple:
    """The run's error budget (`run_budget`) and the warnings a reader of its section needs:
    reading its definition back, its budget's, its loop's health and its configuration's."""
    from psisim.products.run import loop_warning

    budget, warnings = run_budget(run)
    if budget.too_faint is not None:  # the run is what it is; its budget says nothing of it
        warnings.append(budget.too_faint)
    loop = loop_warning(run.record.get("loop"))  # recorded since the loop-health check
    if loop is not None:
        warnings.append(loop)
    return budget, warnings + run.config.warnings


def _document(config, record, budget, means, curve, figures, tables, compared, warnings) -> dict:
    """A section's document: the run's summary, headline and contrast table from its telemetry
    means and contrast curve (None: none), with its ``figures`` ({"caption", "file"}, the file
    relative to the run folder), ``tables``, comparison and ``warnings``."""
    from psidesign.budget.error_budget import marechal_strehl

    science_um = config.science_wavelength * 1e6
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
        "headline": _headline(means, budget, curve, science_um),
        "description": budget.system.description,
        "scenario": config.scenario,
        "config_hash": config.config_hash,
        "calibration_key": config.calibration_key,
        "engine": record["engine"],
        "finished": record.get("finished"),
        "software": record.get("software", {}),
        "summary": summary,
        "contrast": None if curve is None else _contrast_table(curve, budget),
        "tables": tables,
        "against": compared,
        "figures": figures,
        "warnings": warnings,
    }


#: The figures a kept copy (``psisim results``) holds, with the captions of its section.
KEPT_FIGURES = (
    ("telemetry.png", "Strehl ratio and residual wavefront error against time"),
    ("snapshot.png", "The last frame: coronagraphic image, the pyramid's signal and PSF"),
    (
        "contrast.png",
        "Median 5-sigma (student-t) raw contrast of the exposures against the error budget's "
        "analytic halo",
    ),
)


def kept_report_section(kept, folder: Path, against=None) -> dict:
    """The section of a run kept by ``psisim results`` (`psisim.products.results.KeptRun`) from
    its kept copy alone, for a copy kept before copies kept their section and whose run folder
    is gone: the same summary, headline, contrast table and subspace table as its run's (the
    copy keeps the run's means, every exposure's contrast curve and each second's RMS of each
    subspace), its own figures, with ``against`` (a complete run or another kept copy) its
    contrast beside that run's drawn into ``folder``, and not what needs the run's frames (the
    tip/tilt spectra, the residual and stroke maps), which its warnings say."""
    from astropy.table import Table

    from psisim.products.results import CONTRAST, TELEMETRY, read_contrast

    config, record = kept.config, kept.record
    budget, warnings = _budget_and_warnings(kept)
    seconds = Table.read(kept.folder / TELEMETRY, format="ascii.ecsv")
    means = {key: float(seconds.meta[key]) for key in ("mean_strehl", "mean_wfe_nm")}
    curve = read_contrast(kept.folder / CONTRAST)
    tables = []
    if "petal_nm" in seconds.colnames:
        # Each second's RMS, squared and meaned: the run's RMS when its seconds are whole.
        where = _subspace_table(seconds, _subspace_rms(seconds), budget)
        tables += [] if where is None else [where]
    figures = [
        {"caption": caption, "file": name}
        for name, caption in KEPT_FIGURES
        if (kept.folder / name).is_file()
    ]
    compared = None
    if against is not None:
        label = f"{config.system} in {config.scenario}"
        (caption, drawn), table, compared = _against_part(
            curve, kept.folder.name, against, folder / "against.png", label
        )
        figures.append({"caption": caption, "file": f"{SECTION_FOLDER}/{Path(drawn).name}"})
        tables.append(table)
    left_out = "the residual and stroke maps"
    if _keeps_tip_tilt(config):
        left_out = "the tip/tilt spectra and table, " + left_out
    warnings.append(
        f"made from the run's kept copy ({kept.folder.name}); {left_out} need the run's frames, "
        "which are not kept: rerun it to see them"
    )
    return _document(config, record, budget, means, curve, figures, tables, compared, warnings)


def section_is_current(run_folder) -> bool:
    """Whether a run folder's report section is one the design report reads as its run's
    (`psidesign.report.document.section_is_current`)."""
    from psidesign.report import document

    try:
        section = json.loads(section_path(run_folder).read_text())
        record = json.loads((Path(run_folder) / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return document.section_is_current(section, record)


def write_report_section(run_folder, against=None) -> Path:
    """Make (or remake) the report section of a complete run, or of a kept copy of one
    (`kept_report_section`), with ``against`` another complete run or kept copy to compare its
    contrast with; returns the section file."""
    from psisim.products.exposures import read_run_images
    from psisim.products.results import is_kept_copy, read_kept_run

    kept = is_kept_copy(run_folder)
    run = read_kept_run(run_folder) if kept else read_run_images(run_folder)
    path = section_path(run.folder)
    with written_together(path.parent) as drawn:  # a file failing to read part-way loses nothing
        section = (kept_report_section if kept else report_section)(run, drawn, against)
    write_atomically(path, lambda tmp: tmp.write_text(json.dumps(section, indent=1) + "\n"))
    return path
