"""A run's per-step inputs: the desired joint motion, feedforward, state and constants.

`reference_inputs` checks the trajectory for reachability on the run's grid and
computes, with the compiled IK, J and inverse dynamics, what the closed-loop
step reads at each step (`.loop_graph.LoopStructure.reference_names`). It
depends on the geometry (and on the masses when feedforward is on) but not on
the gains or the initial error, so batches share it between variants.
`prepare_run` adds what each run has of its own: the initial state, the
parameter vector and the constants (gains, motor, step).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, UnreachableError
from ..model.params import Params
from ..model.robot import Robot
from .loop_graph import OUTPUT_WIDTH, LoopStructure, reference_width
from .settings import Motor, RunSettings
from .trajectory import Trajectory

#: Refuse runs whose traces would need more memory than this, bytes
#: (override with $MARYLAND_MAX_RUN_BYTES).
DEFAULT_MAX_RUN_BYTES = 4 * 2**30


@dataclass(frozen=True)
class ReferenceInputs:
    """A run's per-step reference inputs (rows t_0 .. t_N).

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
    """

    structure: LoopStructure
    steps: int
    t: np.ndarray
    u: np.ndarray
    p_ref: np.ndarray
    theta_ref: np.ndarray


@dataclass(frozen=True)
class PreparedRun:
    """One run ready for `.executor.execute`.

    Attributes
    ----------
    reference : ReferenceInputs
    x0 : ndarray, shape (n_x,)
        Initial state in `LoopStructure.state_names` order.
    params : ndarray, shape (n_params,)
        The parameter vector (`..model.params.PARAM_NAMES` order).
    constants : ndarray, shape (n_constants,)
        In `LoopStructure.constant_names` order.
    """

    reference: ReferenceInputs
    x0: np.ndarray
    params: np.ndarray
    constants: np.ndarray


def reference_inputs(robot: Robot, settings: RunSettings) -> ReferenceInputs:
    """Check the run and compute its per-step reference inputs.

    Raises
    ------
    MissingDynamicsError
        The robot has no masses.
    UnreachableError
        The trajectory leaves the workspace (names the first bad time, the
        point, the limb and the reason).
    ParameterError
        A run too long for memory (with the estimate).
    """
    robot.params.masses()
    controller, steps, dt = settings.controller, settings.steps, settings.dt
    structure = LoopStructure(controller.mode, settings.motor.armature is not None)
    _check_memory(steps, structure)

    t = np.arange(steps + 1) * dt
    stage_times = _reference_times(controller.mode, t, dt)
    p_ref, theta_ref, theta_dot_ref, v_ff = desired_motion(
        robot, settings.trajectory, stage_times.ravel(), controller.feedforward, settings.motor
    )
    stages = stage_times.shape[1]
    if controller.mode == "continuous":
        per_stage = np.concatenate([theta_ref, theta_dot_ref, v_ff], axis=1)  # (rows, 9)
        u = per_stage.reshape(steps + 1, stages * 9)
    else:
        tick = (np.arange(steps + 1) % settings.period_steps == 0).astype(float)[:, None]
        u = np.concatenate([theta_ref, v_ff, tick], axis=1)
    return ReferenceInputs(
        structure=structure,
        steps=steps,
        t=t,
        u=u,
        p_ref=p_ref.reshape(steps + 1, stages, 3)[:, 0, :].copy(),
        theta_ref=theta_ref.reshape(steps + 1, stages, 3)[:, 0, :].copy(),
    )


def prepare_run(
    reference: ReferenceInputs,
    params: Params,
    settings: RunSettings,
    initial_offset: np.ndarray | None = None,
) -> PreparedRun:
    """The run of ``params`` under ``settings`` on ``reference``.

    ``initial_offset`` (m, shape (3,)) moves the starting point off the
    trajectory's first point; the robot starts at rest there.
    """
    p0 = reference.p_ref[0] if initial_offset is None else reference.p_ref[0] + initial_offset
    return PreparedRun(
        reference=reference,
        x0=initial_state(reference.structure, p0),
        params=params.vector(),
        constants=constants_vector(reference.structure, settings),
    )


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
    motor's static inverse (`.settings.Motor.static_voltage`).
    """
    if mode == "none":
        return np.zeros_like(p)
    if mode == "gravity":
        tau, _ = robot.inverse_dynamics(p, np.zeros_like(p), np.zeros_like(p))
    else:
        tau, _ = robot.inverse_dynamics(p, p_dot, p_ddot)
    return motor.static_voltage(tau, theta_dot)


def initial_state(structure: LoopStructure, p0: np.ndarray) -> np.ndarray:
    """At rest on ``p0`` (m), controller memory and currents zero; `state_names` order."""
    parts = {name: np.zeros(3) for name in structure.state_names}
    parts["p"] = p0
    return np.concatenate([parts[name] for name in structure.state_names])


def constants_vector(structure: LoopStructure, settings: RunSettings) -> np.ndarray:
    """The ``constants`` input of the step, in `LoopStructure.constant_names` order."""
    controller, motor, dt = settings.controller, settings.motor, settings.dt
    values: dict[str, float] = {
        "K_i": controller.gains.K_i,
        "K_p": controller.gains.K_p,
        "K_d": controller.gains.K_d,
        "V_max": controller.voltage_limit,
        "K_m": motor.K_m,
        "h": dt,
        "T": settings.period_steps * dt,
        "T_f": controller.derivative_filter,
    }
    if motor.armature is not None:
        values.update(vars(motor.armature))
    return np.array([values[name] for name in structure.constant_names])


def _reference_times(mode: str, t: np.ndarray, h: float) -> np.ndarray:
    """Times at which the reference is needed, shape (N + 1, stages)."""
    if mode == "continuous":
        return np.stack([t, t + h / 2, t + h], axis=1)
    return t[:, None]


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


def _check_memory(steps: int, structure: LoopStructure) -> None:
    """Refuse a run whose arrays would not fit, before computing anything."""
    stages = 3 if structure.mode == "continuous" else 1
    floats_per_step = (
        stages * (3 * 3 + 27 + 9 + 9)  # p, p_dot, p_ddot refs; J; theta_ref, theta_dot_ref, v_ff
        + reference_width(structure)  # run inputs (params and constants go per chunk)
        + 3 * len(structure.state_names)
        + OUTPUT_WIDTH  # run outputs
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
