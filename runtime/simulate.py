"""Closed-loop simulation of a trajectory: one compiled call for the whole run.

`simulate` checks the trajectory for reachability, computes the desired joint
motion with the compiled IK and J, compiles (once per structure, into the
per-user cache) the step of `maryland.runtime.closed_loop`, and runs all steps
with ``mapaccum`` in one call. Fixed-step RK4, default h = 1 ms. The robot
starts at rest on the trajectory's first point.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from maryland.runtime import compiled
from maryland.runtime.closed_loop import LoopStructure, build_step, reference_width
from maryland.runtime.errors import DivergenceError, ParameterError, UnreachableError
from maryland.runtime.fastcall import BufferedFunction
from maryland.runtime.robot import Robot
from maryland.runtime.trajectory import Trajectory
from maryland.runtime.tuning import PAPER_MOTOR_CONSTANT, PIDGains

FEEDFORWARD_MODES = ("none", "gravity", "computed-torque")

#: Refuse runs whose traces would need more memory than this, bytes
#: (override with $MARYLAND_MAX_RUN_BYTES).
DEFAULT_MAX_RUN_BYTES = 4 * 2**30


@dataclass(frozen=True)
class Armature:
    """DC motor armature: resistance (ohm), inductance (H), K_t (N m/A), K_b (V s/rad)."""

    R: float
    L: float
    K_t: float
    K_b: float

    def __post_init__(self) -> None:
        for name, unit in (("R", "ohm"), ("L", "H"), ("K_t", "N m/A"), ("K_b", "V s/rad")):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"armature {name} = {value!r} {unit} must be positive")


@dataclass(frozen=True)
class Motor:
    """tau = K_m V (the paper's ideal motor) or an armature model."""

    K_m: float = PAPER_MOTOR_CONSTANT
    armature: Armature | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.K_m) and self.K_m > 0):
            raise ParameterError(f"K_m = {self.K_m!r} N m/V must be positive")

    def static_voltage(self, tau: np.ndarray, theta1_dot: np.ndarray) -> np.ndarray:
        """Voltage that gives torque ``tau`` at speed ``theta1_dot`` in steady state, V."""
        if self.armature is None:
            return tau / self.K_m
        a = self.armature
        return a.R * tau / a.K_t + a.K_b * theta1_dot


@dataclass(frozen=True)
class Controller:
    """Independent-joint PID on theta1_i.

    Parameters
    ----------
    gains : PIDGains
    mode : {"continuous", "discrete"}
    rate : float, Hz
        Discrete mode only: the sample rate; 1/rate must be a whole number of
        simulation steps.
    derivative_filter : float, s
        Discrete mode: time constant T_f of the derivative filter (0: plain
        backward difference).
    voltage_limit : float, V
        Saturation of the motor voltage (inf: none); the integrator stops
        while saturated (anti-windup).
    feedforward : {"none", "gravity", "computed-torque"}
        Voltage added from the generated inverse dynamics of the reference.
    """

    gains: PIDGains
    mode: str = "continuous"
    rate: float | None = None
    derivative_filter: float = 0.0
    voltage_limit: float = math.inf
    feedforward: str = "none"

    def __post_init__(self) -> None:
        if self.mode not in ("continuous", "discrete"):
            raise ParameterError(f"mode = {self.mode!r}; valid: continuous, discrete")
        if self.mode == "discrete" and not (
            self.rate is not None and math.isfinite(self.rate) and self.rate > 0
        ):
            raise ParameterError(
                f"rate = {self.rate!r} Hz must be positive for a discrete controller"
            )
        if not (math.isfinite(self.derivative_filter) and self.derivative_filter >= 0):
            raise ParameterError(f"derivative_filter = {self.derivative_filter!r} s must be >= 0")
        if not (self.voltage_limit > 0) or math.isnan(self.voltage_limit):
            raise ParameterError(f"voltage_limit = {self.voltage_limit!r} V must be positive")
        if self.feedforward not in FEEDFORWARD_MODES:
            raise ParameterError(
                f"feedforward = {self.feedforward!r}; valid: {', '.join(FEEDFORWARD_MODES)}"
            )


