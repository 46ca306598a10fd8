"""``maryland export-mjcf`` and ``export-c``: the robot in other tools' formats."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..fileio import atomic_write_bytes, writable_folder
from ..interop.mjcf import DEFAULT_TIMESTEP, STABLE_TIMESTEP
from .options import add_robot_options, robot_params

#: The MJCF file unless told otherwise.
DEFAULT_MJCF_FILE = Path("maryland.xml")
#: The C export's folder unless told otherwise.
DEFAULT_C_FOLDER = Path("maryland-c")


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    export = commands.add_parser("export-mjcf", help="write a MuJoCo (MJCF) model of the robot")
    add_robot_options(export)
    export.add_argument(
        "--out", type=Path, default=DEFAULT_MJCF_FILE, metavar="FILE",
        help=f"output file (default {DEFAULT_MJCF_FILE})",
    )  # fmt: skip
    export.add_argument(
        "--timestep", type=float, default=DEFAULT_TIMESTEP, metavar="S",
        help=f"MuJoCo time step, s (default {DEFAULT_TIMESTEP:g}: sub-millimetre agreement "
        "with the rigid model)",
    )  # fmt: skip
    export.set_defaults(func=cmd_export_mjcf)

    c_export = commands.add_parser(
        "export-c", help="standalone C99 of the kinematics and dynamics, for a robot's own loop"
    )
    add_robot_options(c_export)
    c_export.add_argument(
        "--out", type=Path, default=DEFAULT_C_FOLDER, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_C_FOLDER})",
    )  # fmt: skip
    c_export.set_defaults(func=cmd_export_c)


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    """Write the MJCF model of the robot."""
    from ..interop.mjcf import write_mjcf

    params = robot_params(args)
    path = write_mjcf(params, args.out, timestep=args.timestep)
    if args.timestep > STABLE_TIMESTEP:
        print(
            f"warning: --timestep {args.timestep:g} s is above {STABLE_TIMESTEP:g} s, the "
            "largest MuJoCo step measured stable for these stiff loop closures (the paper's "
            "geometry went unstable at 0.0005 s): the model may blow up in MuJoCo",
            file=sys.stderr,
        )
    print(f"maryland export-mjcf: {params.name} -> {path} (MuJoCo timestep {args.timestep:g} s)")
    return 0


def cmd_export_c(args: argparse.Namespace) -> int:
    """Write the standalone C99 library of the robot's kinematics and dynamics."""
    from ..interop.c_export import export_c

    writable_folder(args.out)
    params = robot_params(args)
    files = export_c(params)
    for name, data in files.items():
        atomic_write_bytes(args.out / name, data)
    print(f"maryland export-c: {params.name} -> {args.out}/ ({', '.join(files)})")
    print(f"  build: cc -std=c99 -O2 -Wall -Wextra -Werror -c {args.out}/maryland_export.c")
    if not params.has_dynamics:
        print(
            f"  note: {params.name} has no masses: maryland_default_params holds NAN for them, "
            "so the dynamics return MARYLAND_NOT_FINITE until the caller's struct sets them"
        )
    return 0
