"""The ``psisim`` command line: end-to-end closed-loop simulation runs, what is made of them and
the studies of several (one module per group of commands: `psisim.cli.runs`,
`psisim.cli.products`, `psisim.cli.studies`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from psidesign import __version__
from psidesign.cli import command_parser, guarded
from psisim.cli import products, runs, studies


def build_parser() -> argparse.ArgumentParser:
    parser, commands = command_parser(
        "psisim", "End-to-end AO simulation of PSI-Red and Keck II.", __version__
    )
    runs.add_commands(commands)
    products.add_commands(commands)
    studies.add_commands(commands)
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
        started = args.run is runs.run and args.out is not None and not args.dry_run
        if started and (Path(args.out) / "run.json").is_file():
            return f"; continue with --resume --out {args.out}"
        return ""

    return guarded("psisim", command, resumable)
