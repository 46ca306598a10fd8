"""``maryland generate``, ``ik``, ``fk``, ``linearize``, ``info`` and ``demo``: the model itself."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import ForwardKinematicsError
from ..model.linear_plant import COORDINATES
from ..model.params import CHECK_POSE, Params
from ..model.robot import SINGULAR_CONDITION, without_round_off
from .options import add_robot_options, angles_in_rad, robot_params


def register(commands: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to ``commands``."""
    gen = commands.add_parser("generate", help="regenerate generated/ from the SymPy derivation")
    gen.add_argument(
        "--check", action="store_true", help="compare a fresh generation byte for byte"
    )
    gen.add_argument(
        "--bake", type=Path, metavar="FILE", help="build a constant-folded variant for FILE"
    )
    gen.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder")
    gen.set_defaults(func=generate)

    ik_parser = commands.add_parser("ik", help="inverse kinematics of a platform position (m)")
    for axis in ("x", "y", "z"):
        ik_parser.add_argument(axis, type=float, help=f"the platform's {axis}, m (base frame)")
    add_robot_options(ik_parser)
    ik_parser.set_defaults(func=ik)

    fk_parser = commands.add_parser("fk", help="forward kinematics of three actuator angles")
    for limb, name in enumerate(("t1", "t2", "t3"), start=1):
        fk_parser.add_argument(name, type=float, help=f"limb {limb}'s theta1, in --unit")
    fk_parser.add_argument(
        "--unit", choices=("deg", "rad"), default="deg", help="angle unit (default deg)"
    )
    add_robot_options(fk_parser)
    fk_parser.set_defaults(func=fk)

    info_parser = commands.add_parser("info", help="parameters, manifest, compiler and cache")
    add_robot_options(info_parser)
    info_parser.set_defaults(func=info)

    linear = commands.add_parser(
        "linearize", help="the plant linearised at a platform position (m): A, B, poles"
    )
    for axis in ("x", "y", "z"):
        linear.add_argument(axis, type=float, help=f"the platform's {axis}, m (base frame)")
    linear.add_argument(
        "--coordinates", choices=COORDINATES, default="task",
        help="states (p, p_dot) or (theta1, theta1_dot) (default task)",
    )  # fmt: skip
    add_robot_options(linear)
    linear.set_defaults(func=linearize)

    demo_parser = commands.add_parser("demo", help="kinematics and dynamics at one pose")
    demo_parser.add_argument(
        "--z", type=float, default=CHECK_POSE[2],
        help=f"platform height, m (default {CHECK_POSE[2]:g}, the check pose)",
    )  # fmt: skip
    add_robot_options(demo_parser)
    demo_parser.set_defaults(func=demo)


def _robot(args: argparse.Namespace):
    from ..model.robot import Robot

    return Robot(robot_params(args))


def generate(args: argparse.Namespace) -> int:
    """Regenerate, check, or bake."""
    if args.bake is not None:
        from ..model import baked

        params = Params.from_toml(args.bake)
        start = time.perf_counter()
        library = baked.build(params)
        print(f"baked {params.name!r} into {library} ({time.perf_counter() - start:.1f} s)")
        return 0
    from ...derive import codegen  # the one import of SymPy: only this command pays for it

    if args.check:
        start = time.perf_counter()
        problems = codegen.check(args.out)
        if problems:
            print("\n".join(problems), file=sys.stderr)
            return 1
        print(f"generated code is current ({time.perf_counter() - start:.1f} s)")
        return 0
    start = time.perf_counter()
    files = codegen.generate(args.out)
    elapsed = time.perf_counter() - start
    out_dir = args.out or codegen.default_output_dir()
    for name, data in files.items():
        print(f"wrote {out_dir / name} ({len(data)} bytes)")
    print(f"derivation and code generation: {elapsed:.1f} s")
    return 0


def ik(args: argparse.Namespace) -> int:
    """Print the knee-out joint angles of one platform position."""
    theta = _robot(args).ik([args.x, args.y, args.z])
    print(f"p = ({args.x:g}, {args.y:g}, {args.z:g}) m, knee out")
    print("limb   theta1 [deg]   theta2 [deg]   theta3 [deg]")
    for limb, row in enumerate(theta, start=1):
        print(f"{limb:>4}   " + "   ".join(f"{math.degrees(v):12.6f}" for v in row))
    return 0


