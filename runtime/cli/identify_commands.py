"""``maryland identify``: fit the robot's parameters to logged runs."""

from __future__ import annotations

import argparse
import math
import shlex
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..fileio import atomic_write_bytes, json_bytes, writable_file, writable_folder
from ..loop.settings import PAPER_MOTOR_CONSTANT
from ..studies.weight_search import DEFAULT_TUNE_VOLTAGE_LIMIT
from .options import RUN_OPTIONS, add_robot_options, add_run_options, robot_params, run_spec

if TYPE_CHECKING:
    from ..studies.identification import Identification

#: Output folder of ``identify`` unless told otherwise; the trajectory file of ``excite``.
DEFAULT_IDENTIFY_FOLDER, DEFAULT_EXCITATION_FILE = Path("identify-out"), Path("excitation.toml")
#: The fit's record in ``identify``'s folder: its estimates, residuals and information,
#: and ``status`` ("ok", or "failed" with the ``failure``: then no identified.toml).
RECORD = "identification.json"
#: ``excite``'s run options: the run's but its duration (``--duration`` is the excitation's).
EXCITE_OPTIONS = tuple(name for name in RUN_OPTIONS if name != "duration")
#: ``excite``'s default supply, V: ``tune``'s (an excitation must not saturate it).
EXCITE_VOLTAGE_LIMIT = DEFAULT_TUNE_VOLTAGE_LIMIT


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    from ..studies.identification import ESTIMABLE, SEGMENT_ROWS

    identify = commands.add_parser(
        "identify", help="fit masses, inertia, friction and K_m to logged runs (CSV)"
    )
    identify.add_argument(
        "logs", nargs="+", type=Path, metavar="LOG",
        help="CSV with a header: t, voltage_1..3 (or tau_1..3), theta1_1..3 (or "
        "theta1_measured_1..3, preferred; or the encoders' reading_1..3, theta1 less the "
        "start robot's zeros); the names of simulate's results.csv",
    )  # fmt: skip
    add_robot_options(identify)
    identify.add_argument(
        "--estimate", nargs="+", required=True, metavar="NAME",
        help=f"what to fit, of {', '.join(ESTIMABLE)} (a friction entry without a joint "
        "number is the three joints' value)",
    )  # fmt: skip
    identify.add_argument(
        "--K-m", dest="K_m", type=float, default=None, metavar="K_M",
        help=f"motor constant of the logged run, N m/V (default {PAPER_MOTOR_CONSTANT:g}; the "
        "start, if K_m is estimated; not for a torque log)",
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

    from ..studies.excitation import DEFAULT_CANDIDATES, DEFAULT_DURATION, DEFAULT_SPEED_LIMIT

    excite = commands.add_parser(
        "excite", help="an excitation trajectory: the most information about named parameters"
    )
    add_run_options(excite, EXCITE_OPTIONS, {"voltage_limit": EXCITE_VOLTAGE_LIMIT})
    excite.add_argument(
        "--names", nargs="+", required=True, metavar="NAME",
        help=f"the parameters to excite, of {', '.join(ESTIMABLE)}",
    )  # fmt: skip
    excite.add_argument(
        "--duration", type=float, default=DEFAULT_DURATION, metavar="S",
        help=f"the excitation's length, s (default {DEFAULT_DURATION:g})",
    )  # fmt: skip
    excite.add_argument(
        "--speed-limit", type=float, default=DEFAULT_SPEED_LIMIT, metavar="M_S",
        help=f"the platform's peak speed, m/s (default {DEFAULT_SPEED_LIMIT:g})",
    )  # fmt: skip
    excite.add_argument(
        "--candidates", type=int, default=DEFAULT_CANDIDATES, metavar="N",
        help=f"random candidates tried (default {DEFAULT_CANDIDATES})",
    )  # fmt: skip
    excite.add_argument(
        "--search-seed", type=int, default=0, metavar="SEED",
        help="seed of the candidates (default 0)",
    )  # fmt: skip
    excite.add_argument(
        "--out", type=Path, default=DEFAULT_EXCITATION_FILE, metavar="FILE",
        help=f"the trajectory file written (default {DEFAULT_EXCITATION_FILE})",
    )  # fmt: skip
    excite.set_defaults(func=cmd_excite)


def cmd_identify(args: argparse.Namespace) -> int:
    """Read the logs, fit, print the estimates and write the results."""
    from ..errors import FitFailedError, ParameterError
    from ..outputs.identification_plots import identification_chart
    from ..studies.identification import (
        Identification,
        check_holdout,
        check_names,
        identify,
        load_fit_functions,
    )
    from ..studies.run_log import parse_columns, read_log

    if args.K_m is not None and not (args.K_m > 0 and math.isfinite(args.K_m)):
        raise ParameterError(f"--K-m {args.K_m!r}: the motor constant must be > 0 and finite")
    if not args.torque_limit > 0:
        raise ParameterError(f"--torque-limit {args.torque_limit!r}: it must be > 0 N m")
    columns = parse_columns(args.columns)
    params = robot_params(args)
    check_names(args.estimate, params, args.input)  # before the logs are read
    check_holdout(args.holdout)
    writable_folder(args.out)
    logs = [read_log(path, columns, args.input, params.zero_offset) for path in args.logs]
    rows = sum(len(log) for log in logs)
    kind = logs[0].input_kind
    if kind == "tau" and args.K_m is not None:
        raise ParameterError(
            f"--K-m {args.K_m:g}: the logs give the torques, which drive the plant without a "
            "motor constant; leave --K-m out"
        )
    K_m = PAPER_MOTOR_CONSTANT if args.K_m is None else args.K_m
    zeros = " plus the start's encoder zeros" if logs[0].angle_columns[0] == "reading_1" else ""
    print(f"maryland identify: {len(logs)} log(s), {rows} rows, inputs {kind}_1..3, angles from "
          f"{', '.join(logs[0].angle_columns)}{zeros}; start {params.name}; estimating "
          f"{', '.join(args.estimate)}")  # fmt: skip
    for log in logs:
        if log.ignored:
            print(f"  {log.source}: ignored columns {', '.join(log.ignored)}")
    print("  the fit's compiled model: loading (its first use on a machine compiles it, "
          "some seconds)", end="", flush=True)  # fmt: skip
    loading = time.perf_counter()
    load_fit_functions()
    print(f": {time.perf_counter() - loading:.1f} s")
    start = time.perf_counter()

    def progress(iteration: int, rms: float, part: str) -> None:
        fitted = f" ({part})" if part else ""
        print(f"  iteration {iteration}{fitted}: RMS residual {rms:.6g} rad", flush=True)

    try:
        result = identify(logs, params, args.estimate, K_m, args.torque_limit,
                          args.holdout, progress)  # fmt: skip
    except FitFailedError as exc:  # the last point, for diagnosis: no robot recommended
        if isinstance(exc.result, Identification):
            _print_fit(exc.result, args.estimate, time.perf_counter() - start)
            record = {"status": "failed", "failure": str(exc), **exc.result.record()}
            atomic_write_bytes(args.out / RECORD, json_bytes(record))
            print(f"  wrote {args.out / RECORD} (the fit's last point, for diagnosis; "
                  "no identified.toml: it is no robot to run)")  # fmt: skip
        raise
    _print_fit(result, args.estimate, time.perf_counter() - start)
    motor = [] if kind == "tau" else ["--K-m", f"{result.K_m:.10g}"]  # torques: K_m unused
    note = f"# the motor constant is a run setting: simulate {' '.join(motor)}\n" if motor else ""
    toml = f"# identified by: {args.command_line}\n" + note + result.params.to_toml()
    written = {
        "identified.toml": toml.encode(),
        RECORD: json_bytes({"status": "ok", **result.record()}),
        "identification.png": identification_chart(result),
    }
    for name, content in written.items():
        atomic_write_bytes(args.out / name, content)
    print(f"  wrote {', '.join(str(args.out / name) for name in written)}")
    rerun = ["maryland", "simulate", "--params", str(args.out / "identified.toml"), *motor]
    print(f"  run it: {shlex.join(rerun)} (and the logged run's other options)")
    return 0


def _print_fit(result: Identification, names: list[str], elapsed: float) -> None:
    """The fit's verdict, residuals, information and each name's estimate."""
    from ..studies.identification import SEGMENT_ROWS, UNITS

    verdict = "converged" if result.converged else "did NOT converge"
    held = "" if math.isnan(result.rms_holdout_rad) else (
        f", held out {result.rms_holdout_rad:.4g} rad")  # fmt: skip
    print(
        f"  {verdict} in {result.iterations} iterations, {elapsed:.1f} s (segments of "
        f"{SEGMENT_ROWS} rows, each from a fitted state): RMS residual {result.rms_fit_rad:.4g} "
        f"rad{held} (the logs' measurement floor {result.measurement_floor_rad:.4g} rad"
        f"{_whiteness_text(result.whiteness)}); Fisher information rank {result.fisher_rank} of "
        f"{len(names)}, "
        f"condition {result.fisher_condition:.3g}"
    )
    width = max(12, *(len(name) + 1 for name in result.estimates))  # stribeck_velocity_2
    print(f"  {'name':<{width}}{'start':>12}{'estimate':>13}{'std error':>11}  "
          f"{'95 % interval':<26}unit")  # fmt: skip
    for name, e in result.estimates.items():
        interval = f"[{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]"
        print(f"  {name:<{width}}{e.start:12.6g}{e.value:13.6g}{e.standard_error:11.2g}  "
              f"{interval:<26}{UNITS[name]}")  # fmt: skip
    print("  (the errors and intervals assume the held values exact and the model right: a "
          "wrong held value or a missing effect is not in them)")  # fmt: skip


def _whiteness_text(whiteness) -> str:
    """The residuals' whiteness as the summary line says it (`Whiteness`)."""
    from ..studies.identification import WHITENESS_LAGS

    if whiteness is None:
        return ""
    return (f"; the residuals' autocorrelation up to {whiteness.largest:.3f} over "
            f"{WHITENESS_LAGS} rows, Ljung-Box p = {whiteness.p_value:.2g}")  # fmt: skip


def cmd_excite(args: argparse.Namespace) -> int:
    """Search the candidates, print the information against the reference's, write the
    trajectory file."""
    from ..studies.excitation import excite
    from ..studies.identification import check_names

    spec = run_spec(args, EXCITE_OPTIONS)
    writable_file(args.out, example=DEFAULT_EXCITATION_FILE)  # before the search, not after
    run = spec.resolve()
    check_names(args.names, run.robot.params, "voltage", "--names")
    start = time.perf_counter()
    result = excite(run.robot, run.settings, args.names, args.duration, args.speed_limit,
                    args.candidates, args.search_seed)  # fmt: skip
    reference = f"{run.settings.trajectory.name} trajectory"
    print(
        f"maryland excite: {result.candidates} candidates of {args.duration:g} s "
        f"({result.dropped} dropped: off the box or over the speed, unreachable, saturating "
        "or diverging), speed limit "
        f"{args.speed_limit:g} m/s, voltage limit {run.settings.controller.voltage_limit:g} V; "
        f"{time.perf_counter() - start:.1f} s"
    )
    names = ", ".join(args.names)
    for label, info in (("excitation", result.information), (reference, result.reference)):
        print(f"  {label:<24} Fisher information of {names}: condition {info.condition:.4g}, "
              f"rank {info.rank}, log det (relative) {info.log_det:.4g}")  # fmt: skip
    if len(args.names) == 1:  # a condition number of 1 whatever the run: the information
        gain = result.information.log_det - result.reference.log_det
        if gain > 0:
            print(f"  the excitation's information about {names} is {math.exp(gain):.3g}x the "
                  f"reference's (its standard error {math.exp(-gain / 2):.3g}x)")  # fmt: skip
        else:
            print(f"  no candidate tells more about {names} than the reference: try "
                  "--candidates more, a longer --duration, or a higher --speed-limit")  # fmt: skip
    else:
        ratio = result.reference.condition / result.information.condition
        if math.isfinite(ratio) and ratio > 1:
            print(f"  the excitation's condition number is {ratio:.3g}x lower than the "
                  "reference's")  # fmt: skip
        else:  # every candidate was worse conditioned (or neither separates the names)
            print("  no candidate is better conditioned than the reference: try --candidates "
                  "more, a longer --duration, or a higher --speed-limit")  # fmt: skip
    atomic_write_bytes(args.out, result.toml().encode())
    print(f"  wrote {args.out}: maryland simulate --trajectory {shlex.quote(str(args.out))} "
          "(and these run options), then maryland identify its results.csv")  # fmt: skip
    return 0
