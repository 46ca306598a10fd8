"""``maryland gains``, ``simulate``, ``margins`` and ``animate``: one closed loop, its run,
its stability margins and its pictures."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import MarylandError
from ..fileio import writable_file, writable_folder
from ..model.params import Params
from ..outputs.animation import DEFAULT_FPS, DEFAULT_SPEED
from ..sim.analysis.margins import DEFAULT_POINTS as DEFAULT_MARGIN_POINTS
from .options import DESIGN_OPTIONS, add_robot_options, add_run_options, robot_params, run_spec

#: Output folder of a run unless told otherwise.
DEFAULT_RUN_FOLDER = Path("out")
#: ``maryland margins``: its folder and its poses along a trajectory unless told otherwise.
DEFAULT_MARGINS_FOLDER = Path("margins")


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    gains_parser = commands.add_parser(
        "gains", help="the paper's single-link model and LQR-tuned PID gains"
    )
    add_run_options(gains_parser, DESIGN_OPTIONS)
    gains_parser.set_defaults(func=cmd_gains)

    sim = commands.add_parser("simulate", help="closed-loop tracking run (the main job)")
    add_run_options(sim)
    sim.add_argument(
        "--out", type=Path, default=DEFAULT_RUN_FOLDER,
        help=f"output folder (default ./{DEFAULT_RUN_FOLDER})",
    )  # fmt: skip
    sim.add_argument(
        "--no-csv", action="store_true",
        help="skip results.csv (results.npz holds the same columns; a long run's CSV is large)",
    )  # fmt: skip
    sim.add_argument(
        "--force", action="store_true",
        help="replace files in --out changed by hand since its run wrote them (else refused)",
    )  # fmt: skip
    plotting = sim.add_mutually_exclusive_group()
    plotting.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    plotting.add_argument(
        "--report",
        action="store_true",
        help="also write report.html (metrics, settings, parameters, plots)",
    )
    sim.set_defaults(func=cmd_simulate)

    margins_parser = commands.add_parser(
        "margins", help="stability margins of the loop at a pose or along the trajectory"
    )
    add_run_options(margins_parser)
    margins_parser.add_argument(
        "--pose", nargs=3, type=float, metavar=("X", "Y", "Z"), default=None,
        help="one pose (m), instead of poses along the trajectory",
    )  # fmt: skip
    margins_parser.add_argument(
        "--points", type=int, default=None,
        help=f"poses along the trajectory, evenly in time (default {DEFAULT_MARGIN_POINTS}; "
        "not with --pose)",
    )  # fmt: skip
    margins_parser.add_argument(
        "--out", type=Path, default=DEFAULT_MARGINS_FOLDER,
        help=f"output folder: margins.json, margins.png (default ./{DEFAULT_MARGINS_FOLDER})",
    )  # fmt: skip
    margins_parser.set_defaults(func=cmd_margins)

    animate_parser = commands.add_parser("animate", help="render a simulate run as a 3D GIF or MP4")
    animate_parser.add_argument(
        "results", type=Path, nargs="?", default=DEFAULT_RUN_FOLDER, metavar="DIR",
        help=f"folder written by `maryland simulate` (default ./{DEFAULT_RUN_FOLDER})",
    )  # fmt: skip
    add_robot_options(animate_parser)
    animate_parser.add_argument(
        "--out", type=Path, default=None, metavar="FILE",
        help="animation, .gif or .mp4 (default DIR/animation.gif)",
    )  # fmt: skip
    animate_parser.add_argument(
        "--fps", type=int, default=DEFAULT_FPS, help=f"frames per second (default {DEFAULT_FPS})"
    )
    animate_parser.add_argument(
        "--speed", type=float, default=DEFAULT_SPEED,
        help=f"simulated seconds per second of video (default {DEFAULT_SPEED:g})",
    )  # fmt: skip
    animate_parser.set_defaults(func=cmd_animate)


def cmd_gains(args: argparse.Namespace) -> int:
    """Print the single-link model and its LQR-tuned PID gains."""
    spec = run_spec(args, DESIGN_OPTIONS)
    params = spec.load_params()
    tuning = spec.single_link_tuning(params)
    m = tuning.model
    print(f"single-link model of {params.name!r} (derive/CONVENTIONS.md section 5):")
    print(f"  alpha   = {m.alpha:.6g} kg m^2")
    print(f"  beta    = {m.beta:.6g} N m")
    print(f"  omega_n = {m.omega_n:.6g} rad/s")
    print(f"  zeta    = {m.zeta:.6g}")
    print(f"  K       = {m.gain:.6g} rad/(V s^2)   (K_m = {m.motor_constant:g} N m/V)")
    print(f"LQR, Q = diag({', '.join(f'{q:g}' for q in np.diag(tuning.Q))}), R = {tuning.R:g}:")
    g = tuning.gains
    print(
        f"  K_i = {g.K_i + 0.0:.5g} V/(rad s), K_p = {g.K_p + 0.0:.5g} V/rad, "
        f"K_d = {g.K_d + 0.0:.5g} V s/rad"
    )
    poles = ", ".join(
        f"{p.real + 0.0:.5g}{p.imag + 0.0:+.5g}j" if abs(p.imag) > 0 else f"{p.real + 0.0:.5g}"
        for p in tuning.poles
    )  # + 0.0: no "-0"
    print(f"  closed-loop poles: {poles} (1/s)")
    slowest = max(p.real for p in tuning.poles)
    if slowest > -1e-9 * max(abs(p) for p in tuning.poles):
        print(
            f"warning: a closed-loop pole at Re = {slowest + 0.0:.3g} 1/s is not in the left "
            "half-plane: these weights leave the joint unstabilised (Q must weigh the error: "
            "give Q1, Q2, Q3 > 0)",
            file=sys.stderr,
        )
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run the closed loop of the options, write the run's folder and print a summary."""
    from ..outputs.run_folder import RunFolder, run_file_names, write_results
    from ..outputs.summary import run_summary
    from ..sim.simulate import simulate

    spec = run_spec(args)  # every option checked here, before any work
    choices = {"csv": not args.no_csv, "plots": not args.no_plots, "report": args.report}
    # an unwritable --out, or one holding an edited file, is found before the work too
    RunFolder(args.out).prepare(run_file_names(**choices), args.force)
    start = time.perf_counter()
    run = spec.resolve()
    result = simulate(run.robot, run.settings)
    linear = run.linear_response(result.t, result.theta_ref[:, 0])
    files = write_results(
        result, args.out, linear, **choices, command=args.command_line, force=args.force
    )
    print("\n".join(run_summary(run, result, files, args.out, time.perf_counter() - start)))
    return 0


