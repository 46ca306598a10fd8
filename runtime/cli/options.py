"""Options several subcommands share, and reading them (each file once).

Defaults come from where they are declared (`..model.params`,
`..sim.settings`); help texts quote them.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..model.params import DEFAULT_PRESET, PRESET_NAMES, Params
from ..sim.settings import (
    AUTO_STEP,
    DEFAULT_DAMPING,
    DEFAULT_DT,
    PAPER_MOTOR_CONSTANT,
    PAPER_Q,
    PAPER_R,
)
from ..sim.trajectory import DEFAULT_TRAJECTORY


def add_robot_options(parser: argparse.ArgumentParser) -> None:
    """--preset NAME | --params FILE."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--preset",
        choices=PRESET_NAMES,
        default=None,
        help=f"shipped parameter set (default {DEFAULT_PRESET})",
    )
    group.add_argument("--params", type=Path, metavar="FILE", help="parameter file (TOML)")


def robot_params(args: argparse.Namespace) -> Params:
    """The parameter set the options name (the file is read here: call once per command)."""
    if args.params is not None:
        return Params.from_toml(args.params)
    return Params.preset(args.preset or DEFAULT_PRESET)


def add_trajectory_option(parser: argparse.ArgumentParser) -> None:
    """--trajectory NAME|FILE, default the paper's."""
    parser.add_argument(
        "--trajectory",
        default=DEFAULT_TRAJECTORY,
        metavar="NAME|FILE",
        help=f"trajectory preset or TOML file (default: {DEFAULT_TRAJECTORY})",
    )


def add_single_link_options(parser: argparse.ArgumentParser) -> None:
    """The paper's single-link model and LQR weights: --Q, --R, --c-d, --K-m."""
    parser.add_argument(
        "--Q",
        type=float,
        nargs=3,
        metavar=("Q1", "Q2", "Q3"),
        default=None,  # None: not given (simulate refuses it beside --gains)
        help=f"LQR state weights for (int e, e, e_dot) (default {' '.join(map(str, PAPER_Q))})",
    )
    parser.add_argument(
        "--R", type=float, default=None, help=f"LQR input weight (default {PAPER_R:g})"
    )
    parser.add_argument(
        "--c-d",
        type=float,
        default=DEFAULT_DAMPING,
        help=f"viscous damping, N m s/rad (default {DEFAULT_DAMPING:g})",
    )
    parser.add_argument(
        "--K-m",
        type=float,
        default=PAPER_MOTOR_CONSTANT,
        help=f"motor constant, N m/V (default {PAPER_MOTOR_CONSTANT:g})",
    )


def single_link_tuning(args: argparse.Namespace, params: Params):
    """The LQR tuning of ``params``' single-link model under the options (`LQRTuning`)."""
    from ..sim.single_link import SingleLinkModel, lqr_pid  # python-control: on use

    model = SingleLinkModel.from_params(params, c_d=args.c_d, motor_constant=args.K_m)
    Q = PAPER_Q if args.Q is None else args.Q
    return lqr_pid(model, Q=Q, R=PAPER_R if args.R is None else args.R)


def angles_in_rad(values: Sequence[float], unit: str) -> np.ndarray:
    """``values`` in ``unit`` ("deg" or "rad") as radians."""
    array = np.asarray(values, dtype=float)
    return np.radians(array) if unit == "deg" else array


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


def add_step_option(parser: argparse.ArgumentParser, default: float | None = DEFAULT_DT) -> None:
    """--dt S | auto."""
    parser.add_argument(
        "--dt",
        type=step,
        default=default,
        metavar="S|auto",
        help=(
            "RK4 step, s, or auto: the largest stable step that meets the accuracy tolerance"
            + (f" (default {default:g})" if default is not None else " (default: the file's)")
        ),
    )
