"""``maryland export-mjcf`` and ``export-c``: the robot in other tools' formats."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from ..choices import ControllerMode
from ..errors import MarylandError, OutputError
from ..fileio import EXPORT_RECORD, atomic_write_bytes, writable_file
from ..interop.c_export import EXPORTABLE
from ..interop.fmu import INPUT_KINDS
from ..interop.mjcf import DEFAULT_TIMESTEP, STABLE_TIMESTEP
from ..loop.settings import PAPER_MOTOR_CONSTANT
from ..sim.setup.settings import SETTINGS
from .options import add_robot_options, add_run_options, robot_params, run_spec

#: The MJCF file unless told otherwise.
DEFAULT_MJCF_FILE = Path("maryland.xml")
#: The FMU's file unless told otherwise.
DEFAULT_FMU_FILE = Path("maryland.fmu")
#: The C export's folder unless told otherwise.
DEFAULT_C_FOLDER = Path("maryland-c")
#: The C example's run unless told otherwise: the discrete PID sampled at every 1 ms step.
EXAMPLE_DEFAULTS = {"mode": ControllerMode.DISCRETE, "rate": 1000.0}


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
    c_export.add_argument(
        "--out", type=Path, default=DEFAULT_C_FOLDER, metavar="DIR",
        help=f"output folder (default ./{DEFAULT_C_FOLDER})",
    )  # fmt: skip
    c_export.add_argument(
        "--functions", nargs="+", choices=EXPORTABLE, default=list(EXPORTABLE), metavar="NAME",
        help=f"what to compile in, of {', '.join(EXPORTABLE)} (default all; ik always)",
    )  # fmt: skip
    c_export.add_argument(
        "--bake", action="store_true",
        help="fold the robot's parameters into the code as constants (fewer operations; "
        "the functions then ignore their params argument)",
    )  # fmt: skip
    c_export.add_argument(
        "--force", action="store_true",
        help="replace files in --out changed by hand since the export wrote them (else refused)",
    )  # fmt: skip
    add_run_options(c_export, defaults=EXAMPLE_DEFAULTS)  # the example loop's run
    c_export.set_defaults(func=cmd_export_c)

    fmu = commands.add_parser(
        "export-fmu", help="an FMI 2.0 co-simulation FMU of the plant (Modelica, Simulink...)"
    )
    add_robot_options(fmu)
    fmu.add_argument(
        "--inputs", choices=INPUT_KINDS, default="tau",
        help="the FMU's inputs: the motor torques (N m) or voltages (V, tau = K_m V); "
        "default tau",
    )  # fmt: skip
    fmu.add_argument(
        "--K-m", type=float, default=None, metavar="NM_PER_V",
        help=f"motor constant for voltage inputs, N m/V (default {PAPER_MOTOR_CONSTANT:g}; "
        "a parameter of the FMU)",
    )  # fmt: skip
    fmu.add_argument(
        "--out", type=Path, default=DEFAULT_FMU_FILE, metavar="FILE",
        help=f"the FMU file, ending in .fmu (default {DEFAULT_FMU_FILE})",
    )  # fmt: skip
    fmu.set_defaults(func=cmd_export_fmu)


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    """Write the MJCF model of the robot."""
    from ..interop.mjcf import unexported_friction, write_mjcf

    params = robot_params(args)
    writable_file(args.out, example="maryland.xml")
    path = write_mjcf(params, args.out, timestep=args.timestep)
    note = unexported_friction(params)
    if note is not None:
        print(f"note: {note}", file=sys.stderr)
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
    """Write the standalone C99 library, and an example closed loop when the robot has masses."""
    import hashlib

    from ..interop.c_export import example_files, export_c
    from ..outputs.run_folder import RunFolder

    spec = run_spec(args)
    folder = RunFolder(args.out, manifest=EXPORT_RECORD)
    folder.prepare(names=(), force=args.force)  # an unwritable --out: before the work
    params = spec.load_params()
    files = export_c(params, bake=args.bake, functions=args.functions)
    example = params.has_dynamics and {"forward_dynamics", "pid"} <= set(args.functions)
    if example:
        files.update(example_files(*_example_loop(spec, params)))
    # a manifest as a run's folder keeps: the next export replaces these files but refuses,
    # before writing any, one edited by hand since (an example_loop.c made the user's own)
    exported = hashlib.sha256(b"".join(files[name] for name in sorted(files))).hexdigest()[:16]
    folder.commit(files, exported, args.command_line, args.force)
    print(f"maryland export-c: {params.name} -> {args.out}/ ({', '.join(files)})")
    print(f"  build: cc -std=c99 -O2 -Wall -Wextra -Werror -c {args.out}/maryland_export.c")
    if example:
        print(
            f"  example: cd {args.out} && cc -std=c99 -O2 -Wall -Wextra -Werror example_loop.c "
            "maryland_export.c -lm -o example_loop && ./example_loop reference.csv > run.csv"
        )
    elif not params.has_dynamics:
        print(
            f"note: {params.name} has no masses: maryland_default_params holds NAN for them, "
            "so the dynamics return MARYLAND_NOT_FINITE until the caller's struct sets them; "
            "no example loop",
            file=sys.stderr,
        )
    else:
        print("  no example loop: it needs forward_dynamics and pid among --functions")
    return 0


def cmd_export_fmu(args: argparse.Namespace) -> int:
    """Build and write the FMU of the plant, starting at the paper trajectory's start."""
    from ..interop.fmu import DEFAULT_STEP, build_command, export_fmu, platform_binary
    from ..sim.setup.trajectory import paper_trajectory

    out = writable_file(args.out, example="robot.fmu")
    if out.suffix != ".fmu":
        raise OutputError(f"--out {out}: an FMU's file name ends in .fmu")
    if args.inputs == "tau" and args.K_m is not None:
        raise MarylandError("--K-m is the voltage inputs' motor constant: add --inputs voltage")
    given = PAPER_MOTOR_CONSTANT if args.K_m is None else args.K_m
    K_m = None if args.inputs == "tau" else SETTINGS["K_m"].check(given)
    params = robot_params(args)
    p, p_dot, _ = paper_trajectory().evaluate(np.zeros(1))
    data = export_fmu(params, args.inputs, np.hstack([p[0], p_dot[0]]), K_m)
    atomic_write_bytes(out, data)
    folder, _ = platform_binary()
    print(f"maryland export-fmu: {params.name} -> {out} (FMI 2.0 co-simulation, "
          f"{args.inputs} inputs, binaries/{folder}; RK4 step {DEFAULT_STEP:g} s, "
          "a parameter; the communication step is the importer's)")  # fmt: skip
    print(f"  another platform: in the FMU's sources/, {' '.join(build_command())} (with the "
          "platform's suffix: .dylib on macOS), the library into binaries/<platform>/")  # fmt: skip
    return 0


