"""Options several subcommands share, and reading them (each file once).

A run's options are `..sim.run_spec.RunSpec`'s settings, one option each
(``--voltage-limit`` is ``voltage_limit``), built here from its fields: their
help, metavar and (for a vector) their entries; every command that runs the
closed loop takes the same group (`add_run_options`) and turns what was given
into a `RunSpec` (`run_spec`), which alone checks and resolves them.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from enum import StrEnum
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ..errors import ParameterError
from ..model.params import PRESET_NAMES, Params
from ..sim.run_spec import RunSpec
from ..sim.setup.settings import AUTO_STEP, DEFAULT_DT
from .status import USER_ERROR

#: The run settings every command that runs the closed loop takes, in help order.
RUN_OPTIONS = tuple(f.name for f in dataclasses.fields(RunSpec))
#: The robot's options (also for the commands that only need the robot).
ROBOT_OPTIONS = ("preset", "params")
#: The single-link model and its LQR design (``maryland gains``).
DESIGN_OPTIONS = (*ROBOT_OPTIONS, "Q", "R", "c_d", "K_m")


def option_flag(name: str) -> str:
    """The command-line flag of setting ``name``: ``--voltage-limit``, ``--K-m``."""
    return "--" + name.replace("_", "-")


def step(text: str) -> float | str:
    """An argparse type: a step in s, or ``auto``."""
    if text == AUTO_STEP:
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a step in s (e.g. {DEFAULT_DT:g}) or {AUTO_STEP!r}"
        ) from None


def _default_text(name: str, value: Any) -> str:
    words = RunSpec.__dataclass_fields__[name].metadata["about"].words
    if words == "":  # no default to quote
        return ""
    if words is not None and value == RunSpec.__dataclass_fields__[name].default:
        return f" (default {words})"
    if isinstance(value, tuple):
        return f" (default {' '.join(f'{v:g}' for v in value)})"
    if isinstance(value, float):
        return f" (default {'none' if math.isinf(value) else f'{value:g}'})"
    return f" (default {value})"


class _Exactly(argparse.Action):
    """An option of as many numbers as it has names (``--Q Q1 Q2 Q3``), read as one or more
    so that more or fewer are named with how many it takes (not "unrecognized arguments:
    1", as argparse's fixed count says of a fourth)."""

    def __init__(self, *args: Any, names: tuple[str, ...] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.names = names

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        names = self.names
        if len(values) != len(names):
            raise argparse.ArgumentError(
                self, f"takes {len(names)} numbers ({' '.join(names)}), got {len(values)}: "
                f"{' '.join(f'{v:g}' for v in values)}"
            )  # fmt: skip
        setattr(namespace, self.dest, values)


class _Formatter(argparse.HelpFormatter):
    """Usage and help that show an `_Exactly` option's names (``--Q Q1 Q2 Q3``)."""

    def _format_args(self, action: argparse.Action, default_metavar: str) -> str:
        if isinstance(action, _Exactly):
            return " ".join(action.names)
        return super()._format_args(action, default_metavar)


#: What argparse reads as a negative number rather than an option: its own forms (-1, -.5)
#: and the exponent forms (-1e-4, -2.5E+3).
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class OneLineParser(argparse.ArgumentParser):
    """The command's parser (and its subcommands'): a mistake is one line, as the command's
    other errors are (argparse prints its whole usage first, many lines before the one that
    matters), and `_Exactly` options show their names. A negative number in exponent form
    (``--noise-std -1e-4``) is a value, as ``-0.0001`` is, so that its option's own check
    names it (argparse took it for an option: "expected one argument")."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        self.exit(USER_ERROR, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_run_options(
    parser: argparse.ArgumentParser,
    names: Iterable[str] = RUN_OPTIONS,
    defaults: Mapping[str, Any] | None = None,
) -> None:
    """Add the options of `RunSpec`'s settings ``names`` to ``parser``.

    ``defaults`` are this command's own defaults where they differ from the
    run's (``tune``'s 24 V limit), quoted in the help. Every option is None
    unless given, so that `run_spec` passes on only what was written.
    """
    names, defaults = list(names), dict(defaults or {})
    fields = {f.name: f for f in dataclasses.fields(RunSpec)}
    if "preset" in names and "params" in names:
        robot = parser.add_mutually_exclusive_group()
    for name in names:
        about = fields[name].metadata["about"]
        default = defaults.get(name, fields[name].default)
        target = robot if name in ROBOT_OPTIONS and "params" in names else parser
        help_text = about.help + _default_text(name, default)
        options: dict[str, Any] = {"default": None, "help": help_text.replace("%", "%%")}
        metavar = about.metavar
        if isinstance(default, bool):
            options = {"action": "store_true", "default": None, "help": about.help}
        elif name == "preset":
            options["choices"] = PRESET_NAMES
        elif name == "params":
            options["type"] = Path
        elif isinstance(choice := fields[name].default, StrEnum):  # a choice
            options["choices"] = [member.value for member in type(choice)]
        elif name == "trajectory":
            pass
        elif name == "dt":
            options["type"] = step
        elif name == "seed":  # a whole number beyond float's 2**53
            options["type"] = _seed
        else:
            options["type"] = float
        if isinstance(metavar, tuple):  # "+" so that a miscount is named, then held to it
            options.update(nargs="+", action=_Exactly, names=metavar)
            metavar = None
        if metavar is not None and "action" not in options:
            options["metavar"] = metavar
        target.add_argument(option_flag(name), dest=name, **options)
    parser.set_defaults(run_defaults=defaults)


def _seed(text: str) -> int:
    """A --seed word as a whole number (its range is the run's to check)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be a whole number from 0 to 2**63 - 1"
        ) from None


def run_spec(args: argparse.Namespace, names: Iterable[str] = RUN_OPTIONS) -> RunSpec:
    """The `RunSpec` of the options ``names`` that were given (and the command's own
    defaults for the others)."""
    given = {name: getattr(args, name) for name in names if getattr(args, name, None) is not None}
    defaults = getattr(args, "run_defaults", None) or {}
    values = {**{k: v for k, v in defaults.items() if k in names}, **given}
    for name, value in values.items():
        if isinstance(value, list):
            values[name] = tuple(value)
    spec = RunSpec.from_mapping(values)  # each value checked first
    varied = getattr(args, "uncertainty", None) is not None  # its rows may give the noise
    if "seed" in given and not spec.noise_std and not varied:
        raise ParameterError(
            f"--seed {given['seed']} picks the measurement noise's draws, but the run has no "
            "noise: give --noise-std (with --mode discrete), or leave --seed out"
        )
    return spec


def option_words(values: Mapping[str, Any]) -> list[str]:
    """The command-line words that give the settings ``values`` (by name), in option order:
    what reruns a run (numbers in their shortest exact form)."""

    def word(value: Any) -> str:
        if isinstance(value, float):
            return repr(value)
        return str(value.value if isinstance(value, StrEnum) else value)

    words = []
    for name in RUN_OPTIONS:
        if name not in values:
            continue
        value = values[name]
        if isinstance(value, bool):
            words += [option_flag(name)] if value else []
            continue
        entries = value if isinstance(value, tuple) else (value,)
        words += [option_flag(name), *(word(v) for v in entries)]
    return words


def add_robot_options(parser: argparse.ArgumentParser) -> None:
    """--preset NAME | --params FILE."""
    add_run_options(parser, ROBOT_OPTIONS)


def robot_params(args: argparse.Namespace) -> Params:
    """The parameter set the options name (the file is read here: call once per command)."""
    return run_spec(args, ROBOT_OPTIONS).load_params()


def angles_in_rad(values: Sequence[float], unit: str) -> np.ndarray:
    """``values`` in ``unit`` ("deg" or "rad") as radians."""
    array = np.asarray(values, dtype=float)
    return np.radians(array) if unit == "deg" else array
