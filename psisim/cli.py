"""The ``psisim`` command line: end-to-end closed-loop simulation runs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from psidesign import __version__
from psidesign.cli import add_system_options, command_parser, guarded
from psidesign.definitions.scenario import NOISE_MODELS
from psidesign.errors import DesignError

ENGINES = ("fast", "reference")


def _progress_bar(
    total: int | None,
    description: str,
    unit: str = "step",
    seconds_per_step=None,
    estimate_after: int | None = None,
):
    """Progress on stderr (`psisim.progress.Progress`); returns (update, close)."""
    from psisim.progress import Progress

    progress = Progress(total, description, unit, seconds_per_step, estimate_after=estimate_after)
    return progress.update, progress.close


#: Steps timed for a run's wall-time estimate (a run: after as many of warm-up; ``--dry-run``:
#: after one).
ESTIMATE_STEPS = 10


def _announce(config, engine_type, out, timed: bool) -> None:
    """What a run is about to cost, before anything is built: its steps and memory (and, when
    its steps are timed here, when the wall time will be estimated); ``out`` None: a dry run."""
    gib = engine_type.estimate_memory_bytes(config) / 1024**3
    when = f"; wall time estimated after the first {2 * ESTIMATE_STEPS} steps" if timed else ""
    where = "a dry run, timing a few steps" if out is None else f"into {out}"
    print(
        f"psisim: {config.system} in {config.scenario}: {config.steps:,} steps "
        f"({config.duration:g} s at {config.frame_rate:g} Hz), {where}; memory about "
        f"{gib:.1f} GiB per engine{when}",
        file=sys.stderr,
        flush=True,
    )


def _warn(config) -> None:
    """The configuration's warnings (`psisim.config.SimulationConfig.warnings`) on stderr."""
    for warning in config.warnings:
        print(f"psisim: warning: {warning}", file=sys.stderr)


def _dry_run(config, engine_type, store) -> int:
    """Build the engine (calibrating it if the store lacks it), time a few steps, print what the
    run would cost; write no run folder."""
    from psisim.progress import duration_text, peak_memory_gib
    from psisim.studies.bench import time_steps

    _announce(config, engine_type, None, timed=False)
    _warn(config)
    engine = _engine(engine_type, config, store)
    step_s, _ = time_steps(engine, ESTIMATE_STEPS)
    print(
        f"{config.steps:,} steps of {config.system} in {config.scenario} at "
        f"{step_s:.3g} s a step (median of {ESTIMATE_STEPS}): about "
        f"{duration_text(config.steps * step_s)} of wall time; peak memory "
        f"{peak_memory_gib():.1f} GiB (estimate "
        f"{engine_type.estimate_memory_bytes(config) / 1024**3:.1f} GiB); no run written"
    )
    return 0


def _engine(engine_type, config, store):
    """The engine of ``config``, its calibration from ``store`` or made now (saying so first,
    with its progress and the time it has left)."""
    if not store.holds(engine_type.store_key(config)):
        print(
            f"psisim: {store.root} holds no calibration of this configuration: making it "
            "first (progress and time left follow)",
            file=sys.stderr,
            flush=True,
        )
    update, close = _progress_bar(None, f"{config.system} calibration", "actuator")
    try:
        return engine_type(config, store, progress=update)
    finally:
        close()


def _store(args):
    """The calibration store of ``--calibration-dir`` (else $PSISIM_CALIBRATION_DIR, else the
    user's cache), refused in one line before anything is computed when it cannot be written."""
    from psidesign.files import writable_folder
    from psisim.control.calibration import CalibrationStore, store_location

    return CalibrationStore(writable_folder(*store_location(args.calibration_dir)))


