"""``maryland plan``: the fastest timing of a path the motors allow."""

from __future__ import annotations

import argparse
import collections
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from ..choices import Feedforward
from ..errors import ParameterError
from ..fileio import atomic_write_bytes, json_bytes, writable_folder
from ..studies.weight_search import DEFAULT_TUNE_VOLTAGE_LIMIT
from .options import RUN_OPTIONS, add_run_options, option_flag, option_words, run_spec

#: Output folder of ``plan`` unless told otherwise.
DEFAULT_PLAN_FOLDER = Path("plan")
#: The plan's files: its record, the trajectory file ``simulate`` runs, the picture.
RECORD, TRAJECTORY, CHART = "plan.json", "trajectory.toml", "plan.png"
#: The run options ``plan`` takes: the run's but its trajectory and duration (the plan
#: makes them).
PLAN_OPTIONS = tuple(n for n in RUN_OPTIONS if n not in ("trajectory", "trajectory_scale",
                                                          "duration"))  # fmt: skip
#: Of them, what the plan itself reads (the robot, the drive, the sampling); the others
#: are the closed loop's, which only ``--check`` runs.
PLANNED_FROM = ("preset", "params", "K_m", "armature", "torque_limit", "current_limit",
                "voltage_limit", "mode", "rate", "dt")  # fmt: skip
#: The paper's supply is none; a plan needs one: ``tune``'s.
PLAN_VOLTAGE_LIMIT = DEFAULT_TUNE_VOLTAGE_LIMIT


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    from ..studies.planning import DEFAULT_POINTS, IGNORABLE

    plan = commands.add_parser(
        "plan", help="the time-optimal timing of a path within the motors' voltage, current "
        "and torque and the platform's speed and acceleration limits",
    )  # fmt: skip
    path = plan.add_mutually_exclusive_group(required=True)
    path.add_argument(
        "--line", nargs=6, type=float, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
        help="a straight line from (X0, Y0, Z0) to (X1, Y1, Z1), m",
    )  # fmt: skip
    path.add_argument(
        "--path", type=Path, metavar="FILE",
        help="a path file: waypoints = [[x, y, z], ...] (m) and blend_radius (m: the "
        "corners' arcs; 0, the default, stops at each)",
    )  # fmt: skip
    path.add_argument(
        "--cycle", choices=("adept",),
        help="the Adept cycle (25 mm up, 305 mm across, down, and back) scaled into the "
        "workspace: cycles per minute",
    )  # fmt: skip
    plan.add_argument(
        "--speed-limit", type=float, default=math.inf, metavar="M_S",
        help="the platform's speed limit, m/s (default none)",
    )  # fmt: skip
    plan.add_argument(
        "--acceleration-limit", type=float, default=math.inf, metavar="M_S2",
        help="the platform's acceleration limit, m/s^2 (default none)",
    )  # fmt: skip
    plan.add_argument(
        "--margin", type=float, default=0.0, metavar="F",
        help="the fraction of the voltage held back for the feedback, in [0, 1) (default 0: "
        "the time-optimal timing at the supply)",
    )  # fmt: skip
    plan.add_argument(
        "--points", type=int, default=DEFAULT_POINTS, metavar="N",
        help=f"grid points along the path (default {DEFAULT_POINTS})",
    )  # fmt: skip
    plan.add_argument(
        "--ignore", nargs="+", choices=IGNORABLE, default=[], metavar="EFFECT",
        help=f"plan as if the drive had no {' or '.join(IGNORABLE)} (to see what that costs: "
        "the voltages written keep it)",
    )  # fmt: skip
    plan.add_argument(
        "--check", action="store_true",
        help="run the planned motion in the closed loop of the run options (--feedforward "
        "computed-torque recommended): tracking error and peak voltage",
    )  # fmt: skip
    plan.add_argument(
        "--out", type=Path, default=DEFAULT_PLAN_FOLDER, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_PLAN_FOLDER}): {RECORD}, {TRAJECTORY}, {CHART}",
    )  # fmt: skip
    add_run_options(plan, PLAN_OPTIONS, defaults={"voltage_limit": PLAN_VOLTAGE_LIMIT})
    plan.set_defaults(func=cmd_plan)