def cmd_margins(args: argparse.Namespace) -> int:
    """Write margins.json (and margins.png along a trajectory) and print the table."""
    from ..errors import ParameterError
    from ..fileio import atomic_write_bytes, json_bytes
    from ..sim.analysis.margins import margins

    spec = run_spec(args)
    if args.pose is not None and args.trajectory is not None:
        raise ParameterError("--pose and --trajectory: give one (a pose, or poses along it)")
    if args.pose is not None and args.points is not None:
        raise ParameterError(
            f"--points {args.points} counts poses along the trajectory; --pose gives one pose: "
            "give one or the other"
        )
    points = DEFAULT_MARGIN_POINTS if args.points is None else args.points
    if points < 1:
        raise ParameterError(f"points (--points) = {points}: the poses along the trajectory, >= 1")
    folder = writable_folder(args.out)
    run = spec.resolve()
    pose = None if args.pose is None else np.array(args.pose)
    result = margins(run.robot, run.settings, pose, points)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(folder / "margins.json", json_bytes(result.record()))
    written = ["margins.json"]
    if pose is None and len(result.poses) > 1:
        from ..outputs.margin_plots import margins_chart
        from ..sim.setup.trajectory import trajectory_label

        label = trajectory_label(run.settings.trajectory.name)
        atomic_write_bytes(folder / "margins.png", margins_chart(result, label))
        written.append("margins.png")
    print("\n".join(margins_table(result)))
    sensing = [option for option, value in (("--encoder-counts", spec.encoder_counts),
                                           ("--noise-std", spec.noise_std)) if value]  # fmt: skip
    if sensing:  # accepted, so that one option string serves simulate, tune and margins
        print(f"note: {' and '.join(sensing)} do not enter the margins: quantisation and "
              "noise are not in the frozen linear loop", file=sys.stderr)  # fmt: skip
    print(f"wrote {', '.join(str(folder / name) for name in written)}")
    return 0


