"""``psisim run``, ``psisim calibrate`` and ``psisim bench``: closed-loop runs, their calibration
and the timing of their steps."""

from __future__ import annotations

import argparse
import json
import sys
import time

from psidesign.cli import add_system_options
from psidesign.errors import DesignError
from psisim.cli.common import (
    ENGINES,
    ESTIMATE_STEPS,
    add_calibration_dir,
    add_cluster_options,
    add_format,
    calibration_store,
    positive_count,
    progress_bar,
    request_of,
    to_stderr,
    warn,
)


def announce(config, engine, out, timed: bool) -> None:
    """What a run is about to cost, before anything is built: its steps and memory (and, when
    its steps are timed here, when the wall time will be estimated); ``out`` None: a dry run."""
    gib = engine.estimate_memory_bytes(config) / 1024**3
    when = f"; wall time estimated after the first {2 * ESTIMATE_STEPS} steps" if timed else ""
    where = "a dry run, timing a few steps" if out is None else f"into {out}"
    print(
        f"psisim: {config.system} in {config.scenario}: {config.steps:,} steps "
        f"({config.duration:g} s at {config.frame_rate:g} Hz), {where}; memory about "
        f"{gib:.1f} GiB per engine{when}",
        file=sys.stderr,
        flush=True,
    )


def built_loop(engine, config, store):
    """The loop of ``config``, its calibration from ``store`` or made now (saying so first, with
    its progress and the time it has left)."""
    if not store.holds(engine.store_key(config)):
        print(
            f"psisim: {store.root} holds no calibration of this configuration: making it "
            "first (progress and time left follow)",
            file=sys.stderr,
            flush=True,
        )
    update, close = progress_bar(None, f"{config.system} calibration", "actuator")
    try:
        return engine.build(config, store, progress=update)
    finally:
        close()


