"""`main`: the ``maryland`` command's parser and its one-line error handling."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from ..errors import MarylandError
from . import export_commands, model_commands, run_commands, study_commands

#: Exit statuses: a user error (one line on stderr), a bug, an interrupt.
USER_ERROR, INTERNAL_ERROR, INTERRUPTED = 2, 3, 130


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand, each handler set as ``func``."""
    parser = argparse.ArgumentParser(
        prog="maryland",
        description="SymPy -> CasADi -> C model and closed-loop simulator of the Maryland "
        "(Tsai-Stamper) manipulator",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    for group in (model_commands, run_commands, study_commands, export_commands):
        group.register(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``maryland`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (MarylandError, OSError) as exc:
        print(f"maryland: error: {exc}", file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt:
        print("maryland: interrupted", file=sys.stderr)
        return INTERRUPTED
    except Exception as exc:  # a bug, not a user error: still one line, traceback on request
        if os.environ.get("MARYLAND_DEBUG"):
            raise
        print(
            f"maryland: internal error: {type(exc).__name__}: {exc} "
            "(set MARYLAND_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return INTERNAL_ERROR
