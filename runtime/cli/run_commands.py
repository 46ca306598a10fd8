"""``maryland gains``, ``simulate`` and ``animate``: one closed-loop run and its pictures."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..choices import ControllerMode, Feedforward
from ..errors import MarylandError
from ..model.params import Params
from ..outputs.animation import DEFAULT_FPS, DEFAULT_SPEED
from ..sim.settings import (
    AUTO_STEP,
    DEFAULT_DT,
    DEFAULT_FEEDFORWARD,
    DEFAULT_MODE,
    NO_DERIVATIVE_FILTER,
    NO_VOLTAGE_LIMIT,
)
from .options import (
    add_robot_options,
    add_single_link_options,
    add_step_option,
    add_trajectory_option,
    robot_params,
    single_link_tuning,
)

#: The controllers ``simulate`` runs, the default first.
CONTROLLERS = ("pid", "lqr-coupled")
#: Output folder of a run unless told otherwise.
DEFAULT_RUN_FOLDER = Path("out")


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    gains_parser = commands.add_parser(
        "gains", help="the paper's single-link model and LQR-tuned PID gains"
    )
    add_single_link_options(gains_parser)
    add_robot_options(gains_parser)
    gains_parser.set_defaults(func=cmd_gains)

    sim = commands.add_parser("simulate", help="closed-loop tracking run (the main job)")
    add_robot_options(sim)
    add_trajectory_option(sim)
    add_single_link_options(sim)
    sim.add_argument(
        "--gains", type=float, nargs=3, metavar=("KI", "KP", "KD"),
        help="PID gains instead of the LQR tuning",
    )  # fmt: skip
    sim.add_argument(
        "--controller", choices=CONTROLLERS, default=CONTROLLERS[0],
        help="pid: the paper's independent-joint PID, LQR-tuned on the single-link model "
        "(default); lqr-coupled: one coupled PID, LQR with integral action on the full "
        "model linearised at the trajectory's start (--Q, --R as for pid)",
    )  # fmt: skip
    sim.add_argument(
        "--design-pose", type=float, nargs=3, metavar=("X", "Y", "Z"), default=None,
        help="lqr-coupled: the pose (m) the design linearises at (default: the "
        "trajectory's start)",
    )  # fmt: skip
    sim.add_argument("--mode", choices=list(ControllerMode), default=DEFAULT_MODE)
    sim.add_argument("--rate", type=float, default=None, help="discrete controller rate, Hz")
    sim.add_argument(
        "--derivative-filter", type=float, default=None, metavar="T_F",
        help="discrete derivative filter time constant, s "
        f"(default {NO_DERIVATIVE_FILTER:g}: a plain difference)",
    )  # fmt: skip
    sim.add_argument(
        "--voltage-limit", type=float, default=NO_VOLTAGE_LIMIT, metavar="V",
        help="motor voltage limit, V (default: none)",
    )  # fmt: skip
    sim.add_argument("--feedforward", choices=list(Feedforward), default=DEFAULT_FEEDFORWARD)
    sim.add_argument(
        "--armature", type=float, nargs=4, metavar=("R", "L", "KT", "KB"),
        help="armature motor model: ohm, H, N m/A, V s/rad (default: tau = K_m V)",
    )  # fmt: skip
    add_step_option(sim)
    sim.add_argument("--duration", type=float, default=None, help="s (default: the trajectory's)")
    sim.add_argument(
        "--out", type=Path, default=DEFAULT_RUN_FOLDER,
        help=f"output folder (default ./{DEFAULT_RUN_FOLDER})",
    )  # fmt: skip
    plotting = sim.add_mutually_exclusive_group()
    plotting.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    plotting.add_argument(
        "--report",
        action="store_true",
        help="also write report.html (metrics, settings, parameters, plots)",
    )
    sim.set_defaults(func=cmd_simulate)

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
    params = robot_params(args)
    tuning = single_link_tuning(args, params)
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
    """Run the closed loop, write the run's folder and print a summary."""
    from ..model.robot import Robot, without_round_off
    from ..outputs.plots import trajectory_label
    from ..outputs.run_folder import RunFolder, write_results
    from ..sim.settings import (
        PAPER_Q,
        PAPER_R,
        Armature,
        Controller,
        CoupledGains,
        Motor,
        PIDGains,
        RunSettings,
    )
    from ..sim.simulate import simulate
    from ..sim.single_link import linear_response
    from ..sim.trajectory import load_trajectory

    _check_controller_options(args)
    RunFolder(args.out).prepare()  # an unwritable --out is found before the work
    params = robot_params(args)
    robot = Robot(params)
    tuning = single_link_tuning(args, params)
    trajectory = load_trajectory(args.trajectory)
    design = None
    if args.controller == "lqr-coupled":
        from ..sim.coupled_lqr import coupled_lqr

        pose = args.design_pose or trajectory.evaluate(np.zeros(1))[0][0]
        Q = PAPER_Q if args.Q is None else args.Q
        design = coupled_lqr(robot, pose, Q, PAPER_R if args.R is None else args.R)
        gains: PIDGains | CoupledGains = design.gains
    else:
        gains = PIDGains(*args.gains) if args.gains else tuning.gains
    derivative_filter = (
        NO_DERIVATIVE_FILTER if args.derivative_filter is None else args.derivative_filter
    )
    controller = Controller(
        gains, mode=args.mode, rate=args.rate, derivative_filter=derivative_filter,
        voltage_limit=args.voltage_limit, feedforward=args.feedforward,
    )  # fmt: skip
    motor = Motor(K_m=args.K_m, armature=Armature(*args.armature) if args.armature else None)
    automatic = args.dt == AUTO_STEP
    settings = RunSettings(
        trajectory, controller, motor,
        dt=DEFAULT_DT if automatic else args.dt, duration=args.duration,
    )  # fmt: skip
    start = time.perf_counter()
    step_note = None
    if automatic:
        from ..sim.step_choice import choose_step

        choice = choose_step(robot, settings)
        settings, step_note = choice.settings, choice.summary()
    result = simulate(robot, settings)
    linear = (
        None  # the single-link comparison is the independent-joint PID's
        if isinstance(gains, CoupledGains)
        else linear_response(tuning.model, gains, result.t, result.theta_ref[:, 0])
    )
    files = write_results(
        result, args.out, linear, plots=not args.no_plots, report=args.report,
        command=args.command_line,
    )  # fmt: skip
    total = time.perf_counter() - start
    metrics = result.metrics
    print(f"maryland simulate: {params.name}, {trajectory_label(settings.trajectory.name)}")
    rate = settings.controller_rate
    law = "coupled PID" if isinstance(gains, CoupledGains) else "PID"
    pid_text = f"continuous {law}" if rate is None else f"discrete {law} at {rate:.12g} Hz"
    if rate is not None:
        pid_text += f" (every {settings.period_steps} steps)"
    print(
        f"  {metrics.steps} RK4 steps of {settings.dt * 1e3:g} ms ({result.t[-1]:.3f} s), "
        f"{pid_text}, model {robot.backend}, run {result.engine}"
    )
    if step_note is not None:
        print(f"  {step_note}")
    if design is not None:
        pose = ", ".join(f"{v:.4g}" for v in design.pose)
        weights = ", ".join(f"{v:g}" for v in design.Q)
        print(
            f"  coupled LQR with integral action on the full model at p = ({pose}) m, "
            f"Q = diag({weights}) per joint, R = {design.R:g}; rows: motors, columns: limbs"
        )
        for name, matrix in zip(("G_i", "G_p", "G_d"), design.gains.matrices(), strict=True):
            shown = without_round_off(matrix)
            rows = "; ".join(" ".join(f"{v:9.4g}" for v in row) for row in shown)
            print(f"  {name} = [{rows}]")
    elif isinstance(gains, PIDGains):
        print(f"  gains K_i = {gains.K_i:.5g}, K_p = {gains.K_p:.5g}, K_d = {gains.K_d:.5g}")
    print("  limb        RMS error [rad]   max error [rad]")
    for limb in range(3):
        print(
            f"  {limb + 1:>4}        {metrics.rms_error_rad[limb]:14.6g}   "
            f"{metrics.max_error_rad[limb]:14.6g}"
        )
    print("  platform    RMS error [mm]    max error [mm]   (p_ref - p)")
    for axis, rms, worst in zip(
        "xyz", metrics.rms_position_error_m, metrics.max_position_error_m, strict=True
    ):
        print(f"  {axis:>4}        {rms * 1e3:14.4f}   {worst * 1e3:14.4f}")
    print(
        f"  distance    {metrics.rms_position_distance_m * 1e3:14.4f}   "
        f"{metrics.max_position_distance_m * 1e3:14.4f}   (|p_ref - p|)"
    )
    print(
        f"  max |V| = {metrics.max_abs_voltage_V:.4g} V, "
        f"max |tau| = {metrics.max_abs_tau_Nm:.4g} N m, "
        f"max constraint residual = {metrics.max_constraint_residual_m2:.3g} m^2"
    )
    print(
        f"  simulation call {metrics.simulation_call_wall_time_s * 1e3:.1f} ms; "
        f"total with outputs {total:.2f} s"
    )
    print(f"  wrote {len(files)} files to {args.out}/: " + ", ".join(f.name for f in files))
    return 0