def dry_run(config, engine, store) -> int:
    """Build the loop (calibrating it if the store lacks it), time a few steps, print what the
    run would cost; write no run folder."""
    from psisim.progress import duration_text, peak_memory_gib
    from psisim.studies.bench import time_steps

    announce(config, engine, None, timed=False)
    for warning in config.warnings:
        warn(warning)
    loop = built_loop(engine, config, store)
    step_s, _ = time_steps(loop, config.steps_per_second, ESTIMATE_STEPS)
    print(
        f"{config.steps:,} steps of {config.system} in {config.scenario} at "
        f"{step_s:.3g} s a step (median of {ESTIMATE_STEPS}): about "
        f"{duration_text(config.steps * step_s)} of wall time; peak memory "
        f"{peak_memory_gib():.1f} GiB (estimate "
        f"{engine.estimate_memory_bytes(config) / 1024**3:.1f} GiB); no run written"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    """``psisim run``: what the folder gets is `psisim.products.run.plan_run`'s to decide."""
    from psisim.engines.assembly import engine_kind
    from psisim.products.run import loop_warning, plan_run
    from psisim.studies.sweep import check_workers

    if args.dry_run and (args.resume or args.reuse or args.segments):
        raise DesignError(
            "--dry-run estimates a new run: it takes no --resume, --reuse, --segments"
        )
    if args.out is None and not args.dry_run:
        raise DesignError("--out DIR: a run needs a folder to write into (--dry-run needs none)")
    check_workers(args.workers)
    config = definition = request = None
    if not args.resume:
        request = request_of(args, args.scenario, args.duration, args.seed)
        config, definition = request.resolve()
    store = calibration_store(args)
    if args.dry_run:
        engine_kind(args.engine).check_memory(config)
        return dry_run(config, engine_kind(args.engine), store)
    plan = plan_run(
        args.out,
        config,
        args.engine,
        reuse=args.reuse,
        resume=args.resume,
        segments=args.segments,
        burn_in=args.burn_in,
        store=store,
        definition=definition,
        request=None if request is None else request.to_dict(),
    )
    if plan.kept:
        from psisim.products.report_section import section_is_current, write_report_section

        if not section_is_current(args.out):  # made by an older psisim: remade, the run kept
            write_report_section(args.out)
        print(f"{args.out}: the complete run of this configuration is kept as it is")
        return 0
    config = plan.config
    if not plan.resumed:
        announce(config, engine_kind(plan.engine), args.out, timed=plan.segments is None)
        for warning in config.warnings:
            warn(warning)
    record = _carried_out(plan, store, args)
    print(
        f"{args.out}: {config.steps} steps of {config.system} in {config.scenario} "
        f"({record['wall_time_s']:.1f} s wall time)"
    )
    warning = loop_warning(record["loop"])
    if warning is not None:
        warn(warning)
    return 0


def _carried_out(plan, store, args) -> dict:
    """Run a plan with its progress on stderr: the calibration's first, then the steps' (or the
    segments' on a Dask cluster)."""
    from psisim.engines.assembly import engine_kind
    from psisim.products.run import carry_out

    config = plan.config
    loop = built_loop(engine_kind(plan.engine), config, store)
    if plan.segments is not None:
        from psisim.studies.sweep import dask_client

        with dask_client(args.scheduler, args.workers) as client:
            return carry_out(plan, store, client=client, report=to_stderr, loop=loop)
    update, close = progress_bar(
        config.steps,
        f"{config.system} {config.scenario}",
        "step",
        1 / config.frame_rate,
        estimate_after=ESTIMATE_STEPS,
    )
    try:
        return carry_out(plan, store, progress=update, loop=loop)
    finally:
        close()


def calibrate(args: argparse.Namespace) -> int:
    """``psisim calibrate``: the calibration a run needs, built or found in the store."""
    from psisim.engines.assembly import engine_kind
    from psisim.progress import peak_memory_gib

    config = request_of(args).config()
    engine = engine_kind(args.engine)
    engine.check_memory(config)
    store = calibration_store(args)
    start = time.perf_counter()
    calibration = built_loop(engine, config, store).calibration
    result = {
        "system": config.system,
        "engine": engine.name,
        "key": calibration.key,
        "from_store": calibration.reused,
        "interaction_method": calibration.method,
        "modes": calibration.modes,
        "slopes": calibration.slopes,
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


def bench(args: argparse.Namespace) -> int:
    """``psisim bench``: full-fidelity steps of the fast engine timed, against the floor of its
    FFTs and reconstructor, and against the reference engine in the same run."""
    from psisim.control.calibration import CalibrationStore, default_store_path
    from psisim.control.reconstructor import stream_seconds
    from psisim.engines import fast, reference
    from psisim.progress import peak_memory_gib
    from psisim.studies.bench import fft_floor, prime_predictors, time_steps

    config = request_of(args).config()
    store = CalibrationStore(default_store_path())
    # The stored calibration when there is one; otherwise a zero reconstructor of the full size,
    # which costs the same per step.
    calibrated = store.holds(fast.KIND.store_key(config))
    loop = fast.build(config, store, calibrated=calibrated)
    predictor = prime_predictors(loop)
    fast_step, stages = time_steps(loop, config.steps_per_second, args.steps)
    floor_fft = fft_floor(loop)
    floor_reconstructor = stream_seconds(loop.controllers[0].reconstructor)
    backend = loop.pyramid.optics.backend.name
    result = {
        "system": config.system,
        "pyramid_faces": config.pyramid_faces,
        "steps": args.steps,
        "backend": backend,
        "calibrated": calibrated,
        "reconstructor_precision": config.reconstructor_precision,
        "fast_step_s": fast_step,
        "floor_step_s": floor_fft + floor_reconstructor,
        "floor_fft_s": floor_fft,
        "floor_reconstructor_s": floor_reconstructor,
        "stages_s": stages,
    }
    if predictor is not None:  # the prediction is in the reconstruct stage
        result |= predictor
        result["predictor_fit_per_step_s"] = (
            predictor["predictor_fit_s"] / predictor["predictor_refresh_frames"]
        )
    if args.reference:
        stock = reference.build(config, None, calibrated=False)
        prime_predictors(stock, fit=False)
        result["reference_step_s"], result["reference_stages_s"] = time_steps(
            stock, config.steps_per_second, max(5, args.steps // 4)
        )
        result["speedup"] = result["reference_step_s"] / fast_step
    result["fast_over_floor"] = fast_step / result["floor_step_s"]
    result["peak_rss_gb"] = peak_memory_gib()
    if args.format == "json":
        print(json.dumps(result, indent=2))
        return 0
    _print_bench(config, args, result, backend)
    return 0


def _print_bench(config, args, result: dict, backend: str) -> None:
    """`bench`'s table."""
    how = "calibrated reconstructor" if result["calibrated"] else "zero reconstructor, full size"
    print(
        f"{config.system}: {args.steps} full-fidelity steps ({config.modulation_steps} "
        f"modulation steps, PSF and coronagraph every step) on {backend}, {how}"
    )
    rows = [
        ("fast step", result["fast_step_s"]),
        *((f"  {name}", value) for name, value in result["stages_s"].items()),
        ("floor", result["floor_step_s"]),
        ("  FFTs", result["floor_fft_s"]),
        ("  reconstructor", result["floor_reconstructor_s"]),
    ]
    if "predictor_fit_s" in result:
        rows.append(("predictor fit, shared", result["predictor_fit_per_step_s"]))
    if args.reference:
        rows.append(("reference step", result["reference_step_s"]))
    print(f"{'':<22} {'per step':>13}")
    for name, value in rows:
        print(f"{name:<22} {1e3 * value:10.2f} ms")
    if args.reference:
        print(f"{'speedup':<22} {result['speedup']:10.1f} x")
    print(f"{'fast / floor':<22} {result['fast_over_floor']:10.2f}")
    print(f"{'peak memory':<22} {result['peak_rss_gb']:10.2f} GB")


def add_run(commands) -> None:
    """The ``run`` command's parser."""
    parser = commands.add_parser(
        "run", help="a closed-loop run: telemetry, PSF and coronagraphic images"
    )
    add_system_options(parser)
    parser.add_argument(
        "--scenario",
        metavar="NAME|PATH",
        help="built-in scenario or path (default: the system's own)",
    )
    parser.add_argument("--duration", type=float, metavar="SECONDS", help="override the scenario's")
    parser.add_argument("--out", metavar="DIR", help="run folder (not for --dry-run)")
    parser.add_argument("--seed", type=int, metavar="N", help="override the scenario's seed")
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="fast",
        help="fast (FFT optics, complex64) or reference (stock HCIPy) (default: fast)",
    )
    parser.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="time a few steps (calibrating first if the store lacks it) and print the run's "
        "wall time and memory; no run is written (no --out needed)",
    )
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="keep a complete run of the same configuration in --out (simulate nothing), resume "
        "an interrupted one, refuse another configuration's",
    )
    parser.add_argument(
        "--segments",
        type=int,
        metavar="N",
        help="run as N contiguous time segments, as Dask tasks (finished ones kept)",
    )
    parser.add_argument(
        "--burn-in",
        type=float,
        default=0.1,
        metavar="SECONDS",
        help="loop closed from a flat DM this long before each segment, not recorded (0.1)",
    )
    add_cluster_options(parser.add_mutually_exclusive_group())
    add_calibration_dir(parser)
    parser.set_defaults(run=run)


def add_commands(commands) -> None:
    """``run``, ``bench`` and ``calibrate``."""
    add_run(commands)
    timing = commands.add_parser(
        "bench", help="time full-fidelity steps of the fast (and the reference) engine"
    )
    add_system_options(timing)
    timing.add_argument(
        "--steps",
        type=positive_count,
        default=20,
        metavar="N",
        help="full-fidelity steps timed (default: 20)",
    )
    timing.add_argument(
        "--reference",
        action="store_true",
        help="also time the stock-HCIPy reference engine in the same run",
    )
    add_format(timing)
    timing.set_defaults(run=bench)

    calibration = commands.add_parser(
        "calibrate",
        help="build (or find in the store) the calibration a run of this definition needs",
    )
    add_system_options(calibration)
    calibration.add_argument(
        "--engine", choices=ENGINES, default="fast", help="engine calibrated (default: fast)"
    )
    add_calibration_dir(calibration)
    add_format(calibration)
    calibration.set_defaults(run=calibrate)