@dataclass
class SimulationResult:
    """Per-step traces of a run (rows: t_0 = 0, ..., t_N = duration), SI units.

    Arrays (N + 1, 3) unless noted: ``p``, ``p_dot``, ``p_ref``, ``theta_ref``,
    ``theta1``, ``error`` (theta_ref - theta1, rad), ``voltage`` (V), ``tau``
    (N m), ``lam`` (N/m); ``t`` and ``residual`` (max |Gamma_i|, m^2) are (N + 1,).
    """

    t: np.ndarray
    p: np.ndarray
    p_dot: np.ndarray
    p_ref: np.ndarray
    theta_ref: np.ndarray
    theta1: np.ndarray
    error: np.ndarray
    voltage: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    residual: np.ndarray
    wall_time: float  # s, of the one compiled call
    settings: dict[str, object] = field(default_factory=dict)

    def metrics(self) -> dict[str, object]:
        """RMS and max joint error per limb, max |V|, max |tau|, max residual, wall time."""
        return run_metrics(self.error, self.voltage, self.tau, self.residual, self.wall_time)


def run_metrics(
    error: np.ndarray, voltage: np.ndarray, tau: np.ndarray, residual: np.ndarray, wall_time: float
) -> dict[str, object]:
    """The metrics of a run from its traces (rows = steps), as in ``metrics.json``."""
    return {
        "rms_error_rad": np.sqrt(np.mean(error**2, axis=0)).tolist(),
        "max_error_rad": np.abs(error).max(axis=0).tolist(),
        "max_abs_voltage_V": float(np.abs(voltage).max()),
        "max_abs_tau_Nm": float(np.abs(tau).max()),
        "max_constraint_residual_m2": float(residual.max()),
        "simulation_call_wall_time_s": wall_time,
        "steps": int(error.shape[0] - 1),
    }


def _c_source(function: ca.Function) -> bytes:
    file_name = f"{function.name()}.c"
    with tempfile.TemporaryDirectory(prefix="maryland-loop-") as scratch:
        generator = ca.CodeGenerator(file_name, {"with_header": False})
        generator.add(function)
        generator.generate(scratch + os.sep)
        return (Path(scratch) / file_name).read_bytes()


def compile_function(function: ca.Function) -> ca.Function:
    """``function`` compiled into the cache (content-addressed by its C), or itself.

    Without a working compiler the SX function is returned and evaluated by
    CasADi's VM (`maryland.runtime.compiled.load_model` has warned once).
    """
    source = _c_source(function)
    folder = compiled.cache_root() / "loops" / hashlib.sha256(source).hexdigest()[:20]
    source_path = folder / f"{function.name()}.c"
    if not source_path.exists():
        compiled.atomic_write_bytes(source_path, source)
    try:
        library = compiled.compile_source(source_path, folder / compiled.LIBRARY_NAME)
    except compiled.CompilerUnavailableError:
        return function
    return ca.external(function.name(), str(library))


#: Steps per compiled chunk: the chunk's loop runs in C (CasADi's VM loop over
#: single steps cost about 30 % more on the paper run); runs are padded to whole
#: chunks (at most STEPS_PER_CHUNK - 1 extra steps, dropped from the results).
STEPS_PER_CHUNK = 256


@functools.cache
def compiled_chunk(structure: LoopStructure, backend: str) -> ca.Function:
    """`STEPS_PER_CHUNK` RK4 steps of ``structure`` (a mapaccum), compiled unless VM.

    ``params`` and ``constants`` are inputs of the chunk, repeated to every
    step inside it, so a run passes them once per chunk rather than per step.
    """
    step = build_step(structure)
    steps = step.mapaccum("closed_loop_steps", STEPS_PER_CHUNK)
    x = ca.MX.sym("x", step.sparsity_in(0))
    u = ca.MX.sym("u", steps.sparsity_in(1))
    params = ca.MX.sym("params", step.sparsity_in(2))
    constants = ca.MX.sym("constants", step.sparsity_in(3))
    x_next, y = steps(
        x, u, ca.repmat(params, 1, STEPS_PER_CHUNK), ca.repmat(constants, 1, STEPS_PER_CHUNK)
    )
    chunk = ca.Function(
        "closed_loop_chunk", [x, u, params, constants], [x_next, y],
        ["x", "u", "params", "constants"], ["x_next", "y"],
    )  # fmt: skip
    return chunk if backend == "casadi-vm" else compile_function(chunk)