def _example_loop(spec, params):
    """The example's loop and its reference of the run options: the discrete PID with the
    ideal motor, starting on the reference (what example_loop.c implements)."""
    from ..interop.c_export import ExampleLoop
    from ..loop.graph import PID_CONFIG
    from ..sim.execution.inputs import constants_vector, reference_inputs
    from ..sim.setup.settings import require_pid

    if spec.mode is not ControllerMode.DISCRETE:
        raise MarylandError(
            "the example loop runs the exported discrete PID (maryland_pid_step): leave "
            "--mode at discrete, with a --rate"
        )
    run = spec.resolve(params)
    settings = run.settings
    controller = settings.controller
    gains = require_pid(controller.gains, "the C export's example loop")
    if settings.motor.armature is not None:
        raise MarylandError("the example loop's motor is tau = K_m V: leave out --armature")
    if settings.motor.torque_limit < math.inf:
        raise MarylandError(
            "the example loop's driver has no torque limit: leave out --torque-limit"
        )
    if controller.sampling is not None and controller.sampling.noise_std:
        raise MarylandError(
            "the example loop reads its angles from the model, which has no noise (a real "
            "loop's comes from its sensors): leave out --noise-std"
        )
    if any(settings.initial_offset):
        raise MarylandError(
            "the example loop starts on its reference's first point: leave out --initial-offset"
        )
    reference = reference_inputs(run.robot, settings)
    structure = reference.structure
    constants = dict(zip(structure.constants.names, constants_vector(structure, settings),
                         strict=True))  # fmt: skip
    loop = ExampleLoop(
        case=f"{params.name}, {settings.trajectory.name} trajectory, PID gains "
        f"({gains.K_i:.6g}, {gains.K_p:.6g}, {gains.K_d:.6g}) at "
        f"{settings.controller_rate:.12g} Hz, RK4 steps of {settings.dt:g} s",
        step=settings.dt, period_steps=settings.period_steps, K_m=settings.motor.K_m,
        config={name: constants[name] for name in PID_CONFIG.names if name != "period"},
        encoder_counts=int(constants["encoder_counts"]),
        delay_samples=int(constants["delay_samples"]),
    )  # fmt: skip
    inputs = reference.structure.inputs.split(reference.u)
    return loop, reference.t, inputs["theta_ref"], inputs["v_ff"], reference.p_ref