def definition_of(args, scenario=None):
    """The system of ``--system`` and ``--set`` and a scenario (default: the system's), with
    the record of both as used that a run keeps (`psisim.config.recorded_definition`)."""
    from psidesign.definitions.documents import split_overrides
    from psidesign.definitions.scenario import read_scenario_for, scenario_from_mapping
    from psidesign.definitions.system import read_system, system_from_mapping
    from psisim.config import recorded_definition

    system_overrides, scenario_overrides = split_overrides(args.overrides)
    system_document = read_system(args.system, system_overrides)
    system = system_from_mapping(*system_document)
    scenario_document = read_scenario_for(system, scenario, scenario_overrides)
    record = recorded_definition(system_document, scenario_document)
    return system, scenario_from_mapping(*scenario_document), record


def simulation_config_of(args, scenario=None, duration=None, seed=None):
    """The configuration of ``--system`` and ``--set`` in a scenario (default: the system's)."""
    from psisim.config import simulation_config

    system, scenario, _ = definition_of(args, scenario)
    return simulation_config(system, scenario, duration, seed)


def _add_calibration_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--calibration-dir",
        metavar="DIR",
        help="calibration store (default: $PSISIM_CALIBRATION_DIR or ~/.cache/psisim/calibration)",
    )


def _add_format(parser: argparse.ArgumentParser, choices=("table", "json"), note="") -> None:
    """The ``--format`` option of a command that prints a table by default."""
    parser.add_argument(
        "--format",
        choices=choices,
        default="table",
        help=f"output format (default: table{note})",
    )


def _run(args: argparse.Namespace) -> int:
    from psisim.engines.engine import engine_class
    from psisim.products.run import Run, command_line, loop_warning

    if args.dry_run and (args.resume or args.reuse or args.segments):
        raise DesignError(
            "--dry-run estimates a new run: it takes no --resume, --reuse, --segments"
        )
    if args.out is None and not args.dry_run:
        raise DesignError("--out DIR: a run needs a folder to write into (--dry-run needs none)")
    run = Run(args.out) if args.out is not None else None
    kept = run.record if args.reuse and not args.resume else None
    if kept is not None:
        from psisim.config import simulation_config

        wanted = simulation_config(
            *definition_of(args, args.scenario)[:2], args.duration, args.seed
        )
        if kept.get("config_hash") != wanted.config_hash:
            raise DesignError(
                f"--reuse: {run.folder} holds a run of another configuration; remove it to start "
                "afresh"
            )
        if kept["status"] == "complete":
            print(f"{args.out}: the complete run of this configuration is kept as it is")
            return 0
        args.resume = True  # the same configuration, interrupted: go on with it
    store = _store(args)
    if args.resume:
        config = run.prepare(None, args.engine, command_line(), resume=True)
        segments = _segmenting(config, run.record, args)
    else:
        from psisim.config import simulation_config

        system, scenario, definition = definition_of(args, args.scenario)
        config = simulation_config(system, scenario, args.duration, args.seed)
        engine_class(args.engine).check_memory(config)  # before anything is written or built
        if args.dry_run:
            return _dry_run(config, engine_class(args.engine), store)
        segments = _segmenting(config, {}, args)
        store.holds(engine_class(args.engine).store_key(config))  # a damaged one refused now
        config = run.prepare(
            config, args.engine, command_line(), resume=False, definition=definition
        )
        _announce(config, engine_class(args.engine), args.out, timed=segments is None)
        _warn(config)
    engine = _engine(engine_class(record_engine(run, args)), config, store)
    if segments is not None:
        from psisim.studies.segments import execute_segmented
        from psisim.studies.sweep import dask_client

        with dask_client(args.scheduler, args.workers) as client:
            record = execute_segmented(
                run, engine, store.root, client, *segments, report=_to_stderr
            )
    else:
        update, close = _progress_bar(
            config.steps,
            f"{config.system} {config.scenario}",
            "step",
            1 / config.frame_rate,
            estimate_after=ESTIMATE_STEPS,
        )
        try:
            record = run.execute(engine, progress=update)
        finally:
            close()
    print(
        f"{args.out}: {config.steps} steps of {config.system} in {config.scenario} "
        f"({record['wall_time_s']:.1f} s wall time)"
    )
    warning = loop_warning(record["loop"])
    if warning is not None:
        print(f"psisim: warning: {warning}", file=sys.stderr)
    return 0


