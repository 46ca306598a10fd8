"""The ``maryland`` command line.

Errors exit non-zero with one line on stderr, never a traceback. SymPy is
imported only by ``maryland generate``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from maryland.runtime.errors import MarylandError
from maryland.runtime.mjcf import DEFAULT_TIMESTEP
from maryland.runtime.params import PRESET_NAMES, Params


def _add_params_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--preset",
        choices=PRESET_NAMES,
        default=None,
        help="shipped parameter set (default maryland)",
    )
    group.add_argument("--params", type=Path, metavar="FILE", help="parameter file (TOML)")


def _params(args: argparse.Namespace) -> Params:
    if args.params is not None:
        return Params.from_toml(args.params)
    return Params.preset(args.preset or "maryland")


def _robot(args: argparse.Namespace):
    from maryland.runtime.robot import Robot

    return Robot(_params(args))


def _angles_in(values: Sequence[float], unit: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    return np.radians(array) if unit == "deg" else array


def cmd_generate(args: argparse.Namespace) -> int:
    from maryland.derive import codegen

    if args.check:
        start = time.perf_counter()
        problems = codegen.check(args.out)
        if problems:
            print("\n".join(problems), file=sys.stderr)
            return 1
        print(f"generated code is current ({time.perf_counter() - start:.1f} s)")
        return 0
    if args.bake is not None:
        from maryland.runtime import baked

        params = Params.from_toml(args.bake)
        start = time.perf_counter()
        library = baked.build(params)
        print(f"baked {params.name!r} into {library} ({time.perf_counter() - start:.1f} s)")
        return 0
    start = time.perf_counter()
    files = codegen.generate(args.out)
    elapsed = time.perf_counter() - start
    out_dir = args.out or codegen.default_output_dir()
    for name, data in files.items():
        print(f"wrote {out_dir / name} ({len(data)} bytes)")
    print(f"derivation and code generation: {elapsed:.1f} s")
    return 0


def cmd_ik(args: argparse.Namespace) -> int:
    theta = _robot(args).ik([args.x, args.y, args.z])
    print(f"p = ({args.x:g}, {args.y:g}, {args.z:g}) m, knee out")
    print("limb   theta1 [deg]   theta2 [deg]   theta3 [deg]")
    for limb, row in enumerate(theta, start=1):
        print(f"{limb:>4}   " + "   ".join(f"{math.degrees(v):12.6f}" for v in row))
    return 0


def cmd_fk(args: argparse.Namespace) -> int:
    theta1 = _angles_in([args.t1, args.t2, args.t3], args.unit)
    p = _robot(args).fk(theta1)
    print(f"theta1 = ({', '.join(f'{v:g}' for v in (args.t1, args.t2, args.t3))}) {args.unit}")
    print(f"p = ({p[0]:.9f}, {p[1]:.9f}, {p[2]:.9f}) m")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from maryland.runtime import compiled
    from maryland.runtime.manifest import load_manifest

    params = _params(args)
    manifest = load_manifest()
    print(f"parameters: {params.name}")
    print("  " + params.to_toml().replace("\n", "\n  ").rstrip())
    print(f"manifest: {manifest.directory / 'MANIFEST.json'}")
    input_hash = manifest.data["input_hash"]
    print(f"  input hash {input_hash[:16]}..., manifest hash {manifest.digest[:16]}...")
    versions = manifest.data["versions"]
    print(f"  generated with SymPy {versions['sympy']}, CasADi {versions['casadi']}")
    for name, record in manifest.data["functions"].items():
        if "instructions" in record:
            print(f"  {name:<30} {record['instructions']:>6} instructions")
    compiler = compiled.find_compiler()
    print(f"compiler: {compiler or 'none found (the CasADi VM fallback is used)'}")
    print(f"cache: {compiled.cache_root()}")
    if compiler:
        library = compiled.library_path(manifest, compiler)
        state = "built" if library.exists() else "not built yet (built on first use)"
        print(f"  library {library}: {state}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Kinematics and dynamics at the paper's home pose (main job until `simulate`)."""
    robot = _robot(args)
    home = np.array([0.0, 0.0, args.z])
    print(f"{robot.params.name}: platform at p = (0, 0, {args.z:g}) m, backend {robot.backend}")
    theta = robot.ik(home)
    print("IK, knee out (deg):  theta1     theta2     theta3")
    for limb, row in enumerate(theta, start=1):
        print(f"  limb {limb}          " + "  ".join(f"{math.degrees(v):9.4f}" for v in row))
    p_back = robot.fk(theta[:, 0])
    print(f"FK(IK(p)) - p = {np.abs(p_back - home).max():.2e} m (max)")
    print("J = dtheta1/dp (rad/m):")
    for row in robot.jacobian(home):
        print("  " + "  ".join(f"{v:9.4f}" for v in row))
    if robot.params.has_dynamics:
        zero = np.zeros(3)
        tau, lam = robot.inverse_dynamics(home, zero, zero)
        print(f"holding torque against gravity: tau = {np.array2string(tau, precision=5)} N m")
        print(f"constraint multipliers:         lam = {np.array2string(lam, precision=4)} N/m")
        p_ddot = robot.forward_dynamics(home, zero, zero)
        print(
            f"released from rest (tau = 0):   p_ddot = {np.array2string(p_ddot, precision=4)} m/s^2"
        )
        calls = 20000
        start = time.perf_counter()
        for _ in range(calls):
            robot.forward_dynamics(home, zero, tau)
        per_call = (time.perf_counter() - start) / calls
        print(f"forward_dynamics from Python: {per_call * 1e6:.2f} us per call (mean of {calls})")
    else:
        print("dynamics: skipped, this parameter set has no masses")
    return 0


