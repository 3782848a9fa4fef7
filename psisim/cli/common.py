"""What every ``psisim`` command shares: the definition a command asks for, the calibration store,
progress on stderr and the options several commands take."""

from __future__ import annotations

import argparse
import sys

from psidesign.errors import DesignError

ENGINES = ("fast", "reference")

#: Steps timed for a run's wall-time estimate (a run: after as many of warm-up; ``--dry-run``:
#: after one).
ESTIMATE_STEPS = 10


def progress_bar(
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


def warn(text: str) -> None:
    """A warning on stderr."""
    print(f"psisim: warning: {text}", file=sys.stderr)


def to_stderr(text: str) -> None:
    print(f"psisim: {text}", file=sys.stderr)


def request_of(args, scenario=None, duration=None, seed=None):
    """The `psisim.request.RunRequest` of ``--system`` and ``--set`` in a scenario (default:
    the system's), for a duration and seed (default: the scenario's)."""
    from psisim.request import RunRequest

    return RunRequest(args.system, tuple(args.overrides), scenario, duration, seed)


def calibration_store(args):
    """The calibration store of ``--calibration-dir`` (else $PSISIM_CALIBRATION_DIR, else the
    user's cache), refused in one line before anything is computed when it cannot be written."""
    from psidesign.files import writable_folder
    from psisim.control.calibration import CalibrationStore, store_location

    return CalibrationStore(writable_folder(*store_location(args.calibration_dir)))


def add_calibration_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--calibration-dir",
        metavar="DIR",
        help="calibration store (default: $PSISIM_CALIBRATION_DIR or ~/.cache/psisim/calibration)",
    )


def add_format(parser: argparse.ArgumentParser, choices=("table", "json"), note="") -> None:
    """The ``--format`` option of a command that prints a table by default."""
    parser.add_argument(
        "--format",
        choices=choices,
        default="table",
        help=f"output format (default: table{note})",
    )


def positive_count(text: str) -> int:
    """An option's whole number of at least 1 (argparse's ``type``: refused in one line)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: expected at least 1")
    return value


def number_list(text: str, option: str) -> list[float]:
    try:
        return [float(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise DesignError(f"{option} {text}: expected numbers separated by commas") from None


def add_cluster_options(parser, default: str = "") -> None:
    """``--scheduler`` (an existing Dask scheduler) and ``--workers`` (a local cluster's)."""
    parser.add_argument(
        "--scheduler", metavar="ADDRESS", help=f"an existing Dask scheduler{default}"
    )
    parser.add_argument(
        "--workers", type=int, metavar="K", help="local worker processes (default: one per core)"
    )