def _path(args: argparse.Namespace, robot):
    """The path the options give, and how to name it (and the cycle, if one)."""
    from ..sim.setup.paths import line_path, path_from_toml
    from ..studies.planning import ADEPT_ACROSS, ADEPT_UP, adept_cycle

    if args.line is not None:
        start, end = np.array(args.line[:3]), np.array(args.line[3:])
        text = f"line {tuple(start.tolist())} -> {tuple(end.tolist())} m"
        return line_path(start, end), text, None
    if args.path is not None:
        path = path_from_toml(args.path)
        return path, f"{args.path} ({len(path.waypoints)} waypoints)", None
    cycle = adept_cycle(robot)
    text = (f"Adept cycle x{cycle.scale:.3g} ({1e3 * ADEPT_UP * cycle.scale:.3g} mm up, "
            f"{1e3 * ADEPT_ACROSS * cycle.scale:.3g} mm across, down and back)")  # fmt: skip
    return cycle.path, text, cycle


def _refuse_unused(args: argparse.Namespace) -> None:
    """The closed loop's options without --check would do nothing: refused, naming why (the
    planner refuses what it cannot ignore)."""
    if not args.check:
        given = [n for n in PLAN_OPTIONS if n not in PLANNED_FROM and getattr(args, n) is not None]
        if given:
            raise ParameterError(
                f"{option_flag(given[0])} is a setting of the closed loop, which only --check "
                "runs: give --check, or leave it out"
            )