def margins_table(result) -> list[str]:
    """The printed table of `..sim.analysis.margins.Margins`: a row per loop and pose, then the
    least disk margin."""
    lines = [  # the first line groups the columns: the loop broken, the others closed
        f"{'':13}{'disk margin of the loop':^31} {'classical margins':^29} {'all loops':>9}",
        f"{'t s':>7} {'loop':>4} {'alpha':>6} {'gain range':>15} {'PM deg':>8} {'PM deg':>8} "
        f"{'w_c rad/s':>10} {'delay ms':>9} {'alpha':>9}  gain margins (factors)",
    ]
    for pose in result.poses:
        for k, loop in enumerate(pose.loops):
            low, high = loop.disk_gain_range
            lines.append(
                f"{pose.t:7.3f} {k + 1:4d} {loop.disk_margin:6.3f} {f'{low:.3g}-{high:.3g}':>15} "
                f"{loop.disk_phase_margin_deg:8.2f} {loop.phase_margin_deg:8.2f} "
                f"{loop.crossover_rad_s:10.4g} {loop.delay_margin_s * 1e3:9.3f} "
                f"{pose.simultaneous_disk_margin:9.3f}  "
                + ", ".join(f"{g:.4g}" for g in loop.gain_margins)
            )
        if not pose.stable:
            lines.append(f"{pose.t:7.3f} the loop is unstable here as it is: its margins are 0")
    least = result.minimum()
    p = ", ".join(f"{v:.4f}" for v in least["p"])
    lines.append(
        f"least disk margin {least['disk_margin']:.4g}: loop {least['loop']} at t = "
        f"{least['t']:.3f} s, p = ({p}) m"
    )
    return lines


def _run_params(args: argparse.Namespace, results: Path) -> Params:
    """--params/--preset if given, else the params.toml that simulate wrote beside the run."""
    if args.params is not None or args.preset is not None:
        return robot_params(args)
    saved = results / "params.toml"
    if saved.exists():
        return Params.from_toml(saved)
    raise MarylandError(
        f"{saved} not found: give the robot of the run with --params FILE or --preset NAME"
    )


def cmd_animate(args: argparse.Namespace) -> int:
    """Render the run in a folder written by ``simulate`` as a GIF or MP4."""
    from ..outputs.animation import render_animation
    from ..outputs.run_folder import RunFolder

    npz = args.results / "results.npz"
    if not npz.exists():
        raise MarylandError(f"{npz} not found: run `maryland simulate --out {args.results}` first")
    params = _run_params(args, args.results)
    with np.load(npz) as run:
        t = run["t"]
        p = np.column_stack([run[f"p_{axis}"] for axis in "xyz"])
        p_ref = np.column_stack([run[f"p_ref_{axis}"] for axis in "xyz"])
    out = args.out or args.results / "animation.gif"
    writable_file(out, example="animation.gif")  # before the rendering
    from tqdm import tqdm

    start = time.perf_counter()
    with tqdm(unit="frame", file=sys.stderr, desc="rendering", leave=False, disable=None) as bar:

        def progress(frame: int, frames: int) -> None:
            bar.total = frames
            bar.update(frame + 1 - bar.n)

        title = f"{params.name}: {t[-1]:.2f} s run"
        frames = render_animation(params, t, p, p_ref, out, fps=args.fps, speed=args.speed,
                                  title=title, progress=progress)  # fmt: skip
    RunFolder(args.results).add(out.name, out)  # the run's next rewrite replaces it too
    print(f"maryland animate: {frames} frames ({args.fps:g} fps, {args.speed:g}x) -> {out} "
          f"in {time.perf_counter() - start:.1f} s")  # fmt: skip
    return 0