def _segmenting(config, record: dict, args) -> tuple[int, float] | None:
    """(segments, burn-in [s]) of a segmented run, or None: from the command line for a new run
    (checked before anything is written), from the record on --resume (where a different
    --segments is refused)."""
    from psisim.studies.segments import segment_bounds
    from psisim.studies.sweep import check_workers

    check_workers(args.workers)
    recorded = record.get("segments")
    if recorded is not None:
        if args.segments not in (None, recorded["count"]):
            raise DesignError(
                f"--segments {args.segments}: this run was started as {recorded['count']} "
                "segments; resume it with those"
            )
        return recorded["count"], recorded["burn_in_s"]
    if args.segments is None:
        return None
    if args.resume:
        raise DesignError("--segments: this run was started unsegmented; resume it without")
    if args.burn_in < 0:
        raise DesignError(f"--burn-in {args.burn_in:g}: must be zero or more seconds")
    segment_bounds(config, args.segments)  # refuses a count the run cannot be cut into
    return args.segments, args.burn_in


def _to_stderr(text: str) -> None:
    print(f"psisim: {text}", file=sys.stderr)


def record_engine(run, args) -> str:
    """The engine of a run: the recorded one on --resume, else the one asked for."""
    return run.record["engine"] if args.resume else args.engine


