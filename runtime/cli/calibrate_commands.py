"""``maryland calibrate``: the geometry and the encoder zeros from measured poses;
``maryland calibration-poses``: the poses to measure."""

from __future__ import annotations

import argparse
import math
import shlex
import time
from pathlib import Path

from ..fileio import atomic_write_bytes, json_bytes, writable_file, writable_folder
from .options import add_robot_options, robot_params

DEFAULT_CALIBRATE_FOLDER, DEFAULT_POSES_FILE = Path("calibrate-out"), Path("calibration-poses.csv")
#: The columns of a pose list: where to send the platform (m) and the start robot's
#: readings there (rad); not a measurement file's x, y, z, so one is not taken for the other.
POSE_COLUMNS = ("target_x", "target_y", "target_z", "theta1_1", "theta1_2", "theta1_3")
#: The calibration's files, by role.
CALIBRATED_FILE, RECORD, CHART = "calibrated.toml", "calibration.json", "calibration.png"


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    from ..studies.calibration import FRAMES, POSITION_COLUMNS, READING_COLUMNS, SD_AXIS_COLUMNS

    calibrate = commands.add_parser(
        "calibrate", help="fit each limb's geometry and encoder zero to measured poses (CSV)"
    )
    calibrate.add_argument(
        "measurements", nargs="+", type=Path, metavar="MEASUREMENTS",
        help=f"CSV with a header: {', '.join(READING_COLUMNS)} (encoder readings, rad), "
        f"{', '.join(POSITION_COLUMNS)} (the measured platform centre, m), optionally sd or "
        f"{', '.join(SD_AXIS_COLUMNS)} (each row's position standard deviation, m)",
    )  # fmt: skip
    add_robot_options(calibrate)
    calibrate.add_argument(
        "--estimate", required=True, metavar="NAMES",
        help="'geometry' (every entry the poses can identify) or a comma list: entries such "
        "as b_2, phi_1, zero_offset_3, or keys for the three limbs (a, b, ..., phi, zero_offset)",
    )  # fmt: skip
    calibrate.add_argument(
        "--frame", choices=FRAMES, default="base",
        help="base: the positions are in the robot's base frame; fit: also fit the "
        "instrument's pose (default base)",
    )  # fmt: skip
    calibrate.add_argument(
        "--holdout", type=int, default=0, metavar="N",
        help="rows (evenly spread) kept out of the fit and scored after it (default 0)",
    )  # fmt: skip
    calibrate.add_argument(
        "--out", type=Path, default=DEFAULT_CALIBRATE_FOLDER, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_CALIBRATE_FOLDER}): {CALIBRATED_FILE}, "
        f"{RECORD}, {CHART}",
    )  # fmt: skip
    calibrate.set_defaults(func=cmd_calibrate)

    from ..studies.calibration_poses import (
        DEFAULT_EDGE_MARGIN,
        DEFAULT_POSITION_SD,
        DEFAULT_READING_SD,
    )
    from ..studies.workspace import MIN_CONDITIONING

    poses = commands.add_parser(
        "calibration-poses", help="the poses to measure for a calibration (most informative)"
    )
    poses.add_argument(
        "--count", type=int, required=True, metavar="N", help="poses to choose"
    )  # fmt: skip
    add_robot_options(poses)
    poses.add_argument(
        "--estimate", default="geometry", metavar="NAMES",
        help="what the calibration will estimate, as calibrate takes it (default geometry)",
    )  # fmt: skip
    poses.add_argument("--frame", choices=FRAMES, default="base",
                       help="as calibrate takes it (default base)")  # fmt: skip
    poses.add_argument(
        "--candidates", type=Path, default=None, metavar="FILE",
        help="CSV with x, y, z (m): the positions to choose from, your robot's safe region "
        "(default random ones over the workspace)",
    )  # fmt: skip
    poses.add_argument(
        "--margin", type=float, default=DEFAULT_EDGE_MARGIN, metavar="M",
        help=f"distance from the workspace's edge and the base plane, m (default "
        f"{DEFAULT_EDGE_MARGIN:g}; J's inverse condition number at least {MIN_CONDITIONING:g})",
    )  # fmt: skip
    poses.add_argument(
        "--position-sd", type=float, default=DEFAULT_POSITION_SD, metavar="M",
        help=f"the instrument's error per coordinate, m (default {DEFAULT_POSITION_SD:g})",
    )  # fmt: skip
    poses.add_argument(
        "--reading-sd", type=float, default=DEFAULT_READING_SD, metavar="RAD",
        help=f"the encoders' error, rad (default {DEFAULT_READING_SD:g})",
    )  # fmt: skip
    poses.add_argument("--seed", type=int, default=0,
                       help="of the random candidates and the comparison (default 0)")  # fmt: skip
    poses.add_argument(
        "--out", type=Path, default=DEFAULT_POSES_FILE, metavar="FILE",
        help=f"the pose list (default ./{DEFAULT_POSES_FILE}): {', '.join(POSE_COLUMNS)}",
    )  # fmt: skip
    poses.set_defaults(func=cmd_calibration_poses)


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Read the poses, fit, print the estimates and write the results."""
    from ..outputs.calibration_plots import calibration_chart
    from ..studies.calibration import calibrate, read_measurements, resolve_names

    params = robot_params(args)
    resolve_names(args.estimate, args.frame)  # before the files are read
    writable_folder(args.out)
    data = read_measurements(args.measurements)
    print(f"maryland calibrate: {len(data.readings)} poses from {len(args.measurements)} "
          f"file(s); start {params.name}; frame {args.frame}")  # fmt: skip
    start = time.perf_counter()
    result = calibrate(data, params, args.estimate, args.frame, args.holdout)
    elapsed = time.perf_counter() - start
    micro = 1e6
    held_out = ""
    if result.holdout_rms_after is not None and result.holdout_rms_before is not None:
        held_out = (f"; {int(result.held_out.sum())} held-out poses "
                    f"{result.holdout_rms_before * micro:.1f} -> "
                    f"{result.holdout_rms_after * micro:.1f} um")  # fmt: skip
    print(f"  {elapsed:.2f} s: position residual RMS {result.rms_before * micro:.1f} um at "
          f"the start -> {result.rms_after * micro:.1f} um{held_out}; scaled Jacobian rank "
          f"{result.rank} of {len(result.estimates)}, condition "
          f"{result.condition:.3g}")  # fmt: skip
    width = max(len(name) for name in result.estimates) + 2
    print(f"  {'name':<{width}}{'start':>14}{'estimate':>14}{'std error':>11}  "
          f"{'95 % interval':<32}unit")  # fmt: skip
    for name, e in result.estimates.items():
        interval = f"[{e.ci95[0]:.7g}, {e.ci95[1]:.7g}]"
        print(f"  {name:<{width}}{e.start:14.7g}{e.value:14.7g}{e.standard_error:11.2g}  "
              f"{interval:<31} {e.unit}")  # fmt: skip
    asked = {name: why for name, why in result.held.items() if why != "not asked for"}
    for name, why in asked.items():
        print(f"  held {name}: {why}")
    header = f"# calibrated by: {args.command_line}\n"
    if args.frame == "fit":
        origin, turn = result.frame[1], result.estimates["frame_rz"].value
        header += (f"# the instrument's frame: base origin at {origin.round(6).tolist()} m, "
                   f"turned {math.degrees(turn):.4f} deg about z (calibration.json)\n")  # fmt: skip
    written = {
        CALIBRATED_FILE: (header + result.params.to_toml()).encode(),
        RECORD: json_bytes({"status": "ok", "command": args.command_line, **result.summary()}),
        CHART: calibration_chart(result),
    }
    for name, content in written.items():
        atomic_write_bytes(args.out / name, content)
    print(f"  wrote {', '.join(str(args.out / name) for name in written)}")
    rerun = ["maryland", "ik", "0", "0", "0.35", "--params", str(args.out / CALIBRATED_FILE)]
    print(f"  use it: {shlex.join(rerun)} (every command takes --params)")
    return 0


def cmd_calibration_poses(args: argparse.Namespace) -> int:
    """Choose the poses, print the index against random ones, write the list."""
    import numpy as np

    from ..studies.calibration import read_columns
    from ..studies.calibration_poses import choose_poses

    params = robot_params(args)
    writable_file(args.out)
    candidates, rows = None, ()
    if args.candidates is not None:
        candidates, rows = read_columns(args.candidates, ("x", "y", "z"), "candidate")
    start = time.perf_counter()
    choice = choose_poses(
        params, args.count, args.estimate, args.frame, candidates, args.margin,
        args.position_sd, args.reading_sd, args.seed, rows,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    micro = 1e6
    ratio = np.median(
        [choice.standard_errors[n] / choice.random_standard_errors[n] for n in choice.unknowns]
    )
    print(
        f"maryland calibration-poses: {args.count} of {choice.candidates} candidates for "
        f"{len(choice.unknowns)} unknowns ({params.name}, frame {args.frame}), {elapsed:.1f} s"
    )
    print(f"  predicted positioning error after the fit (RMS over the candidates): "
          f"{choice.positioning * micro:.1f} um, {args.count} random candidates "
          f"{choice.random_positioning * micro:.1f} um; the estimates' standard errors "
          f"{ratio:.2f} of the random set's (median); D index {choice.d_index:.3g} against "
          f"{choice.random_d_index:.3g}")  # fmt: skip
    table = np.hstack([choice.positions, choice.readings])
    lines = [",".join(POSE_COLUMNS), *(",".join(f"{v:.12g}" for v in row) for row in table)]
    atomic_write_bytes(args.out, ("\n".join(lines) + "\n").encode())
    print(
        f"  wrote {args.out}: send the robot to each, measure the platform, and give "
        "calibrate the readings and the positions (theta1_1..3, x, y, z)"
    )
    return 0
