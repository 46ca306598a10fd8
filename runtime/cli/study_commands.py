"""``maryland sweep``, ``robustness``, ``tune``, ``sensitivity`` and ``workspace``: many
runs, a design's failure probability, one run's sensitivities, and the workspace map."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import DivergenceError, MarylandError
from ..fileio import atomic_write_bytes, writable_folder
from ..sim.analysis.gradients import COSTS
from ..sim.analysis.margins import DEFAULT_POINTS as DEFAULT_MARGIN_POINTS
from ..studies.designs import MAX_VARIANTS
from ..studies.gain_descent import DEFAULT_MAX_RUNS
from ..studies.sweep_store import CSV_ROWS
from ..studies.variants import DEFAULT_GROUP_SIZE
from ..studies.weight_search import (
    DEFAULT_CANDIDATES,
    DEFAULT_ROUNDS,
    DEFAULT_TUNE_VOLTAGE_LIMIT,
    holds_at_quarter_step,
)
from ..studies.workspace import DEFAULT_RESOLUTION
from .options import (
    add_robot_options,
    add_run_options,
    option_words,
    robot_params,
    run_spec,
    step,
)

#: What ``tune --method gradient`` descends on, the default first.
SEARCHES = ("gains", "weights")
#: The options each ``tune --method`` alone reads (``--search`` has its own message).
METHOD_OPTIONS = {"lhs": ("candidates", "rounds", "search_seed"), "gradient": ("max_runs",)}
#: Their defaults where the method's own are not given.
METHOD_DEFAULTS = {"candidates": DEFAULT_CANDIDATES, "rounds": DEFAULT_ROUNDS, "search_seed": 0,
                   "max_runs": DEFAULT_MAX_RUNS}  # fmt: skip
#: Failed tuning candidates listed by name (the rest are counted).
SHOWN_FAILURES = 5
#: Output folder of ``tune`` unless told otherwise (not a run's: it holds no run).
DEFAULT_TUNE_FOLDER = Path("tune-out")
#: The output folders of ``sensitivity`` and ``workspace`` unless told otherwise (their own,
#: not simulate's ./out, which a run's files fill).
DEFAULT_SENSITIVITY_FOLDER, DEFAULT_WORKSPACE_FOLDER = (
    Path("sensitivity-out"),
    Path("workspace-out"),
)
#: Output folder of a sweep, and of a robustness study, unless told otherwise.
DEFAULT_SWEEP_FOLDER, DEFAULT_ROBUSTNESS_FOLDER = Path("sweep-out"), Path("robustness-out")


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    sweep = commands.add_parser("sweep", help="parameter sweep / Monte Carlo from a TOML file")
    _add_study_options(sweep, DEFAULT_SWEEP_FOLDER)
    sweep.set_defaults(func=cmd_sweep)

    robust = commands.add_parser(
        "robustness",
        help="failure probability over a design of uncertain quantities (a sweep file with "
        "[[criterion]] tables)",
    )
    _add_study_options(robust, DEFAULT_ROBUSTNESS_FOLDER)
    robust.set_defaults(func=cmd_robustness)

    tune = commands.add_parser(
        "tune", help="tune the PID on the nonlinear loop: LQR weights, or gradient descent"
    )
    add_run_options(tune, defaults={"voltage_limit": DEFAULT_TUNE_VOLTAGE_LIMIT})
    tune.add_argument(
        "--candidates", type=int, default=None,
        help=f"lhs: runs per search round (default {DEFAULT_CANDIDATES})",
    )  # fmt: skip
    tune.add_argument(
        "--method", choices=("lhs", "gradient"), default="lhs",
        help="lhs: Latin-hypercube search of the LQR weights (default); gradient: L-BFGS-B "
        "on the gains with exact gradients through the run",
    )  # fmt: skip
    tune.add_argument(
        "--search", choices=SEARCHES, default=None,
        help=f"gradient: descend on the gains or on the LQR weights Q, R (default {SEARCHES[0]})",
    )  # fmt: skip
    tune.add_argument(
        "--max-runs", type=int, default=None,
        help=f"gradient: runs (each with its gradient) at most (default {DEFAULT_MAX_RUNS})",
    )  # fmt: skip
    tune.add_argument(
        "--rounds", type=int, default=None,
        help=f"lhs: search rounds (default {DEFAULT_ROUNDS})",
    )  # fmt: skip
    tune.add_argument(
        "--search-seed", type=int, default=None, help="lhs: the samples' seed (default 0)"
    )
    tune.add_argument(
        "--min-disk-margin", type=float, metavar="ALPHA",
        help="reject designs whose least disk margin along the trajectory (any loop broken "
        "at its voltage, the others closed) is below this, in (0, 2); 0.5: gains x 0.6-1.67 "
        "or +-28 deg",
    )  # fmt: skip
    tune.add_argument(
        "--min-delay-margin", type=float, metavar="S",
        help="reject designs whose least delay margin along the trajectory (one loop's, or "
        "all loops' at once) is below this many seconds",
    )  # fmt: skip
    tune.add_argument(
        "--max-chatter", type=float, metavar="V",
        help="reject designs whose largest RMS voltage change per controller sample is above "
        "this many volts (in the run's own sensing: give --encoder-counts, --noise-std)",
    )  # fmt: skip
    tune.add_argument(
        "--uncertainty", type=Path, metavar="FILE",
        help="a TOML file of [design] and [[factor]] tables (as a sweep file's, no [base]): "
        "the robots and runs the design must work on; each candidate is scored by its worst "
        "variant and its limits checked on every one",
    )  # fmt: skip
    tune.add_argument(
        "--points", type=int, default=DEFAULT_MARGIN_POINTS,
        help=f"poses along the trajectory the margins are taken at, evenly in time (default "
        f"{DEFAULT_MARGIN_POINTS})",
    )  # fmt: skip
    tune.add_argument(
        "--out", type=Path, default=DEFAULT_TUNE_FOLDER, metavar="DIR",
        help="folder for the comparison plot and the tuned design's margins.json (default "
        f"./{DEFAULT_TUNE_FOLDER})",
    )  # fmt: skip
    tune.set_defaults(func=cmd_tune)

    sensitivity = commands.add_parser(
        "sensitivity", help="exact d(cost)/d(each parameter and gain) of a run, scaled to 1 %%"
    )
    add_run_options(sensitivity)
    sensitivity.add_argument(
        "--cost", choices=COSTS, default="rms",
        help="rms: RMS joint error; max: max |joint error| (default rms)",
    )  # fmt: skip
    sensitivity.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_SENSITIVITY_FOLDER,
        metavar="DIR",
        help=f"folder for sensitivity.png (default ./{DEFAULT_SENSITIVITY_FOLDER})",
    )
    sensitivity.set_defaults(func=cmd_sensitivity)

    space = commands.add_parser("workspace", help="reachable workspace map coloured by 1/cond(J)")
    add_robot_options(space)
    space.add_argument(
        "--resolution", type=int, default=DEFAULT_RESOLUTION, metavar="N",
        help=f"grid lines per axis (default {DEFAULT_RESOLUTION})",
    )  # fmt: skip
    space.add_argument(
        "--trajectory", metavar="NAME|FILE",
        help="also draw this trajectory (preset name or TOML file)",
    )  # fmt: skip
    space.add_argument(
        "--out", type=Path, default=DEFAULT_WORKSPACE_FOLDER, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_WORKSPACE_FOLDER})",
    )  # fmt: skip
    space.set_defaults(func=cmd_workspace)


def _add_study_options(sweep: argparse.ArgumentParser, folder: Path) -> None:
    """A study file's options (``sweep``'s and ``robustness``'): where its rows go, how
    they are run."""
    sweep.add_argument("file", type=Path)
    sweep.add_argument("--out", type=Path, default=folder, help=f"default ./{folder}")
    sweep.add_argument(
        "--group-size", type=int, default=DEFAULT_GROUP_SIZE,
        help=f"variants per group: one executor call, one write (default {DEFAULT_GROUP_SIZE})",
    )  # fmt: skip
    sweep.add_argument(
        "--dt", type=step, default=None, metavar="S|auto",
        help="RK4 step, s, or auto, instead of the file's base.dt",
    )  # fmt: skip
    sweep.add_argument("--no-plots", action="store_true")
    written = sweep.add_mutually_exclusive_group()
    written.add_argument(
        "--csv", dest="csv", action="store_true", default=None,
        help=f"also write sweep.csv (default: for sweeps up to {CSV_ROWS:,} variants)",
    )  # fmt: skip
    written.add_argument("--no-csv", dest="csv", action="store_false", help="no sweep.csv")
    sweep.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="Dask scheduler (tcp://host:port); default: run here",
    )  # fmt: skip
    sweep.add_argument(
        "--max-variants", type=int, default=MAX_VARIANTS, metavar="N",
        help=f"refuse a design of more variants (default {MAX_VARIANTS:,}: more is often a typo)",
    )  # fmt: skip


def _run_study(spec, args: argparse.Namespace) -> Path:
    """Run (or resume) the sweep ``spec`` (`..studies.sweep.SweepSpec`) of a study command
    into ``args.out``, with its options; an interrupt says how to resume."""
    from ..studies.sweep import run_sweep

    writable_folder(args.out)
    if spec.step_choice is not None:
        print(f"maryland {args.command}: {spec.step_choice.summary()}", file=sys.stderr)
    try:
        return run_sweep(
            spec, args.out, group_size=args.group_size, progress=True, scheduler=args.scheduler,
            csv=args.csv,
        )  # fmt: skip
    except KeyboardInterrupt:
        print(
            f"maryland {args.command}: the finished variants are in {args.out}/parts; "
            "the same command resumes",
            file=sys.stderr,
        )
        raise


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run (or resume) a sweep file, then draw its summary."""
    from ..outputs.plots import SUMMARY_POINTS
    from ..studies.sweep import SweepSpec, check_scheduler
    from ..studies.sweep_store import sweep_overview

    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    spec = SweepSpec.from_toml(args.file, dt=args.dt, max_variants=args.max_variants)
    start = time.perf_counter()
    folder = _run_study(spec, args)
    elapsed = time.perf_counter() - start
    overview = sweep_overview(folder, SUMMARY_POINTS)
    if not args.no_plots:
        from ..outputs.plots import sweep_summary

        atomic_write_bytes(folder / "sweep_summary.png", sweep_summary(overview))
    csv_note = " and sweep.csv" if (folder / "sweep.csv").exists() else ""
    print(
        f"maryland sweep: {overview.rows} variants ({overview.failed} failed) -> {folder}/parts"
        f"{csv_note}; this run {elapsed:.2f} s with its writes"
    )
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    """Run (or resume) a robustness study, then report its failure probability."""
    from ..fileio import json_bytes
    from ..studies.robustness import RobustnessSpec, assess
    from ..studies.sweep import check_scheduler

    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    spec = RobustnessSpec.from_toml(args.file, dt=args.dt, max_variants=args.max_variants)
    folder = _run_study(spec.sweep, args)
    result = assess(folder, spec)
    atomic_write_bytes(folder / "robustness.json", json_bytes(result.record()))
    if not args.no_plots:
        from ..outputs.robustness_plots import failures_chart

        atomic_write_bytes(folder / "robustness.png", failures_chart(result))
    low, high = result.interval
    when = " or ".join(criterion.text() for criterion in spec.criteria)
    print(f"a variant fails where {when}, or where its run does not finish")
    print(
        f"failure probability {result.probability:.4g} ({result.failures} of {result.variants} "
        f"variants), 95 % Wilson interval [{low:.4g}, {high:.4g}]"
    )
    influence = ", ".join(f"{name} {score:.3f}" for name, score in result.influence)
    print(f"influence (|Spearman| with how badly a variant fails): {influence}")
    for row in result.worst[:5]:
        if row["fails"]:
            why = row["failed_by"]  # a run's failure, or the criteria it is past
            shown = ", ".join(why) if isinstance(why, list) else why
            print(f"  variant {row['variant']}: {shown}")
    print(f"maryland robustness: robustness.json -> {folder}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune the PID on the nonlinear loop (LQR weights or the gains), within the design
    limits given; compare with the start and report the tuned design's margins."""
    import dataclasses

    from ..fileio import json_bytes
    from ..outputs import plots
    from ..outputs.margin_plots import margins_chart
    from ..sim.analysis.margins import margins
    from ..sim.setup.settings import require_pid
    from ..sim.setup.trajectory import trajectory_label
    from ..sim.simulate import simulate
    from ..studies.tuning_constraints import TuningConstraints

    if args.search is not None and args.method != "gradient":
        raise MarylandError(
            f"--search {args.search} chooses what --method gradient descends on; the Latin "
            "hypercube (--method lhs) searches the LQR weights: add --method gradient, or "
            "leave out --search"
        )
    other = "gradient" if args.method == "lhs" else "lhs"
    for name in METHOD_OPTIONS[other]:
        if getattr(args, name) is not None:
            option = "--" + name.replace("_", "-")
            raise MarylandError(
                f"{option} {getattr(args, name)} is for --method {other}; --method "
                f"{args.method} does not read it: leave it out, or give --method {other}"
            )
    for name, default in METHOD_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    constraints = TuningConstraints(
        args.min_disk_margin, args.min_delay_margin, args.max_chatter, args.points
    )
    spec = run_spec(args)
    writable_folder(args.out)  # before the search, not after it
    run = spec.resolve()
    require_pid(run.settings.controller.gains, "tune")
    robot, settings, sampling = run.robot, run.settings, run.settings.controller.sampling
    if constraints.max_chatter_V is not None and not (
        sampling is not None and (sampling.encoder_counts or sampling.noise_std)
    ):
        print(
            f"warning: --max-chatter {constraints.max_chatter_V:g} with ideal sensors: the "
            "chatter of an encoder's steps and of noise is not in it (give --encoder-counts, "
            "--noise-std)",
            file=sys.stderr,
        )
    uncertainty = None
    if args.uncertainty is not None:
        from ..studies.uncertainty import Uncertainty

        uncertainty = Uncertainty.from_toml(args.uncertainty, robot, settings)
        names = ", ".join(uncertainty.design.names)
        print(f"maryland tune: the worst case over {len(uncertainty)} variants of {names} "
              f"({args.uncertainty})")  # fmt: skip
    search = _tune_by_weights if args.method == "lhs" else _tune_by_gradient
    gains = search(args, run, constraints, uncertainty)
    tuned = dataclasses.replace(
        settings, controller=dataclasses.replace(settings.controller, gains=gains)
    )
    runs = {}
    try:
        runs["start gains"] = simulate(robot, settings)
    except DivergenceError as failed:  # a real robot's sensing can break the paper's design
        print(f"  the starting gains diverge: {failed}")
    runs["tuned gains"] = simulate(robot, tuned)
    best = runs["tuned gains"].metrics
    chatter = max(best.rms_voltage_change_V)
    print(f"  PID gains K_i = {gains.K_i:.5g}, K_p = {gains.K_p:.5g}, K_d = {gains.K_d:.5g}")
    print(f"  max |V| of the best run {best.max_abs_voltage_V:.3g} V, chatter {chatter:.3g} V")
    if "start gains" in runs:
        start = runs["start gains"].metrics
        print(
            f"  worst-limb RMS error {best.worst_rms_error_rad:.4g} rad vs "
            f"{start.worst_rms_error_rad:.4g} rad with the starting gains: "
            f"{start.worst_rms_error_rad / best.worst_rms_error_rad:.2f}x better"
        )
    finer = simulate(robot, dataclasses.replace(tuned, dt=settings.dt / 4)).metrics
    holds = holds_at_quarter_step(best.worst_rms_error_rad, finer.worst_rms_error_rad)
    check = "holds" if holds else "does NOT hold (stiff gains: use a smaller step)"
    print(f"  at a quarter of the step the best gives {finer.worst_rms_error_rad:.4g} rad: {check}")
    report = margins(robot, tuned, points=args.points)
    nominal = "" if uncertainty is None else ", the nominal robot: margins.json"
    least = report.minimum()
    delay = min(min(loop.delay_margin_s for loop in pose.loops) for pose in report.poses)
    common = min(pose.common_delay_margin_s for pose in report.poses)
    print(
        f"  margins along the trajectory ({args.points} poses{nominal}): least disk margin "
        f"{least['disk_margin']:.3g} (loop {least['loop']} at t = {least['t']:.3g} s), "
        f"least delay margin {delay * 1e3:.3g} ms (all loops at once {common * 1e3:.3g} ms), "
        f"least all-loop disk margin {min(p.simultaneous_disk_margin for p in report.poses):.3g}"
    )
    print(f"  run it: {_simulate_command(args, spec, gains)}")
    written = {
        "tune_comparison.png": plots.compare_errors(runs),
        "margins.json": json_bytes(report.record()),
    }
    if len(report.poses) > 1:
        written["margins.png"] = margins_chart(report, trajectory_label(settings.trajectory.name))
    for name, content in written.items():
        atomic_write_bytes(args.out / name, content)
    print(f"  wrote {', '.join(str(args.out / name) for name in written)}")
    return 0


def _print_rejected(rejected: list[tuple[str, str]]) -> None:
    """The candidates that ran but missed a limit: (what, which limits), the first few."""
    for what, why in rejected[:SHOWN_FAILURES]:
        print(f"  rejected: {what}: {why}")
    if len(rejected) > SHOWN_FAILURES:
        print(f"  ... and {len(rejected) - SHOWN_FAILURES} more rejected")


def _tune_by_weights(args: argparse.Namespace, run, constraints, uncertainty):
    """The Latin-hypercube search of the LQR weights; prints its part, returns the gains."""
    from ..studies.weight_search import DEFAULT_BOUNDS, search_weights

    result = search_weights(
        run.robot.params, run.settings, candidates=args.candidates, rounds=args.rounds,
        seed=args.search_seed, constraints=constraints, uncertainty=uncertainty,
    )  # fmt: skip
    q = ", ".join(f"{v:.4g}" for v in np.diag(result.best.Q))
    runs = f"{result.evaluated} runs"
    if uncertainty is not None:
        runs = f"{result.evaluated} candidates x {len(uncertainty)} variants"
    print(
        f"maryland tune: {runs} ({result.failed} failed), "
        f"voltage limit {run.settings.controller.voltage_limit:g} V, LQR weights by Latin "
        f"hypercube; limits: {constraints.describe()}"
    )
    for failure in result.failures[:SHOWN_FAILURES]:
        weights = ", ".join(f"{v:.3g}" for v in failure.Q)
        print(f"  failed: Q = diag({weights}), R = {failure.R:.3g}: {failure.reason}")
    if result.failed > SHOWN_FAILURES:
        print(f"  ... and {result.failed - SHOWN_FAILURES} more failed")
    if constraints.active:
        print(f"  {len(result.rejected)} tracked better than the best but missed a limit")
    _print_rejected([
        (f"Q = diag({', '.join(f'{v:.3g}' for v in c.Q)}), R = {c.R:.3g}", c.reason)
        for c in result.rejected
    ])  # fmt: skip
    print(f"  best Q = diag({q}), R = {result.best.R:.4g}")
    if uncertainty is not None:
        print(f"  its worst variant's worst-limb RMS error {result.best_rms:.4g} rad")
    _print_check(result.best_check, uncertainty)
    logs = np.log10([*np.diag(result.best.Q), result.best.R])
    _print_at_bounds(("Q1", "Q2", "Q3", "R"), logs, DEFAULT_BOUNDS)
    return result.best.gains


def _print_check(check, uncertainty) -> None:
    """The best design's measures against the limits (`DesignCheck`), if any were given."""
    from ..studies.tuning_constraints import disk_margin_text

    if check is None:
        return
    measures = [f"chatter {check.chatter_V:.3g} V"]
    if check.disk_margin is not None:
        measures.insert(0, f"disk margin {disk_margin_text(check.disk_margin)}")
    if check.delay_margin_s is not None:
        measures.insert(1, f"delay margin {check.delay_margin_s * 1e3:.3g} ms")
    where = "" if uncertainty is None else f" (the least over its {len(uncertainty)} variants)"
    print(f"  the best against the limits{where}: {', '.join(measures)}")


def _print_at_bounds(names, logs, bounds) -> None:
    """Name the values (log10) that sit at their search box's edge (`at_box_edge`)."""
    from ..studies.weight_search import AT_BOUND_DECADES, at_box_edge

    at = at_box_edge(names, logs, bounds)
    if at:
        print(
            f"  {', '.join(at)} at the search box's edge (within {AT_BOUND_DECADES:g} decades): "
            "stiffer still would track better here; a margin or chatter limit, the voltage "
            "limit and the step decide how far to go"
        )


def _tune_by_gradient(args: argparse.Namespace, run, constraints, uncertainty):
    """L-BFGS-B on the gains with exact gradients; prints its part, returns the gains."""
    from ..studies.gain_descent import GAIN_LOG10_BOUNDS, descend_gains, descend_weights
    from ..studies.weight_search import DEFAULT_BOUNDS

    on_gains = (args.search or SEARCHES[0]) == "gains"
    descend = descend_gains if on_gains else descend_weights
    result = descend(
        run.robot, run.settings, max_runs=args.max_runs, constraints=constraints,
        uncertainty=uncertainty,
    )  # fmt: skip
    verdict = "converged" if result.converged else "did NOT converge (the best point is kept)"
    what = "the gains" if on_gains else "the LQR weights"
    print(
        f"maryland tune: {result.runs} runs ({result.diverged} diverged, {result.beyond_step} "
        f"refused: the step beyond RK4's limit for their gains), voltage limit "
        f"{run.settings.controller.voltage_limit:g} V, {what} by L-BFGS-B with exact "
        f"gradients, {result.wall_time:.1f} s; limits: {constraints.describe()}"
    )
    print(f"  optimiser {verdict}: {result.message}")
    _print_rejected([
        (f"K = ({g.K_i:.4g}, {g.K_p:.4g}, {g.K_d:.4g})", why) for g, why in result.rejected
    ])  # fmt: skip
    worst = "" if uncertainty is None else ", the worst variant's"
    print(
        f"  RMS joint error (all limbs{worst}) {result.best_cost:.4g} rad from "
        f"{result.start_cost:.4g} rad with the starting gains"
    )
    _print_check(result.best_check, uncertainty)
    if result.best_weights is not None:
        Q1, Q2, Q3, R = result.best_weights
        print(f"  best Q = diag({Q1:.4g}, {Q2:.4g}, {Q3:.4g}), R = {R:.4g}")
        _print_at_bounds(("Q1", "Q2", "Q3", "R"), np.log10(result.best_weights), DEFAULT_BOUNDS)
        return result.best
    _print_at_bounds(("K_i", "K_p", "K_d"), np.log10(result.best.as_array()),
                     [GAIN_LOG10_BOUNDS] * 3)  # fmt: skip
    return result.best


def _simulate_command(args: argparse.Namespace, spec, gains) -> str:
    """The ``maryland simulate`` line that reruns the tuned controller on the same case: the
    run's options as given (and tune's own defaults), the tuned gains instead of a design."""
    values = {**args.run_defaults, **spec.given()}
    for design in ("gains", "Q", "R", "c_d"):
        values.pop(design, None)
    values["gains"] = tuple(float(f"{k:.10g}") for k in gains.as_array())
    return shlex.join(["maryland", "simulate", *option_words(values)])


def cmd_sensitivity(args: argparse.Namespace) -> int:
    """Print and plot how much a 1 % change of each parameter and gain moves the cost."""
    from ..outputs.plots import sensitivity_chart
    from ..studies.sensitivity import RELATIVE_CHANGE, parameter_sensitivity

    spec = run_spec(args)
    writable_folder(args.out)
    run = spec.resolve()
    robot, settings = run.robot, run.settings
    start = time.perf_counter()
    value, rows = parameter_sensitivity(robot, settings, args.cost)
    elapsed = time.perf_counter() - start
    print(
        f"maryland sensitivity: {robot.params.name}, {settings.trajectory.name} trajectory; "
        f"{args.cost} joint error {value:.5g} rad (exact reverse-mode gradient, "
        f"{elapsed:.1f} s)"
    )
    moves = f"+{RELATIVE_CHANGE:.0%} moves the cost by"
    width = max(6, *(len(row.name) for row in rows))  # a friction entry's name is longer
    print(f"  {'':{width}}{'value':>12}  {'unit':<10}{'d cost / d value':>18}  {moves:>26}")
    for row in rows:
        effect = (
            f"{row.effect:+.3e} rad ({row.effect / value:+.2%})"
            if row.effect is not None
            else "- (value 0)"
        )
        print(
            f"  {row.name:<{width}}{row.value:>12.5g}  {row.unit:<10}{row.derivative:>18.4e}  "
            f"{effect:>26}"
        )
    path = args.out / "sensitivity.png"
    atomic_write_bytes(path, sensitivity_chart(rows, value, f"{args.cost} joint error"))
    print(f"  wrote {path}")
    return 0


def cmd_workspace(args: argparse.Namespace) -> int:
    """Map the reachable workspace and, optionally, check a trajectory against it."""
    from ..model.robot import Robot
    from ..outputs.workspace_plots import render_workspace
    from ..sim.setup.trajectory import load_trajectory
    from ..studies.workspace import check_trajectory, compute_workspace

    writable_folder(args.out)
    robot = Robot(robot_params(args))
    trajectory = load_trajectory(args.trajectory) if args.trajectory else None
    workspace = compute_workspace(robot, resolution=args.resolution)
    path = check_trajectory(robot, trajectory) if trajectory is not None else None
    files = {"workspace.npz": workspace.to_npz()}
    files.update(render_workspace(workspace, robot.params.name, path))
    for name, data in files.items():
        atomic_write_bytes(args.out / name, data)
    conditioning = workspace.conditioning[workspace.reachable]
    print(f"maryland workspace: {robot.params.name}, {args.resolution}^3 grid above the base")
    print(
        f"  reachable volume {workspace.volume:.4g} m^3 = {workspace.volume * 1e3:.4g} L "
        f"({workspace.reachable.sum()} grid points)"
    )
    if conditioning.size:
        print(f"  1/cond(J) from {conditioning.min():.3g} to {conditioning.max():.3g}")
    if trajectory is not None and path is not None:
        outside = int((~path.inside).sum())
        if outside:
            first = path.first_outside
            point = ", ".join(f"{v:.4g}" for v in path.p[~path.inside][0])
            print(
                f"  trajectory {trajectory.name}: {outside} of {path.inside.size} samples OUTSIDE "
                f"the workspace, first at t = {first:.4g} s, p = ({point}) m (red in the plots)"
            )
        else:
            print(f"  trajectory {trajectory.name}: inside the workspace at every sample")
    print(f"  wrote {len(files)} files to {args.out}/: " + ", ".join(files))
    return 0