def _bench(args: argparse.Namespace) -> int:
    import json

    from psisim.control.calibration import CalibrationStore, default_store_path
    from psisim.control.reconstructor import stream_seconds
    from psisim.engines.fast import FastEngine
    from psisim.progress import peak_memory_gib
    from psisim.studies.bench import fft_floor, time_steps

    config = simulation_config_of(args)
    store = CalibrationStore(default_store_path())
    # The stored calibration when there is one; otherwise a zero reconstructor of the full size,
    # which costs the same per step.
    calibrated = store.holds(FastEngine.store_key(config))
    fast = FastEngine(config, store, calibrated=calibrated)
    fast_step, stages = time_steps(fast, args.steps)
    floor_fft = fft_floor(fast)
    floor_reconstructor = stream_seconds(fast.reconstructor)
    result = {
        "system": config.system,
        "pyramid_faces": config.pyramid_faces,
        "steps": args.steps,
        "backend": fast.backend.name,
        "calibrated": calibrated,
        "reconstructor_precision": config.reconstructor_precision,
        "fast_step_s": fast_step,
        "floor_step_s": floor_fft + floor_reconstructor,
        "floor_fft_s": floor_fft,
        "floor_reconstructor_s": floor_reconstructor,
        "stages_s": stages,
    }
    if args.reference:
        from psisim.engines.reference import ReferenceEngine

        reference = ReferenceEngine(config, None, calibrated=False)
        result["reference_step_s"], result["reference_stages_s"] = time_steps(
            reference, max(5, args.steps // 4)
        )
        result["speedup"] = result["reference_step_s"] / fast_step
    result["fast_over_floor"] = fast_step / result["floor_step_s"]
    result["peak_rss_gb"] = peak_memory_gib()
    if args.format == "json":
        print(json.dumps(result, indent=2))
        return 0
    reconstructor = "calibrated reconstructor" if calibrated else "zero reconstructor, full size"
    print(
        f"{config.system}: {args.steps} full-fidelity steps ({config.modulation_steps} "
        f"modulation steps, PSF and coronagraph every step) on {fast.backend.name}, "
        f"{reconstructor}"
    )
    rows = [
        ("fast step", fast_step),
        *((f"  {name}", value) for name, value in stages.items()),
        ("floor", result["floor_step_s"]),
        ("  FFTs", floor_fft),
        ("  reconstructor", floor_reconstructor),
    ]
    if args.reference:
        rows.append(("reference step", result["reference_step_s"]))
    print(f"{'':<22} {'per step':>13}")
    for name, value in rows:
        print(f"{name:<22} {1e3 * value:10.2f} ms")
    if args.reference:
        print(f"{'speedup':<22} {result['speedup']:10.1f} x")
    print(f"{'fast / floor':<22} {result['fast_over_floor']:10.2f}")
    print(f"{'peak memory':<22} {result['peak_rss_gb']:10.2f} GB")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    import json
    import time

    from psisim.engines.engine import engine_class
    from psisim.progress import peak_memory_gib

    config = simulation_config_of(args)
    engine_type = engine_class(args.engine)
    engine_type.check_memory(config)
    store = _store(args)
    start = time.perf_counter()
    engine = _engine(engine_type, config, store)
    result = {
        "system": config.system,
        "engine": engine.name,
        "key": f"{engine.name}-{engine.calibration_key}",
        "from_store": engine.calibration_reused,
        "interaction_method": engine.interaction_method,
        "modes": engine.actuator_count,
        "slopes": int(engine.estimator.reference_slopes.size),
        "calibration_s": time.perf_counter() - start,
        "peak_rss_gb": peak_memory_gib(),
        "store": str(store.root),
    }
    if args.format == "json":
        print(json.dumps(result, indent=2))
    else:
        for name, value in result.items():
            shown = f"{value:.2f}" if isinstance(value, float) else value
            print(f"{name:<20} {shown}")
    return 0


def _run_label(images) -> str:
    config = images.config
    return (
        f"{images.folder.name}: {config.system} {config.scenario}, "
        f"pistons {config.segment_piston_rms * 1e9:g} nm"
    )


def _warn_of_loop(images) -> None:
    """The run's loop-health warning (`psisim.products.run.loop_warning`), if any, on stderr."""
    from psisim.products.run import loop_warning

    warning = loop_warning(images.record.get("loop"))
    if warning is not None:
        print(f"psisim: warning: {images.folder}: {warning}", file=sys.stderr)


def _contrast(args: argparse.Namespace) -> int:
    import json

    from psidesign.report.plots import figure_format
    from psisim.products.exposures import contrast_of_run

    if args.plot:
        figure_format(args.plot, "--plot")  # before the curves are computed
    curve, exposures, images = contrast_of_run(args.run_dir, args.exposure, args.noise)
    _warn_of_loop(images)
    if args.plot:
        from psisim.products.figures import plot_contrast

        drawn = plot_contrast({_run_label(images): curve}, args.plot, title=str(images.folder))
        print(f"psisim: the curves drawn into {drawn}", file=sys.stderr)
    document = curve.to_dict()
    if args.format == "json":
        print(json.dumps(document, indent=2))
        return 0
    columns = [key for key, value in document.items() if isinstance(value, list)]
    rows = zip(*(document[key] for key in columns), strict=True)
    if args.format == "csv":
        print(",".join(columns))
        for row in rows:
            print(",".join(f"{value:.6g}" for value in row))
        return 0
    noise = images.noise
    print(
        f"{images.folder}: {curve.n_exposures} exposures of {curve.exposure_s:g} s "
        f"({exposures.unused_planes} planes left over); 5-sigma student-t raw contrast"
        + (
            ""
            if noise is None
            else f"; detector noise: {noise.background:.4g} e-/s/pixel of background, "
            f"{noise.star_peak_electrons:.4g} e- per frame in the PSF's peak"
        )
    )
    print(f"{'sep [l/D]':>10} {'sep [as]':>9} {'median':>10} {'p16':>10} {'p84':>10}")
    for row in rows:
        print(f"{row[0]:10.2f} {row[1]:9.4f} {row[2]:10.3e} {row[3]:10.3e} {row[4]:10.3e}")
    return 0


def _figures(args: argparse.Namespace) -> int:
    from pathlib import Path

    from psidesign.files import writable_folder, written_together
    from psisim.products.exposures import contrast_of_images, read_run_images
    from psisim.products.figures import plot_contrast, plot_snapshot, plot_telemetry

    runs = [read_run_images(folder) for folder in args.run_dirs]
    first, title = runs[0], _run_label(runs[0])
    out = Path(args.out) if args.out else first.folder / "figures"
    writable_folder(out.parent, f"--out {out}: its folder")  # made, as a run's --out is
    with written_together(out) as drawn:  # a run's file failing to read part-way loses nothing
        names = [
            plot_snapshot(first.folder, drawn / "snapshot.png", title).name,
            plot_telemetry(first.folder, drawn / "telemetry.png", title).name,
        ]
        curves = {}
        for images in runs:
            _warn_of_loop(images)
            curves[_run_label(images)] = contrast_of_images(images, args.exposure)[0]
        first_curve = dict(list(curves.items())[:1])
        names.append(plot_contrast(first_curve, drawn / "contrast.png", title).name)
        if len(curves) > 1:
            comparison = drawn / "contrast_comparison.png"
            plot = plot_contrast(
                curves, comparison, "relative contrast", normalise_at=args.normalise_at
            )
            names.append(plot.name)
    for name in names:
        print(out / name)
    return 0


def _breakdown(args: argparse.Namespace) -> int:
    import json

    from psidesign.budget.error_budget import compute_budget
    from psisim.config import simulation_config
    from psisim.engines.engine import engine_class
    from psisim.studies.breakdown import breakdown, budget_terms

    system, scenario, _ = definition_of(args, args.scenario)
    config = simulation_config(system, scenario, args.duration)
    burn_in = round(args.burn_in * config.frame_rate)
    if args.burn_in < 0:
        raise DesignError(f"--burn-in {args.burn_in:g}: expected zero or more seconds")
    if burn_in >= config.steps:
        raise DesignError(
            f"--burn-in {args.burn_in:g} s: leaves none of the {config.duration:g} s to measure"
        )
    store = _store(args)
    terms = breakdown(
        config,
        store,
        engine_class("fast"),
        config.steps,
        burn_in,
        progress=lambda line: print(f"psisim breakdown: {line}", file=sys.stderr),
    )
    result = {"system": config.system, "scenario": config.scenario, "duration_s": config.duration}
    result |= terms | budget_terms(compute_budget(system, scenario))
    if args.format == "json":
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"{config.system} in {config.scenario}: {config.duration:g} s, the first "
        f"{args.burn_in:g} s left out; simulated (variants of one run) against the budget"
    )
    print(f"  {'term':10} {'simulated':>10} {'budget':>10}")
    print(f"  {'-' * 10} {'-' * 10} {'-' * 10}")
    for key in ("fitting", "servo_lag", "aliasing", "noise", "other", "total"):
        simulated, budgeted = result[f"{key}_nm"], result[f"budget_{key}_nm"]
        print(f"  {key.replace('_', '-'):10} {simulated:7.1f} nm {budgeted:7.1f} nm")
    print(f"  {'the run':10} {result['simulated_nm']:7.1f} nm")
    return 0