def cmd_plan(args: argparse.Namespace) -> int:
    """Plan, print the timing and write plan.json, the trajectory file and the picture."""
    from ..outputs.plan_plots import plan_chart
    from ..sim.setup.trajectory import paper_trajectory, trajectory_toml
    from ..studies.planning import PlanLimits, check_plan, check_points, load_passes, plan

    check_points(args.points)
    limits = PlanLimits(  # the numbers' own checks first, then the folder, then the work
        speed=args.speed_limit, acceleration=args.acceleration_limit, margin=args.margin,
        voltage=PLAN_VOLTAGE_LIMIT if args.voltage_limit is None else args.voltage_limit,
    )  # fmt: skip
    spec = run_spec(args, PLAN_OPTIONS)
    writable_folder(args.out)
    run = spec.resolve()
    robot, settings = run.robot, run.settings
    motor = settings.motor
    _refuse_unused(args)
    sampling = settings.controller.sampling
    rate = sampling.rate if sampling is not None else 1.0 / settings.dt
    path, text, cycle = _path(args, robot)
    drive = (f"ideal motor K_m {motor.K_m:g} N m/V" if motor.armature is None else
             f"armature R {motor.armature.R:g} ohm, K_t {motor.armature.K_t:g} N m/A, K_b "
             f"{motor.armature.K_b:g} V s/rad")  # fmt: skip
    print(f"maryland plan: {text}, {path.length:.4g} m; {robot.params.name}, {drive}, supply "
          f"{limits.voltage:g} V, margin {limits.margin:g}")  # fmt: skip
    load_passes()  # apart from the planning's own time: a first use compiles them
    start = time.perf_counter()
    planned = plan(robot, path, limits, motor, args.points, rate, args.ignore)
    elapsed = time.perf_counter() - start
    speed = float(planned.s_dot.max())  # |p'| = 1: the path's speed is s_dot
    binding = collections.Counter(planned.active).most_common(3)
    print(f"  duration {planned.duration * 1e3:.2f} ms (planned in {elapsed * 1e3:.0f} ms on "
          f"{len(planned.s)} grid points); peak speed {speed:.3g} m/s, peak voltage "
          f"{planned.peak('voltage'):.4g} V of {limits.usable_voltage:.4g}")  # fmt: skip
    print("  binding: " + ", ".join(f"{name} on {count} of {len(planned.active)} intervals"
                                    for name, count in binding))  # fmt: skip
    if planned.ignored and planned.peak("voltage") > limits.usable_voltage:
        needed = planned.peak("voltage")
        print(f"warning: planned without {' and '.join(planned.ignored)}, the motion needs "
              f"{needed:.4g} V of the {limits.usable_voltage:.4g} V it may use",
              file=sys.stderr)  # fmt: skip
    record = planned.record()
    if cycle is not None:
        record["cycle"] = _cycle_report(robot, planned, cycle.scale, limits, motor, args.points,
                                        rate, paper_trajectory())  # fmt: skip
    if args.check:
        if settings.controller.feedforward is Feedforward.NONE:
            print("note: the check runs without feedforward: --feedforward computed-torque "
                  "lets the loop follow a fast plan", file=sys.stderr)  # fmt: skip
        checked = check_plan(planned, spec)
        record["check"] = checked.record()
        print(f"  check ({settings.controller.feedforward.value} feedforward): position error "
              f"max {checked.max_position_error_m * 1e3:.3g} mm, RMS "
              f"{checked.rms_position_error_m * 1e3:.3g} mm; peak voltage "
              f"{checked.peak_voltage_V:.4g} V of {limits.voltage:g}, at the limit "
              f"{checked.saturated_fraction:.1%} of the time")  # fmt: skip
    record["command"] = args.command_line
    written = {
        RECORD: json_bytes(record),
        TRAJECTORY: trajectory_toml([planned.timed_path.table()], "plan").encode(),
        CHART: plan_chart(planned),
    }
    for name, content in written.items():
        atomic_write_bytes(args.out / name, content)
    print(f"  wrote {', '.join(str(args.out / name) for name in written)}")
    given = {n: getattr(run.spec, n) for n in PLAN_OPTIONS if getattr(args, n) is not None}
    given["voltage_limit"] = limits.voltage  # the plan's supply (simulate's default is none)
    given.setdefault("feedforward", Feedforward.COMPUTED_TORQUE)
    rerun = ["maryland", "simulate", "--trajectory", str(args.out / TRAJECTORY),
             *option_words(given)]  # fmt: skip
    print(f"  run it: {shlex.join(rerun)}")
    return 0


def _cycle_report(robot, planned, scale, limits, motor, points, rate, paper) -> dict:
    """Cycles per minute, against a plan without back-EMF and friction and the paper
    trajectory's speeds; printed and for plan.json."""
    from ..studies.planning import applicable_ignores, plan

    per_minute = 60.0 / planned.duration
    leave_out = list(applicable_ignores(robot.params, motor))
    print(f"  Adept cycle: {per_minute:.1f} cycles per minute")
    report: dict = {"scale": scale, "cycles_per_minute": per_minute}
    if leave_out:
        naive = plan(robot, planned.path, limits, motor, points, rate, leave_out)
        print(f"  planned without {' and '.join(leave_out)}: {60.0 / naive.duration:.1f} "
              f"cycles per minute, a motion that needs {naive.peak('voltage'):.4g} V of "
              f"{limits.usable_voltage:.4g}")  # fmt: skip
        report["without"] = {"ignored": leave_out,
                             "cycles_per_minute": 60.0 / naive.duration,
                             "peak_voltage_V": naive.peak("voltage")}  # fmt: skip
    t = np.linspace(0.0, paper.duration, 20001)
    paper_speed = float(np.linalg.norm(paper.evaluate(t)[1], axis=1).max())
    speed = float(planned.s_dot.max())
    print(f"  peak platform speed {speed:.3g} m/s; the paper trajectory's {paper_speed:.3g} m/s")
    report |= {"peak_speed_m_s": speed, "paper_peak_speed_m_s": paper_speed}
    return report