@functools.lru_cache(maxsize=2)
def _run_call(structure: LoopStructure, backend: str, chunks: int) -> BufferedFunction:
    """The whole run as one function (``mapaccum`` of the chunk) with bound buffers.

    Cached (the last two run lengths; the buffers hold the whole run): CasADi
    takes ~0.1-0.5 s to build a mapaccum over a long run, the call itself tens
    of ms, so repeated runs of one length reuse it. Not thread-safe: the
    buffers are shared; use one process per concurrent run.
    """
    run = compiled_chunk(structure, backend).mapaccum("closed_loop_run", chunks)
    return BufferedFunction(run)


def _max_run_bytes() -> int:
    text = os.environ.get("MARYLAND_MAX_RUN_BYTES")
    if text is None:
        return DEFAULT_MAX_RUN_BYTES
    try:
        limit = int(text)
    except ValueError:
        limit = 0
    if limit <= 0:
        raise ParameterError(
            f"$MARYLAND_MAX_RUN_BYTES = {text!r} must be a positive whole number of bytes "
            f"(default {DEFAULT_MAX_RUN_BYTES})"
        )
    return limit


def _reference_times(mode: str, t: np.ndarray, h: float) -> np.ndarray:
    """Times at which the reference is needed, shape (N + 1, stages)."""
    if mode == "continuous":
        return np.stack([t, t + h / 2, t + h], axis=1)
    return t[:, None]


@dataclass(frozen=True)
class RunInputs:
    """A validated run's per-step inputs (rows t_0 .. t_N).

    Attributes
    ----------
    structure : LoopStructure
    steps : int
        N.
    t : ndarray, shape (N + 1,), s
    u : ndarray, shape (N + 1, width)
        Reference inputs of each step (`LoopStructure.reference_names`).
    p_ref, theta_ref : ndarray, shape (N + 1, 3), m and rad
        The reference at the step times.
    period_steps : int
        Steps per controller period (1 for the continuous controller).
    """

    structure: LoopStructure
    steps: int
    t: np.ndarray
    u: np.ndarray
    p_ref: np.ndarray
    theta_ref: np.ndarray
    period_steps: int


def run_inputs(
    robot: Robot,
    trajectory: Trajectory,
    controller: Controller,
    motor: Motor,
    dt: float,
    duration: float | None,
) -> RunInputs:
    """Validate a run and compute its per-step inputs (reachability checked here)."""
    robot.params.masses()
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt = {dt!r} s must be a positive finite number")
    duration = trajectory.duration if duration is None else duration
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration = {duration!r} s must be positive")
    steps = round(duration / dt)
    if steps < 1:
        raise ParameterError(f"duration = {duration} s is shorter than one step dt = {dt} s")
    structure = LoopStructure(controller.mode, motor.armature is not None)
    _check_memory(steps, structure)

    t = np.arange(steps + 1) * dt
    stage_times = _reference_times(controller.mode, t, dt)
    p_ref, theta_ref, theta_dot_ref, v_ff = desired_motion(
        robot, trajectory, stage_times.ravel(), controller.feedforward, motor
    )
    stages = stage_times.shape[1]
    if controller.mode == "continuous":
        per_stage = np.concatenate([theta_ref, theta_dot_ref, v_ff], axis=1)  # (rows, 9)
        u = per_stage.reshape(steps + 1, stages * 9)
        period_steps = 1
    else:
        period_steps = _period_steps(controller.rate, dt)
        tick = (np.arange(steps + 1) % period_steps == 0).astype(float)[:, None]
        u = np.concatenate([theta_ref, v_ff, tick], axis=1)
    return RunInputs(
        structure=structure,
        steps=steps,
        t=t,
        u=u,
        p_ref=p_ref.reshape(steps + 1, stages, 3)[:, 0, :].copy(),
        theta_ref=theta_ref.reshape(steps + 1, stages, 3)[:, 0, :].copy(),
        period_steps=period_steps,
    )