def _section(args: argparse.Namespace) -> int:
    from psisim.products.report_section import write_report_section

    for folder in args.run_dirs:
        print(write_report_section(folder, args.against))
    return 0


def _results(args: argparse.Namespace) -> int:
    from psisim.products.results import compare_runs, keep_run, write_readme

    runs = []
    for item in args.runs:
        name, _, folder = item.partition("=")
        if not name or not folder or "/" in name:
            raise DesignError(f"--run {item}: expected NAME=RUN_DIR, NAME without '/'")
        runs.append((name, folder))
    pairs = []
    for item in args.compare:
        names = [name.strip() for name in item.split(",")]
        if len(names) != 2 or not all(names):
            raise DesignError(f"--compare {item}: expected two kept run names, REFERENCE,OTHER")
        pairs.append(names)
    for name, folder in runs:
        print(keep_run(folder, args.results_dir, name))
    for reference, other in pairs:
        compare_runs(args.results_dir, reference, other)
    print(write_readme(args.results_dir))
    return 0


def _positive_count(text: str) -> int:
    """An option's whole number of at least 1 (argparse's ``type``: refused in one line)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: expected at least 1")
    return value


def _number_list(text: str, option: str) -> list[float]:
    try:
        return [float(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise DesignError(f"{option} {text}: expected numbers separated by commas") from None


def _tune_piston(args: argparse.Namespace) -> int:
    import json

    from psidesign.definitions.documents import split_overrides
    from psidesign.definitions.scenario import scenario_for
    from psidesign.definitions.system import load_system
    from psidesign.files import writable_folder
    from psisim.config import simulation_config
    from psisim.studies.piston_tuning import best_point, read_reference_curve, tune_piston

    reference = read_reference_curve(args.reference)
    grid = _number_list(args.grid, "--grid")
    limits = _number_list(args.range, "--range") if args.range else [None, None]
    if len(limits) != 2:
        raise DesignError(f"--range {args.range}: expected two separations, as 2,10")
    system_overrides, scenario_overrides = split_overrides(args.overrides)
    system = load_system(args.system, system_overrides)
    scenario_for(system, args.scenario, scenario_overrides)  # refuse a bad scenario now

    def make_config(piston_nm: float):
        piston = f"aberrations.segment_piston_rms_on_primary={piston_nm:g} nm"
        scenario = scenario_for(system, args.scenario, [*scenario_overrides, piston])
        return simulation_config(system, scenario, args.duration, args.seed)

    for piston_nm in grid:  # a bad --duration or --seed is refused before a folder is made
        make_config(piston_nm)
    store = _store(args)
    writable_folder(args.out, "--out")
    points = tune_piston(
        make_config, reference, grid, args.out, store, args.exposure, tuple(limits)
    )
    best = best_point(points)
    if args.format == "json":
        document = {
            "best_piston_nm": best.piston_nm,
            "best_misfit_dex": best.misfit,
            "grid_nm": [point.piston_nm for point in points],
            "misfit_dex": [point.misfit for point in points],
            "runs": [str(point.folder) for point in points],
        }
        print(json.dumps(document, indent=2))
        return 0
    print(f"segment piston RMS (surface on the primary) against {reference.source}:")
    print(f"{'piston [nm]':>12} {'misfit [dex RMS]':>17}  run")
    for point in points:
        mark = "  <- best" if point is best else ""
        print(f"{point.piston_nm:12g} {point.misfit:17.4f}  {point.folder}{mark}")
    print(f"best: {best.piston_nm:g} nm, misfit {best.misfit:.4f} dex RMS")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from psidesign.files import writable_folder
    from psisim.studies.sweep import dask_client, load_sweep, run_sweep

    sweep = load_sweep(args.sweep)  # every point checked before a cluster starts
    store = _store(args).root
    out = writable_folder(args.out or Path("sweeps") / sweep.name, "--out")
    with dask_client(args.scheduler, args.workers) as client:
        print(
            f"{sweep.name}: {len(sweep.points)} points; Dask dashboard {client.dashboard_link}",
            file=sys.stderr,
        )
        rows = run_sweep(sweep, out, client, store, lambda line: print(line, file=sys.stderr))
    failed = sum(row["status"] == "failed" for row in rows)
    print(f"{out / 'summary.csv'}: {len(rows) - failed} points done, {failed} failed")
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser, commands = command_parser(
        "psisim", "End-to-end AO simulation of PSI-Red and Keck II.", __version__
    )
    run = commands.add_parser(
        "run", help="a closed-loop run: telemetry, PSF and coronagraphic images"
    )
    add_system_options(run)
    run.add_argument(
        "--scenario",
        metavar="NAME|PATH",
        help="built-in scenario or path (default: the system's own)",
    )
    run.add_argument("--duration", type=float, metavar="SECONDS", help="override the scenario's")
    run.add_argument("--out", metavar="DIR", help="run folder (not for --dry-run)")
    run.add_argument("--seed", type=int, metavar="N", help="override the scenario's seed")
    run.add_argument(
        "--engine",
        choices=ENGINES,
        default="fast",
        help="fast (FFT optics, complex64) or reference (stock HCIPy) (default: fast)",
    )
    run.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    run.add_argument(
        "--dry-run",
        action="store_true",
        help="time a few steps (calibrating first if the store lacks it) and print the run's "
        "wall time and memory; no run is written (no --out needed)",
    )
    run.add_argument(
        "--reuse",
        action="store_true",
        help="keep a complete run of the same configuration in --out (simulate nothing), resume "
        "an interrupted one, refuse another configuration's",
    )
    run.add_argument(
        "--segments",
        type=int,
        metavar="N",
        help="run as N contiguous time segments, as Dask tasks (finished ones kept)",
    )
    run.add_argument(
        "--burn-in",
        type=float,
        default=0.1,
        metavar="SECONDS",
        help="loop closed from a flat DM this long before each segment, not recorded (0.1)",
    )
    scheduler = run.add_mutually_exclusive_group()
    scheduler.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler")
    scheduler.add_argument(
        "--workers", type=int, metavar="K", help="local worker processes (default: one per core)"
    )
    _add_calibration_dir(run)
    run.set_defaults(run=_run)

    bench = commands.add_parser(
        "bench", help="time full-fidelity steps of the fast (and the reference) engine"
    )
    add_system_options(bench)
    bench.add_argument(
        "--steps",
        type=_positive_count,
        default=20,
        metavar="N",
        help="full-fidelity steps timed (default: 20)",
    )
    bench.add_argument(
        "--reference",
        action="store_true",
        help="also time the stock-HCIPy reference engine in the same run",
    )
    _add_format(bench)
    bench.set_defaults(run=_bench)

    calibrate = commands.add_parser(
        "calibrate",
        help="build (or find in the store) the calibration a run of this definition needs",
    )
    add_system_options(calibrate)
    calibrate.add_argument(
        "--engine", choices=ENGINES, default="fast", help="engine calibrated (default: fast)"
    )
    _add_calibration_dir(calibrate)
    _add_format(calibrate)
    calibrate.set_defaults(run=_calibrate)

    exposure_help = "exposure [s] (default: the scenario's, else the whole run)"
    contrast = commands.add_parser(
        "contrast", help="student-t raw contrast curves of a run's exposures, and their median"
    )
    contrast.add_argument("run_dir", metavar="RUN_DIR", help="a complete run folder")
    contrast.add_argument("--exposure", type=float, metavar="SECONDS", help=exposure_help)
    _add_format(contrast, ("table", "json", "csv"))
    contrast.add_argument(
        "--plot", metavar="FILE", help="also draw the curves into FILE (.png, .pdf or .svg)"
    )
    contrast.add_argument(
        "--noise",
        choices=NOISE_MODELS,
        help="the science detector's noise in the exposures: photon (noiseless images, as the "
        "paper) or detector (background, photon and read noise; the run's definition's "
        "[science.detector] and the scenario's [sky]); default: the run's scenario's",
    )
    contrast.set_defaults(run=_contrast)

    split = commands.add_parser(
        "breakdown",
        help="the simulation's own error breakdown: fitting, servo-lag, aliasing, noise and "
        "other, by variants of one run, beside the error budget's",
    )
    add_system_options(split)
    split.add_argument("--scenario", metavar="NAME|PATH", help="default: the system's own")
    split.add_argument(
        "--duration", type=float, default=1.0, metavar="SECONDS", help="of each variant (1 s)"
    )
    split.add_argument(
        "--burn-in",
        type=float,
        default=0.2,
        metavar="SECONDS",
        help="left out of the averages while the loop closes (0.2 s)",
    )
    _add_format(split, note="; json: the issue's keys, for psidesign report")
    _add_calibration_dir(split)
    split.set_defaults(run=_breakdown)

    section = commands.add_parser(
        "section",
        help="(re)make what `psidesign report --run` shows of complete runs (RUN_DIR/report/; "
        "a run makes it when it completes)",
    )
    section.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="complete run folders")
    section.add_argument(
        "--against",
        metavar="RUN_DIR",
        help="another complete run whose contrast each run's section is compared with (at 1-3 "
        "lambda/D: e.g. tip/tilt kept against the paper's runs without it)",
    )
    section.set_defaults(run=_section)

    figures = commands.add_parser(
        "figures", help="PNG figures of a run (snapshot, telemetry, contrast; comparison)"
    )
    figures.add_argument(
        "run_dirs",
        nargs="+",
        metavar="RUN_DIR",
        help="one run, or several whose contrast curves are compared (relative to the first)",
    )
    figures.add_argument("--out", metavar="DIR", help="default: RUN_DIR/figures of the first")
    figures.add_argument("--exposure", type=float, metavar="SECONDS", help=exposure_help)
    figures.add_argument(
        "--normalise-at",
        type=float,
        default=2.0,
        metavar="LAMBDA_D",
        help="separation where the comparison is normalised to the first run (default 2)",
    )
    figures.set_defaults(run=_figures)

    results = commands.add_parser(
        "results",
        help="keep complete runs' records, summaries and figures in a results folder, and its "
        "README's tables",
    )
    results.add_argument("results_dir", metavar="RESULTS_DIR", help="the results folder")
    results.add_argument(
        "--run",
        action="append",
        default=[],
        dest="runs",
        metavar="NAME=RUN_DIR",
        help="keep this complete run as RESULTS_DIR/NAME (repeatable)",
    )
    results.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="REFERENCE,OTHER",
        help="two kept runs' curves normalised at 2 lambda/D to the first, and their ratio "
        "(repeatable)",
    )
    results.set_defaults(run=_results)

    tune = commands.add_parser(
        "tune-piston",
        help="the segment piston RMS whose median contrast best matches a reference curve",
    )
    add_system_options(tune, default="keck2")
    tune.add_argument(
        "--reference",
        required=True,
        metavar="CURVE.csv",
        help="columns separation_lambda_d or separation_arcsec, and contrast",
    )
    tune.add_argument(
        "--grid",
        default="60,80,100,120,140,160,180",
        metavar="NM,NM,...",
        help="piston RMS values, surface on the primary [nm] (default 60 to 180 by 20)",
    )
    tune.add_argument(
        "--range", metavar="MIN,MAX", help="separations compared [lambda/D] (default: all)"
    )
    tune.add_argument("--scenario", metavar="NAME|PATH", help="default: the system's own")
    tune.add_argument("--duration", type=float, metavar="SECONDS", help="override the scenario's")
    tune.add_argument("--seed", type=int, metavar="N", help="override the scenario's seed")
    tune.add_argument("--exposure", type=float, metavar="SECONDS", help=exposure_help)
    tune.add_argument("--out", default="piston-tuning", metavar="DIR", help="runs go here")
    tune.add_argument("--calibration-dir", metavar="DIR", help="calibration store")
    _add_format(tune)
    tune.set_defaults(run=_tune_piston)

    sweep = commands.add_parser(
        "sweep", help="run a grid of configurations as Dask tasks, with a summary table"
    )
    sweep.add_argument("sweep", metavar="SWEEP.toml", help="the sweep definition")
    sweep.add_argument(
        "--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (default: a local one)"
    )
    sweep.add_argument(
        "--workers", type=int, metavar="N", help="local worker processes (default: one per core)"
    )
    sweep.add_argument("--out", metavar="DIR", help="sweep folder (default: sweeps/NAME)")
    sweep.add_argument(
        "--calibration-dir",
        metavar="DIR",
        help="calibration store, shared by the workers "
        "(default: $PSISIM_CALIBRATION_DIR or ~/.cache/psisim/calibration)",
    )
    sweep.set_defaults(run=_sweep)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``psisim``; bad input prints one line on stderr and returns 2."""
    args = build_parser().parse_args(argv)

    def command() -> int:
        status = args.run(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the guard
        return status

    def resumable() -> str:
        """Ctrl-C's hint: how to go on, where a run was started in a folder."""
        started = args.run is _run and args.out is not None and not args.dry_run
        if started and (Path(args.out) / "run.json").is_file():
            return f"; continue with --resume --out {args.out}"
        return ""

    return guarded("psisim", command, resumable)


if __name__ == "__main__":
    sys.exit(main())