def _add_tuning_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--Q",
        type=float,
        nargs=3,
        metavar=("Q1", "Q2", "Q3"),
        default=None,
        help="LQR state weights for (int e, e, e_dot) (default 1 1 1)",
    )
    parser.add_argument("--R", type=float, default=0.01, help="LQR input weight (default 0.01)")
    parser.add_argument(
        "--c-d", type=float, default=0.0, help="viscous damping, N m s/rad (default 0)"
    )
    parser.add_argument(
        "--K-m", type=float, default=0.99, help="motor constant, N m/V (default 0.99)"
    )


def _tuning(args: argparse.Namespace):
    from maryland.runtime.tuning import SingleLinkModel, lqr_pid

    model = SingleLinkModel.from_params(_params(args), c_d=args.c_d, motor_constant=args.K_m)
    return lqr_pid(model, Q=args.Q, R=args.R)


def cmd_gains(args: argparse.Namespace) -> int:
    tuning = _tuning(args)
    m = tuning.model
    print(f"single-link model of {_params(args).name!r} (MODEL.md section 5):")
    print(f"  alpha   = {m.alpha:.6g} kg m^2")
    print(f"  beta    = {m.beta:.6g} N m")
    print(f"  omega_n = {m.omega_n:.6g} rad/s")
    print(f"  zeta    = {m.zeta:.6g}")
    print(f"  K       = {m.gain:.6g} rad/(V s^2)   (K_m = {m.motor_constant:g} N m/V)")
    print(f"LQR, Q = diag({', '.join(f'{q:g}' for q in np.diag(tuning.Q))}), R = {tuning.R:g}:")
    g = tuning.gains
    print(f"  K_i = {g.K_i:.5g} V/(rad s), K_p = {g.K_p:.5g} V/rad, K_d = {g.K_d:.5g} V s/rad")
    poles = ", ".join(
        f"{p.real:.5g}{p.imag:+.5g}j" if abs(p.imag) > 0 else f"{p.real:.5g}" for p in tuning.poles
    )
    print(f"  closed-loop poles: {poles} (1/s)")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from maryland.runtime.results import write_results
    from maryland.runtime.simulate import Armature, Controller, Motor, simulate
    from maryland.runtime.trajectory import load_trajectory
    from maryland.runtime.tuning import PIDGains, linear_response

    robot = _robot(args)
    trajectory = load_trajectory(args.trajectory)
    tuning = _tuning(args)
    gains = PIDGains(*args.gains) if args.gains else tuning.gains
    controller = Controller(
        gains, mode=args.mode, rate=args.rate, derivative_filter=args.derivative_filter,
        voltage_limit=args.voltage_limit, feedforward=args.feedforward,
    )  # fmt: skip
    motor = Motor(K_m=args.K_m, armature=Armature(*args.armature) if args.armature else None)
    start = time.perf_counter()
    result = simulate(robot, trajectory, controller, motor, dt=args.dt, duration=args.duration)
    linear = linear_response(tuning.model, gains, result.t, result.theta_ref[:, 0])
    files = write_results(result, args.out, linear, plots=not args.no_plots, params=robot.params)
    if args.report:
        from maryland.runtime.fileio import atomic_write_bytes
        from maryland.runtime.report import render_report

        page = render_report(result, robot.params, [f for f in files if f.suffix == ".png"])
        atomic_write_bytes(args.out / "report.html", page.encode())
        files.append(args.out / "report.html")
    total = time.perf_counter() - start
    metrics = result.metrics()
    label = (
        "paper (MODEL.md section 6 reconstruction)"
        if trajectory.name == "paper"
        else trajectory.name
    )
    print(f"maryland simulate: {robot.params.name}, trajectory {label}")
    print(
        f"  {metrics['steps']} RK4 steps of {args.dt * 1e3:g} ms ({result.t[-1]:.3f} s), "
        f"{controller.mode} PID, backend {robot.backend}"
    )
    print(f"  gains K_i = {gains.K_i:.5g}, K_p = {gains.K_p:.5g}, K_d = {gains.K_d:.5g}")
    print("  limb        RMS error [rad]   max error [rad]")
    rms, worst = metrics["rms_error_rad"], metrics["max_error_rad"]
    for limb in range(3):
        print(f"  {limb + 1:>4}        {rms[limb]:14.6g}   {worst[limb]:14.6g}")
    print(
        f"  max |V| = {metrics['max_abs_voltage_V']:.4g} V, "
        f"max |tau| = {metrics['max_abs_tau_Nm']:.4g} N m, "
        f"max constraint residual = {metrics['max_constraint_residual_m2']:.3g} m^2"
    )
    print(f"  simulation call {result.wall_time * 1e3:.1f} ms; total with outputs {total:.2f} s")
    print(f"  wrote {len(files)} files to {args.out}/: " + ", ".join(f.name for f in files))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from maryland.runtime.sweep import SweepSpec, print_progress, run_sweep

    spec = SweepSpec.from_toml(args.file)
    table = run_sweep(spec, args.out, group_size=args.group_size, progress=print_progress,
                      plots=not args.no_plots, scheduler=args.scheduler)  # fmt: skip
    with table.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    failed = sum(1 for row in rows if row["status"] == "failed")
    print(f"maryland sweep: {len(rows)} variants ({failed} failed) -> {table}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from maryland.runtime import plots
    from maryland.runtime.fileio import atomic_write_bytes
    from maryland.runtime.simulate import Controller, simulate
    from maryland.runtime.trajectory import load_trajectory
    from maryland.runtime.tune import tune

    robot = _robot(args)
    trajectory = load_trajectory(args.trajectory)
    result = tune(
        robot.params, trajectory, voltage_limit=args.voltage_limit, candidates=args.candidates,
        rounds=args.rounds, seed=args.seed, duration=args.duration,
    )  # fmt: skip
    best, paper = result.best, result.paper
    q = ", ".join(f"{v:.4g}" for v in np.diag(best.Q))
    g = best.gains
    print(
        f"maryland tune: {result.evaluated} runs ({result.failed} failed), "
        f"voltage limit {args.voltage_limit:g} V"
    )
    print(f"  best Q = diag({q}), R = {best.R:.4g}")
    print(f"  PID gains K_i = {g.K_i:.5g}, K_p = {g.K_p:.5g}, K_d = {g.K_d:.5g}")
    print(
        f"  worst-limb RMS error {result.best_rms:.4g} rad vs {result.paper_rms:.4g} rad with "
        f"the paper's weights (Q = I, R = 0.01): {result.improvement:.2f}x better"
    )
    check = "holds" if result.step_converged else "does NOT hold (stiff gains: use a smaller step)"
    print(
        f"  at a quarter of the step the best gives {result.best_rms_quarter_step:.4g} rad: {check}"
    )
    runs = {
        label: simulate(robot, trajectory, Controller(t.gains, voltage_limit=args.voltage_limit),
                        duration=args.duration)
        for label, t in (("paper weights", paper), ("tuned weights", best))
    }  # fmt: skip
    path = args.out / "tune_comparison.png"
    atomic_write_bytes(path, plots.compare_errors(runs))
    print(f"  wrote {path}")
    return 0


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    from maryland.runtime.mjcf import write_mjcf

    params = _params(args)
    path = write_mjcf(params, args.out, timestep=args.timestep)
    print(f"maryland export-mjcf: {params.name} -> {path} (MuJoCo timestep {args.timestep:g} s)")
    return 0


def cmd_workspace(args: argparse.Namespace) -> int:
    from maryland.runtime.fileio import atomic_write_bytes
    from maryland.runtime.trajectory import load_trajectory
    from maryland.runtime.workspace import check_trajectory, compute_workspace, render_workspace

    robot = _robot(args)
    trajectory = load_trajectory(args.trajectory) if args.trajectory else None
    workspace = compute_workspace(robot, resolution=args.resolution)
    path = check_trajectory(robot, trajectory) if trajectory is not None else None
    files = {"workspace.npz": workspace.to_npz()}
    files.update(render_workspace(workspace, robot.params.name, path))
    for name, data in files.items():
        atomic_write_bytes(args.out / name, data)
    conditioning = workspace.conditioning[workspace.reachable]
    print(f"maryland workspace: {robot.params.name}, {args.resolution}^3 grid above the base")
    print(f"  reachable volume {workspace.volume * 1e3:.4g} L ({workspace.reachable.sum()} points)")
    if conditioning.size:
        print(f"  1/cond(J) from {conditioning.min():.3g} to {conditioning.max():.3g}")
    if path is not None:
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


def _run_params(args: argparse.Namespace, results: Path) -> Params:
    """--params/--preset if given, else the params.toml that simulate wrote beside the run."""
    if args.params is not None or args.preset is not None:
        return _params(args)
    saved = results / "params.toml"
    if saved.exists():
        return Params.from_toml(saved)
    raise MarylandError(
        f"{saved} not found: give the robot of the run with --params FILE or --preset NAME"
    )


def cmd_animate(args: argparse.Namespace) -> int:
    from maryland.runtime.animation import render_animation

    npz = args.results / "results.npz"
    if not npz.exists():
        raise MarylandError(f"{npz} not found: run `maryland simulate --out {args.results}` first")
    params = _run_params(args, args.results)
    with np.load(npz) as run:
        t = run["t"]
        p = np.column_stack([run[f"p_{axis}"] for axis in "xyz"])
        p_ref = np.column_stack([run[f"p_ref_{axis}"] for axis in "xyz"])
    out = args.out or args.results / "animation.gif"
    start = time.perf_counter()
    frames = render_animation(params, t, p, p_ref, out, fps=args.fps, speed=args.speed,
                              title=f"{params.name}: {t[-1]:.2f} s run")  # fmt: skip
    print(f"maryland animate: {frames} frames ({args.fps:g} fps, {args.speed:g}x) -> {out} "
          f"in {time.perf_counter() - start:.1f} s")  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maryland", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("generate", help="regenerate generated/ from the SymPy derivation")
    gen.add_argument(
        "--check", action="store_true", help="compare a fresh generation byte for byte"
    )
    gen.add_argument(
        "--bake", type=Path, metavar="FILE", help="build a constant-folded variant for FILE"
    )
    gen.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder")
    gen.set_defaults(func=cmd_generate)

    ik = sub.add_parser("ik", help="inverse kinematics of a platform position (m)")
    for axis in ("x", "y", "z"):
        ik.add_argument(axis, type=float)
    _add_params_options(ik)
    ik.set_defaults(func=cmd_ik)

    fk = sub.add_parser("fk", help="forward kinematics of three actuator angles")
    for name in ("t1", "t2", "t3"):
        fk.add_argument(name, type=float)
    fk.add_argument(
        "--unit", choices=("deg", "rad"), default="deg", help="angle unit (default deg)"
    )
    _add_params_options(fk)
    fk.set_defaults(func=cmd_fk)

    info = sub.add_parser("info", help="parameters, manifest, compiler and cache")
    _add_params_options(info)
    info.set_defaults(func=cmd_info)

    gains = sub.add_parser("gains", help="the paper's single-link model and LQR-tuned PID gains")
    _add_tuning_options(gains)
    _add_params_options(gains)
    gains.set_defaults(func=cmd_gains)

    sim = sub.add_parser("simulate", help="closed-loop tracking run (the main job)")
    _add_params_options(sim)
    sim.add_argument(
        "--trajectory",
        default="paper",
        metavar="paper|FILE",
        help="trajectory preset or TOML file (default: paper)",
    )
    _add_tuning_options(sim)
    sim.add_argument(
        "--gains",
        type=float,
        nargs=3,
        metavar=("KI", "KP", "KD"),
        help="PID gains instead of the LQR tuning",
    )
    sim.add_argument("--mode", choices=("continuous", "discrete"), default="continuous")
    sim.add_argument("--rate", type=float, default=None, help="discrete controller rate, Hz")
    sim.add_argument(
        "--derivative-filter",
        type=float,
        default=0.0,
        metavar="T_F",
        help="discrete derivative filter time constant, s (default 0)",
    )
    sim.add_argument("--voltage-limit", type=float, default=float("inf"), metavar="V")
    sim.add_argument(
        "--feedforward", choices=("none", "gravity", "computed-torque"), default="none"
    )
    sim.add_argument(
        "--armature",
        type=float,
        nargs=4,
        metavar=("R", "L", "KT", "KB"),
        help="armature motor model: ohm, H, N m/A, V s/rad (default: tau = K_m V)",
    )
    sim.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s (default 0.001)")
    sim.add_argument("--duration", type=float, default=None, help="s (default: the trajectory's)")
    sim.add_argument("--out", type=Path, default=Path("out"), help="output folder (default ./out)")
    plotting = sim.add_mutually_exclusive_group()
    plotting.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    plotting.add_argument(
        "--report",
        action="store_true",
        help="also write report.html (metrics, settings, parameters, plots)",
    )
    sim.set_defaults(func=cmd_simulate)

    sweep = sub.add_parser("sweep", help="parameter sweep / Monte Carlo from a TOML file")
    sweep.add_argument("file", type=Path)
    sweep.add_argument("--out", type=Path, default=Path("sweep-out"), help="default ./sweep-out")
    sweep.add_argument("--group-size", type=int, default=16, help="variants per compiled call")
    sweep.add_argument("--no-plots", action="store_true")
    sweep.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler (tcp://host:port); default: run here",
    )
    sweep.set_defaults(func=cmd_sweep)

    tune = sub.add_parser("tune", help="search LQR weights for the best nonlinear tracking")
    _add_params_options(tune)
    tune.add_argument("--trajectory", default="paper", metavar="paper|FILE")
    tune.add_argument(
        "--voltage-limit",
        type=float,
        default=24.0,
        metavar="V",
        help="motor voltage limit applied in every run (default 24 V)",
    )
    tune.add_argument("--candidates", type=int, default=32, help="runs per search round")
    tune.add_argument("--rounds", type=int, default=2)
    tune.add_argument("--seed", type=int, default=0)
    tune.add_argument("--duration", type=float, default=None, help="s (default: the trajectory's)")
    tune.add_argument("--out", type=Path, default=Path("out"), help="folder for the plot")
    tune.set_defaults(func=cmd_tune)

    export = sub.add_parser("export-mjcf", help="write a MuJoCo (MJCF) model of the robot")
    _add_params_options(export)
    export.add_argument("--out", type=Path, default=Path("maryland.xml"), metavar="FILE",
                        help="output file (default maryland.xml)")  # fmt: skip
    export.add_argument("--timestep", type=float, default=DEFAULT_TIMESTEP, metavar="S",
                        help=f"MuJoCo time step, s (default {DEFAULT_TIMESTEP:g}: "
                        "sub-millimetre agreement with the rigid model)")  # fmt: skip
    export.set_defaults(func=cmd_export_mjcf)

    animate = sub.add_parser("animate", help="render a simulate run as a 3D GIF or MP4")
    animate.add_argument("results", type=Path, nargs="?", default=Path("out"), metavar="DIR",
                         help="folder written by `maryland simulate` (default ./out)")  # fmt: skip
    _add_params_options(animate)
    animate.add_argument("--out", type=Path, default=None, metavar="FILE",
                         help="animation, .gif or .mp4 (default DIR/animation.gif)")  # fmt: skip
    animate.add_argument("--fps", type=int, default=20, help="frames per second (default 20)")
    animate.add_argument("--speed", type=float, default=1.0,
                         help="simulated seconds per second of video (default 1)")  # fmt: skip
    animate.set_defaults(func=cmd_animate)

    space = sub.add_parser("workspace", help="reachable workspace map coloured by 1/cond(J)")
    _add_params_options(space)
    space.add_argument("--resolution", type=int, default=41, metavar="N",
                       help="grid lines per axis (default 41)")  # fmt: skip
    space.add_argument("--trajectory", metavar="NAME|FILE",
                       help="also draw this trajectory (preset name or TOML file)")  # fmt: skip
    space.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                       help="output folder (default ./out)")  # fmt: skip
    space.set_defaults(func=cmd_workspace)

    demo = sub.add_parser("demo", help="kinematics and dynamics at one pose")
    demo.add_argument("--z", type=float, default=0.35, help="platform height, m (default 0.35)")
    _add_params_options(demo)
    demo.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``maryland`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except MarylandError as exc:
        print(f"maryland: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"maryland: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("maryland: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not a user error: still one line, traceback on request
        if os.environ.get("MARYLAND_DEBUG"):
            raise
        print(
            f"maryland: internal error: {type(exc).__name__}: {exc} "
            "(set MARYLAND_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
