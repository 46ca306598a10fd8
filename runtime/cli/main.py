"""`main`: the ``maryland`` command's parser and its one-line error handling."""

from __future__ import annotations

import argparse
import difflib
import logging
import os
import shlex
import signal
import sys
import warnings
from collections.abc import Sequence

from ..errors import DivergenceError, IdentificationError, InfeasibleError, MarylandError
from ..version import PACKAGE_VERSION
from . import (
    calibrate_commands,
    export_commands,
    identify_commands,
    model_commands,
    plan_commands,
    run_commands,
    study_commands,
)
from .options import OneLineParser
from .status import (
    BROKEN_PIPE,
    INTERNAL_ERROR,
    INTERRUPTED,
    TERMINATED,
    USER_ERROR,
    WORK_FAILED,
)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be: a command stops as it does on an interrupt
    (a sweep writes its finished groups and says how to resume)."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand, each handler set as ``func``."""
    parser = OneLineParser(
        prog="maryland",
        description="SymPy -> CasADi -> C model and closed-loop simulator of the Maryland "
        "(Tsai-Stamper) manipulator",
    )
    parser.add_argument("--version", action="version", version=f"maryland {PACKAGE_VERSION}")
    commands = parser.add_subparsers(dest="command", required=True)
    for group in (model_commands, run_commands, plan_commands, study_commands,
                  identify_commands, calibrate_commands, export_commands):  # fmt: skip
        group.register(commands)
    for subparser in commands.choices.values():
        subparser.set_defaults(subparser=subparser)
    return parser


def _refuse_unknown_options(parser: argparse.ArgumentParser, argv: Sequence[str]) -> None:
    """A misspelt option of the subcommand ``argv`` names, named before argparse's own checks
    (which would report a required option missing first: ``plan --cylce adept`` said one of
    --line, --path, --cycle is required), with the nearest options it takes. A word that
    starts an option's name is that option (argparse takes unique prefixes)."""
    commands = next(
        action for action in parser._actions if isinstance(action, argparse._SubParsersAction)
    )
    if not argv or argv[0] not in commands.choices:
        return
    subparser = commands.choices[argv[0]]
    known = [name for name in subparser._option_string_actions if name.startswith("--")]
    for word in argv[1:]:
        if word == "--":
            return
        name = word.split("=", 1)[0]
        if not name.startswith("--") or any(option.startswith(name) for option in known):
            continue
        near = difflib.get_close_matches(name, known, n=3, cutoff=0.75)
        hint = f"; did you mean {' or '.join(near)}?" if near else ""
        subparser.error(f"unrecognized option {name}{hint}")


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    """A library warning as the command's other warnings read: no file, line or class."""
    return f"warning: {message}\n"


def _announce_to(stream) -> None:
    """The package's progress notes (a first use's compiles: `logging` INFO of "maryland")
    as ``note:`` lines on ``stream``, once per process."""
    logger = logging.getLogger("maryland")
    if not logger.handlers:
        handler = logging.StreamHandler(stream)
        handler.setFormatter(logging.Formatter("note: %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``maryland`` command."""
    warnings.formatwarning = _one_line_warning
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    _refuse_unknown_options(parser, argv)
    args, extra = parser.parse_known_args(argv)
    if extra:  # named by the subcommand's parser, whose help lists what it takes
        args.subparser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.command_line = shlex.join(["maryland", *argv])  # what reproduces the run
    signal.signal(signal.SIGTERM, _terminate)
    if sys.stderr.isatty():  # someone waits at a terminal: say what a first use compiles
        _announce_to(sys.stderr)
    try:
        status = int(args.func(args))
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return status
    except BrokenPipeError:  # the reader went away (`maryland ... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE
    except (DivergenceError, IdentificationError, InfeasibleError) as exc:  # after the work
        print(f"maryland: failed: {exc}", file=sys.stderr)
        return WORK_FAILED
    except MarylandError as exc:
        print(f"maryland: error: {exc}", file=sys.stderr)
        return USER_ERROR
    except OSError as exc:  # one line: what the OS said and about which file, no errno
        where = f": {exc.filename}" if exc.filename else ""
        print(f"maryland: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return USER_ERROR
    except Terminated:
        print("maryland: terminated (SIGTERM)", file=sys.stderr)
        return TERMINATED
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