def fk(args: argparse.Namespace) -> int:
    """Print the platform position of three actuator angles (a singular pose is said so)."""
    theta1 = angles_in_rad([args.t1, args.t2, args.t3], args.unit)
    given = f"theta1 = ({', '.join(f'{v:g}' for v in (args.t1, args.t2, args.t3))}) {args.unit}"
    robot = _robot(args)
    try:
        p = robot.fk(theta1)
    except ForwardKinematicsError as exc:  # quote the angles as they were given
        raise ForwardKinematicsError(f"{given}: {exc.detail}", exc.detail) from exc
    print(given)
    shown = np.round(p, 9) + 0.0  # + 0.0: no "-0.000000000" for a coordinate that is 0
    print(f"p = ({shown[0]:.9f}, {shown[1]:.9f}, {shown[2]:.9f}) m")
    condition = float(np.linalg.cond(robot.jacobian(p)))
    if condition > SINGULAR_CONDITION:
        print(
            f"note: a singular pose, cond(J) = {condition:.3g}: here the actuators do not "
            "determine the platform's motion (or cannot move it in some direction)",
            file=sys.stderr,
        )
    return 0


def linearize(args: argparse.Namespace) -> int:
    """Print the plant linearised at rest at (x, y, z), gravity held: A, B, poles, rank."""
    import control

    robot = _robot(args)
    plant = robot.linearize([args.x, args.y, args.z], coordinates=args.coordinates)
    units = "m, m/s" if args.coordinates == "task" else "rad, rad/s"
    print(
        f"{robot.params.name} at p = ({args.x:g}, {args.y:g}, {args.z:g}) m, at rest with the "
        f"holding torque; states ({', '.join(plant.state_labels)}) in {units}, inputs "
        f"({', '.join(plant.input_labels)}) in N m"
    )
    if robot.linearised() is not robot:
        print("  its dry friction (Coulomb, static) left out, the viscous kept, as in every "
              "linearisation (derive/CONVENTIONS.md, section 4)")  # fmt: skip
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        print(f"A =\n{without_round_off(plant.A)}\nB =\n{without_round_off(plant.B)}")
    poles = np.sort_complex(np.linalg.eigvals(plant.A))
    print("poles (1/s): " + ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in poles))
    rank = int(np.linalg.matrix_rank(control.ctrb(plant.A, plant.B)))
    verdict = "controllable" if rank == plant.nstates else "NOT controllable"
    print(f"controllability rank {rank} of {plant.nstates}: {verdict}")
    print(f"cond of the input matrix (B's acceleration rows): {np.linalg.cond(plant.B[3:]):.4g}")
    return 0


def info(args: argparse.Namespace) -> int:
    """Print the parameters, the manifest, the compiler and the cache."""
    from ..model import compiled
    from ..model.manifest import MANIFEST, load_manifest

    params = robot_params(args)
    manifest = load_manifest()
    print(f"parameters: {params.name}")
    print("  " + params.to_toml().replace("\n", "\n  ").rstrip())
    print(f"manifest: {manifest.directory / MANIFEST}")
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
        path = compiled.library_path(manifest, compiler)
        state = "built" if path.exists() else "not built yet (built on first use)"
        print(f"  library {path}: {state}")
    from ..sim.execution import whole_run_c

    lanes = whole_run_c.batch_lanes()
    levels = ", ".join(sorted(whole_run_c.cpu_levels())) or "baseline only"
    print(f"whole-run C: batches on {lanes} lanes, single runs on 1 (CPU: {levels})")
    return 0


def demo(args: argparse.Namespace) -> int:
    """Kinematics and dynamics at one pose, and the cost of a forward-dynamics call."""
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
    if not robot.params.has_dynamics:
        print("dynamics: skipped, this parameter set has no masses")
        return 0
    zero = np.zeros(3)
    tau, lam = robot.inverse_dynamics(home, zero, zero)
    print(f"holding torque against gravity: tau = {np.array2string(tau, precision=5)} N m")
    print(f"constraint multipliers:         lam = {np.array2string(lam, precision=4)} N/m")
    p_ddot = robot.forward_dynamics(home, zero, zero)
    print(f"released from rest (tau = 0):   p_ddot = {np.array2string(p_ddot, precision=4)} m/s^2")
    calls = 20000
    start = time.perf_counter()
    for _ in range(calls):
        robot.forward_dynamics(home, zero, tau)
    per_call = (time.perf_counter() - start) / calls
    print(f"forward_dynamics from Python: {per_call * 1e6:.2f} us per call (mean of {calls})")
    return 0
