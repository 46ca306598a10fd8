"""``maryland identify``: fit the robot's parameters to logged runs."""

from __future__ import annotations

import argparse
import math
import shlex
import time
from pathlib import Path

from ..fileio import atomic_write_bytes, json_bytes, writable_folder
from ..sim.settings import PAPER_MOTOR_CONSTANT
from .options import add_robot_options, robot_params

#: Output folder of ``identify`` unless told otherwise.
DEFAULT_IDENTIFY_FOLDER = Path("identify-out")


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    from ..studies.identification import ESTIMABLE, SEGMENT_ROWS

    identify = commands.add_parser(
        "identify", help="fit masses, inertia, friction and K_m to logged runs (CSV)"
    )
    identify.add_argument(
        "logs", nargs="+", type=Path, metavar="LOG",
        help="CSV with a header: t, voltage_1..3 (or tau_1..3), theta1_1..3 (or "
        "theta1_measured_1..3, preferred); the names of simulate's results.csv",
    )  # fmt: skip
    add_robot_options(identify)
    identify.add_argument(
        "--estimate", nargs="+", required=True, metavar="NAME",
        help=f"what to fit, of {', '.join(ESTIMABLE)} (a friction entry without a joint "
        "number is the three joints' value)",
    )  # fmt: skip
    identify.add_argument(
        "--K-m", dest="K_m", type=float, default=PAPER_MOTOR_CONSTANT, metavar="K_M",
        help=f"motor constant of the logged run, N m/V (default {PAPER_MOTOR_CONSTANT:g}; the "
        "start, if K_m is estimated)",
    )  # fmt: skip
    identify.add_argument(
        "--torque-limit", type=float, default=math.inf, metavar="N_M",
        help="the driver's torque limit of the logged run, N m (default none)",
    )  # fmt: skip
    identify.add_argument(
        "--input", choices=("voltage", "tau"), default=None,
        help="what drove the plant, where a log has both (default voltage)",
    )  # fmt: skip
    identify.add_argument(
        "--columns", default="", metavar="NAME=COLUMN,...",
        help="the log's own names for the columns, e.g. voltage_1=u1,theta1_1=enc1",
    )  # fmt: skip
    identify.add_argument(
        "--holdout", type=float, default=0.0, metavar="FRACTION",
        help="the last fraction of each log's rows kept out of the fit and scored after it "
        "(default 0)",
    )  # fmt: skip
    identify.add_argument(
        "--out", type=Path, default=DEFAULT_IDENTIFY_FOLDER, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_IDENTIFY_FOLDER}): identified.toml, "
        f"identification.json, identification.png; segments of {SEGMENT_ROWS} rows",
    )  # fmt: skip
    identify.set_defaults(func=cmd_identify)


def cmd_identify(args: argparse.Namespace) -> int:
    """Read the logs, fit, print the estimates and write the results."""
    from ..errors import ParameterError
    from ..outputs.identification_plots import identification_chart
    from ..studies.identification import SEGMENT_ROWS, UNITS, identify
    from ..studies.run_log import parse_columns, read_log

    if not (args.K_m > 0 and math.isfinite(args.K_m)):
        raise ParameterError(f"--K-m {args.K_m!r}: the motor constant must be > 0 and finite")
    if not args.torque_limit > 0:
        raise ParameterError(f"--torque-limit {args.torque_limit!r}: it must be > 0 N m")
    columns = parse_columns(args.columns)
    params = robot_params(args)
    writable_folder(args.out)
    logs = [read_log(path, columns, args.input) for path in args.logs]
    rows = sum(len(log) for log in logs)
    kind = logs[0].input_kind
    print(f"maryland identify: {len(logs)} log(s), {rows} rows, inputs {kind}_1..3, angles from "
          f"{', '.join(logs[0].angle_columns)}; start {params.name}; estimating "
          f"{', '.join(args.estimate)}")  # fmt: skip
    for log in logs:
        if log.ignored:
            print(f"  {log.source}: ignored columns {', '.join(log.ignored)}")
    start = time.perf_counter()

    def progress(iteration: int, rms: float) -> None:
        print(f"  iteration {iteration}: RMS residual {rms:.4g} rad", flush=True)

    result = identify(logs, params, args.estimate, args.K_m, args.torque_limit, args.holdout,
                      progress)  # fmt: skip
    elapsed = time.perf_counter() - start
    verdict = "converged" if result.converged else "did NOT converge (the last point is kept)"
    held = "" if math.isnan(result.rms_holdout_rad) else (
        f", held out {result.rms_holdout_rad:.4g} rad")  # fmt: skip
    print(
        f"  {verdict} in {result.iterations} iterations, {elapsed:.1f} s (segments of "
        f"{SEGMENT_ROWS} rows, each from a fitted state): RMS residual {result.rms_fit_rad:.4g} "
        f"rad{held}; Fisher information rank {result.fisher_rank} of {len(args.estimate)}, "
        f"condition {result.fisher_condition:.3g}"
    )
    print(
        f"  {'name':<12}{'start':>12}{'estimate':>13}{'std error':>11}  {'95 % interval':<26}unit"
    )
    for name, e in result.estimates.items():
        interval = f"[{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]"
        print(f"  {name:<12}{e.start:12.6g}{e.value:13.6g}{e.standard_error:11.2g}  "
              f"{interval:<26}{UNITS[name]}")  # fmt: skip
    toml = (
        f"# identified by: {args.command_line}\n"
        f"# the motor constant is a run setting: simulate --K-m {result.K_m:.10g}\n"
        + result.params.to_toml()
    )
    written = {
        "identified.toml": toml.encode(),
        "identification.json": json_bytes(result.record()),
        "identification.png": identification_chart(result),
    }
    for name, content in written.items():
        atomic_write_bytes(args.out / name, content)
    print(f"  wrote {', '.join(str(args.out / name) for name in written)}")
    rerun = ["maryland", "simulate", "--params", str(args.out / "identified.toml"),
             "--K-m", f"{result.K_m:.10g}"]  # fmt: skip
    print(f"  run it: {shlex.join(rerun)} (and the logged run's other options)")
    return 0