def simulate(
    robot: Robot,
    trajectory: Trajectory,
    controller: Controller,
    motor: Motor | None = None,
    dt: float = 1e-3,
    duration: float | None = None,
) -> SimulationResult:
    """Run the closed loop along ``trajectory``; the whole run is one compiled call.

    Parameters
    ----------
    robot : Robot
        Plant parameters (masses needed) and backend.
    trajectory : Sequence
        Desired platform motion; the robot starts at rest on its first point.
    controller : Controller
        PID gains, mode, rate, voltage limit, feedforward.
    motor : Motor, optional
        Default: the paper's tau = K_m V, K_m = 0.99 N m/V.
    dt : float, s
        RK4 step.
    duration : float, s, optional
        Default: the trajectory's duration (afterwards its last point is held at rest).

    Returns
    -------
    SimulationResult
        Per-step traces at t = 0, dt, ..., N dt, and the wall time of the call.

    Raises
    ------
    UnreachableError
        The trajectory leaves the workspace (names the first bad time, the
        point, the limb and the reason).
    ParameterError
        Bad step, duration, controller or motor settings, or a run too long
        for memory (with the estimate).
    DivergenceError
        The state became non-finite (names the time).
    """
    motor = motor or Motor()
    inputs = run_inputs(robot, trajectory, controller, motor, dt, duration)
    structure, steps, u = inputs.structure, inputs.steps, inputs.u
    x0 = initial_state(structure, inputs.p_ref[0])
    constants = constants_vector(structure, controller, motor, dt, inputs.period_steps)
    chunks = -(-(steps + 1) // STEPS_PER_CHUNK)
    backend = "casadi-vm" if robot.backend == "casadi-vm" else "compiled"
    call = _run_call(structure, backend, chunks)
    call.inputs["x"][...] = x0
    call.inputs["u"][: steps + 1] = u
    call.inputs["u"][steps + 1 :] = u[-1]  # padding to whole chunks: held reference
    call.inputs["params"][...] = robot.params.vector()
    call.inputs["constants"][...] = constants
    start = time.perf_counter()
    call()
    wall_time = time.perf_counter() - start

    states = np.vstack([x0[None, :], call.outputs["x_next"][:steps]])
    y = call.outputs["y"][: steps + 1]
    # y stacks LoopStructure.output_names: 3 columns each, the residual last.
    outputs = dict(
        zip(LoopStructure.output_names, np.split(y, [3, 6, 9, 12, 15], axis=1), strict=True)
    )
    result = SimulationResult(
        t=inputs.t,
        p=states[:, 0:3].copy(),
        p_dot=states[:, 3:6].copy(),
        p_ref=inputs.p_ref,
        theta_ref=inputs.theta_ref,
        theta1=outputs["theta1"].copy(),
        error=outputs["error"].copy(),
        voltage=outputs["voltage"].copy(),
        tau=outputs["tau"].copy(),
        lam=outputs["lam"].copy(),
        residual=outputs["residual"][:, 0].copy(),
        wall_time=wall_time,
        settings={
            "params": robot.params.name,
            "trajectory": trajectory.name,
            "dt_s": dt,
            "duration_s": steps * dt,
            "mode": controller.mode,
            "rate_Hz": controller.rate,
            "gains": {
                "K_i": controller.gains.K_i,
                "K_p": controller.gains.K_p,
                "K_d": controller.gains.K_d,
            },
            "voltage_limit_V": controller.voltage_limit,
            "feedforward": controller.feedforward,
            "K_m": motor.K_m,
            "armature": None if motor.armature is None else vars(motor.armature),
            "backend": robot.backend,
        },
    )
    if not np.isfinite(result.p).all():
        bad = int(np.argmax(~np.isfinite(result.p).all(axis=1)))
        raise DivergenceError(
            f"the simulation diverged at t = {inputs.t[bad]:.4f} s (non-finite state): "
            "the gains, the controller rate or the step may be unstable for this robot"
        )
    return result


def desired_motion(
    robot: Robot, trajectory: Trajectory, times: np.ndarray, feedforward: str, motor: Motor
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """p_ref, theta_ref, theta_dot_ref and the feedforward voltage at ``times``, each (N, 3).

    theta_ref from the compiled IK, theta_dot_ref = J p_dot_ref with the
    compiled J, the feedforward from the compiled inverse dynamics.

    Raises
    ------
    UnreachableError
        At the first time the trajectory leaves the workspace.
    """
    p_ref, p_dot_ref, p_ddot_ref = trajectory.evaluate(times)
    theta_ref = _reachable_ik(robot, p_ref, times)[:, :, 0]
    theta_dot_ref = np.einsum("nij,nj->ni", robot.jacobian(p_ref), p_dot_ref)
    v_ff = feedforward_voltage(
        robot, motor, feedforward, p_ref, p_dot_ref, p_ddot_ref, theta_dot_ref
    )
    return p_ref, theta_ref, theta_dot_ref, v_ff


def _check_memory(steps: int, structure: LoopStructure) -> None:
    """Refuse a run whose arrays would not fit, before computing anything."""
    stages = 3 if structure.mode == "continuous" else 1
    floats_per_step = (
        stages * (3 * 3 + 27 + 9 + 9)  # p, p_dot, p_ddot refs; J; theta_ref, theta_dot_ref, v_ff
        + reference_width(structure)  # run inputs (params and constants go per chunk)
        + 3 * len(structure.state_names)
        + 16  # run outputs
        + 30  # the result's copies
    )
    estimate = (steps + 1) * 8 * floats_per_step
    limit = _max_run_bytes()
    if estimate > limit:
        raise ParameterError(
            f"a run of {steps} steps needs about {estimate / 2**30:.1f} GiB for its traces, "
            f"more than the limit {limit / 2**30:.1f} GiB ($MARYLAND_MAX_RUN_BYTES): "
            "shorten the run or enlarge the step"
        )


def _reachable_ik(robot: Robot, p: np.ndarray, times: np.ndarray) -> np.ndarray:
    try:
        return robot.ik(p)
    except UnreachableError as exc:
        if exc.row is None:
            raise
        raise UnreachableError(
            f"the trajectory leaves the workspace at t = {times[exc.row]:.4f} s: "
            f"p = ({', '.join(f'{v:.6g}' for v in p[exc.row])}) m, {exc.reason}",
            point=exc.point,
            limb=exc.limb,
            row=exc.row,
            reason=exc.reason,
        ) from exc


def feedforward_voltage(
    robot: Robot,
    motor: Motor,
    mode: str,
    p: np.ndarray,
    p_dot: np.ndarray,
    p_ddot: np.ndarray,
    theta_dot: np.ndarray,
) -> np.ndarray:
    """Feedforward voltage (V) of ``mode`` along a reference, shape like ``p``.

    ``gravity``: the holding torque at p (inverse dynamics at rest);
    ``computed-torque``: the full inverse dynamics; turned into volts by the
    motor's static inverse (`Motor.static_voltage`).
    """
    if mode == "none":
        return np.zeros_like(p)
    if mode == "gravity":
        tau, _ = robot.inverse_dynamics(p, np.zeros_like(p), np.zeros_like(p))
    else:
        tau, _ = robot.inverse_dynamics(p, p_dot, p_ddot)
    return motor.static_voltage(tau, theta_dot)


def _period_steps(rate: float | None, dt: float) -> int:
    assert rate is not None
    ratio = 1.0 / (rate * dt)
    period_steps = round(ratio)
    if period_steps < 1 or abs(ratio - period_steps) > 1e-9 * ratio:
        raise ParameterError(
            f"rate = {rate} Hz: its period 1/rate = {1 / rate:.6g} s must be a whole number of "
            f"steps dt = {dt} s (e.g. rate = {1 / (dt * max(period_steps, 1)):.6g} Hz)"
        )
    return period_steps


def initial_state(structure: LoopStructure, p0: np.ndarray) -> np.ndarray:
    """At rest on ``p0`` (m), controller memory and currents zero; `state_names` order."""
    parts = {name: np.zeros(3) for name in structure.state_names}
    parts["p"] = p0
    return np.concatenate([parts[name] for name in structure.state_names])


def constants_vector(
    structure: LoopStructure, controller: Controller, motor: Motor, dt: float, period_steps: int
) -> np.ndarray:
    """The ``constants`` input of the step, in `LoopStructure.constant_names` order."""
    values: dict[str, float] = {
        "K_i": controller.gains.K_i,
        "K_p": controller.gains.K_p,
        "K_d": controller.gains.K_d,
        "V_max": controller.voltage_limit,
        "K_m": motor.K_m,
        "h": dt,
        "T": period_steps * dt,
        "T_f": controller.derivative_filter,
    }
    if motor.armature is not None:
        values.update(vars(motor.armature))
    return np.array([values[name] for name in structure.constant_names])