def _check_controller_options(args: argparse.Namespace) -> None:
    """Refuse options that would do nothing with the others given."""
    discrete = args.mode == "discrete"
    if args.rate is not None and not discrete:
        raise MarylandError(
            f"--rate {args.rate:g} applies to the discrete controller: add --mode discrete, "
            "or leave out --rate for the paper's continuous PID"
        )
    if args.derivative_filter is not None and not discrete:
        raise MarylandError(
            "--derivative-filter applies to the discrete controller (the continuous PID "
            "differentiates exactly): add --mode discrete --rate HZ, or leave it out"
        )
    if discrete and args.rate is None:
        raise MarylandError("--mode discrete needs --rate HZ (e.g. --rate 1000)")
    if args.design_pose is not None and args.controller != "lqr-coupled":
        raise MarylandError(
            "--design-pose is where --controller lqr-coupled linearises the model; the PID "
            "is designed on the single-link model: add --controller lqr-coupled, or leave it out"
        )
    if args.gains and args.controller == "lqr-coupled":
        raise MarylandError(
            "--gains are the independent-joint PID's; --controller lqr-coupled designs its own "
            "gain matrices (tune them with --Q/--R): give one or the other"
        )
    if args.gains and (args.Q is not None or args.R is not None):
        raise MarylandError(
            "--gains sets the PID gains directly, so --Q/--R (the LQR weights that would "
            "tune them) would do nothing: give one or the other"
        )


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
