"""A run's per-step inputs: the desired joint motion, feedforward, state and constants.

`reference_inputs` checks the trajectory for reachability on the run's grid and
computes, with the compiled IK, J and inverse dynamics, what the closed-loop
step reads at each step (`..loop.structure.LoopStructure.inputs`). It
depends on the geometry (and on the masses when feedforward is on) but not on
the gains or the initial error, so batches share it between variants.
`prepare_run` adds what each run has of its own: the initial state, the
parameter vector and the constants (gains, motor, step).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..choices import Backend, ControllerMode, Feedforward
from ..errors import InputError, MarylandError, ParameterError, UnreachableError
from ..loop.graph import reference_map_name
from ..loop.structure import OUTPUTS, REFERENCE_POINT, STAGE_REFERENCE, LoopStructure
from ..model.params import Params
from ..model.robot import Robot, unreachable_reason
from .run_library import POINT_MAPS, batch_lanes, load_run_library, thread_pool
from .settings import (
    OFFSET_NAMES,
    CoupledGains,
    Motor,
    RunSettings,
    period_steps,
    setting_values,
)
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
        Reference inputs of each step (`LoopStructure.inputs`).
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
class RunBatch:
    """Runs ready for `.executor.execute`: one loop structure, one number of steps.

    Runs share their reference inputs where they can (a Monte Carlo over
    masses has one): ``references`` holds each distinct one once.

    Attributes
    ----------
    references : list of ReferenceInputs
    reference_index : ndarray of int, shape (n,)
        Which reference each run follows.
    x0 : ndarray, shape (n, n_x)
        Initial states (`LoopStructure.state`).
    params : ndarray, shape (n, n_params)
        Parameter vectors (`..model.params.PARAM_NAMES` order).
    constants : ndarray, shape (n, n_constants)
        The step's constants (`LoopStructure.constants`).
    """

    references: list[ReferenceInputs]
    reference_index: np.ndarray
    x0: np.ndarray
    params: np.ndarray
    constants: np.ndarray

    def __post_init__(self) -> None:
        first = self.references[0]
        if any(r.structure != first.structure or r.steps != first.steps for r in self.references):
            raise ValueError("a batch runs one loop structure and one number of steps")

    def __len__(self) -> int:
        return int(self.reference_index.shape[0])

    @property
    def structure(self) -> LoopStructure:
        return self.references[0].structure

    @property
    def steps(self) -> int:
        return self.references[0].steps

    def reference(self, run: int) -> ReferenceInputs:
        """The reference inputs of run ``run``."""
        return self.references[int(self.reference_index[run])]


def reference_inputs(robot: Robot, settings: RunSettings) -> ReferenceInputs:
    """Check the run of ``robot`` and compute its per-step reference inputs.

    With the generated C (`reference_inputs_many`), else (the CasADi VM
    backend, no compiler) with the robot's own IK, J and inverse dynamics.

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
    if robot.backend != Backend.CASADI_VM and load_run_library(1) is not None:
        (reference,) = reference_inputs_many([robot.params], settings, lanes=1)
        if isinstance(reference, Exception):
            raise reference
        return reference
    return _robot_reference(robot, settings)


def _robot_reference(robot: Robot, settings: RunSettings) -> ReferenceInputs:
    """`reference_inputs` with the robot's own IK, J and inverse dynamics."""
    robot.params.masses()
    structure, t, stage_times = _grid(settings)
    p_ref, theta_ref, theta_dot_ref, v_ff = desired_motion(
        robot, settings.trajectory, stage_times.ravel(), settings.controller.feedforward,
        settings.motor,
    )  # fmt: skip
    return _assemble(structure, settings, t, p_ref, theta_ref, theta_dot_ref, v_ff)


def reference_inputs_many(
    params: Sequence[Params], settings: RunSettings, threads: int = 1, lanes: int | None = None
) -> list[ReferenceInputs | MarylandError]:
    """The reference inputs of ``settings`` for each geometry of ``params``, in one map call.

    The task-space reference is evaluated once; the joint reference (IK, J
    p_dot and, with feedforward, the inverse dynamics) of every parameter set
    comes from the generated point map, W sets per call
    (`.run_library.RunLibrary.points`, ``lanes`` as in `.executor.execute`),
    lane groups over ``threads``.

    Returns
    -------
    list
        Per parameter set its `ReferenceInputs`, or the error that set would
        raise alone (no masses, the trajectory leaves its workspace).
    """
    structure, t, stage_times = _grid(settings)
    times = stage_times.ravel()
    p_ref, p_dot_ref, p_ddot_ref = settings.trajectory.evaluate(times)
    points = REFERENCE_POINT.join({"p": p_ref, "p_dot": p_dot_ref, "p_ddot": p_ddot_ref})
    feedforward = settings.controller.feedforward
    results: list[ReferenceInputs | MarylandError | None] = [None] * len(params)
    usable = []
    for k, entry in enumerate(params):
        try:
            entry.masses()
        except MarylandError as exc:
            results[k] = exc
            continue
        usable.append(k)
    library = load_run_library(batch_lanes() if lanes is None else lanes)
    if library is None:  # it warned: the robots' own functions then
        for k in usable:
            try:
                results[k] = _robot_reference(Robot(params[k]), settings)
            except MarylandError as exc:
                results[k] = exc
        return [r for r in results if r is not None]
    name = reference_map_name(feedforward is not Feedforward.NONE)
    groups = [usable[i : i + library.lanes] for i in range(0, len(usable), library.lanes)]

    def joint_reference(group: list[int]) -> tuple[np.ndarray, np.ndarray]:
        return library.points(name, points, np.stack([params[k].vector() for k in group]))

    pool = thread_pool(threads) if threads > 1 and len(groups) > 1 else None
    outputs = list(pool.map(joint_reference, groups) if pool else map(joint_reference, groups))
    for group, (out, first_bad) in zip(groups, outputs, strict=True):
        for slot, k in enumerate(group):
            parts = POINT_MAPS[name].split(out[slot])
            if first_bad[slot] >= 0:
                results[k] = _reference_failure(
                    parts, int(first_bad[slot]), params[k], p_ref, times
                )
                continue
            v_ff = np.zeros_like(p_ref)
            if feedforward is not Feedforward.NONE:
                held = feedforward is Feedforward.GRAVITY
                tau = parts["tau_hold" if held else "tau_computed"]
                v_ff = settings.motor.static_voltage(tau, parts["theta1_dot"])
            results[k] = _assemble(
                structure, settings, t, p_ref, parts["theta1"], parts["theta1_dot"], v_ff
            )
    return [r for r in results if r is not None]


def _grid(settings: RunSettings) -> tuple[LoopStructure, np.ndarray, np.ndarray]:
    """The run's structure, step times (N + 1,) and reference times (N + 1, stages)."""
    structure, steps, dt = settings.structure, settings.steps, settings.dt
    _check_memory(steps, structure)
    t = np.arange(steps + 1) * dt
    return structure, t, _reference_times(structure, t, dt)


def _reference_failure(
    parts: dict[str, np.ndarray], row: int, params: Params, p: np.ndarray, times: np.ndarray
) -> MarylandError:
    """The error of reference point ``row``, which the point map found unreachable or not
    finite."""
    point = ", ".join(f"{v:.6g}" for v in p[row])
    reach = parts["reach"][row]  # per limb (cos theta3, cos theta2)
    for limb in (1, 2, 3):
        cos_theta3, cos_theta2 = reach[2 * limb - 2 : 2 * limb]
        reason = unreachable_reason(limb, cos_theta3, cos_theta2, params.b)
        if reason is not None:
            return UnreachableError(
                f"the trajectory leaves the workspace at t = {times[row]:.4f} s: "
                f"p = ({point}) m, {reason}",
                point=tuple(float(x) for x in p[row]),
                limb=limb,
                row=row,
                reason=reason,
            )
    return InputError(
        f"the joint reference is not finite at t = {times[row]:.4f} s, p = ({point}) m: "
        "a singular configuration"
    )


def _assemble(
    structure: LoopStructure,
    settings: RunSettings,
    t: np.ndarray,
    p_ref: np.ndarray,
    theta_ref: np.ndarray,
    theta_dot_ref: np.ndarray,
    v_ff: np.ndarray,
) -> ReferenceInputs:
    """The per-step inputs from the reference at every stage time (rows (N + 1) * stages)."""
    steps, stages = settings.steps, structure.stages
    at_stage = {
        "theta_ref": theta_ref.reshape(steps + 1, len(stages), 3),
        "theta_dot_ref": theta_dot_ref.reshape(steps + 1, len(stages), 3),
        "v_ff": v_ff.reshape(steps + 1, len(stages), 3),
    }
    p_start = p_ref.reshape(steps + 1, len(stages), 3)[:, 0, :]
    if structure.mode is ControllerMode.CONTINUOUS:
        parts = {
            f"{name}_{stage}": at_stage[name][:, s, :]
            for s, stage in enumerate(stages)
            for name in STAGE_REFERENCE.names
        }
    else:
        tick = (np.arange(steps + 1) % settings.period_steps == 0).astype(float)[:, None]
        parts = {"theta_ref": at_stage["theta_ref"][:, 0], "v_ff": at_stage["v_ff"][:, 0],
                 "tick": tick}  # fmt: skip
    u = structure.inputs.join({**parts, "p_ref": p_start})
    return ReferenceInputs(
        structure=structure,
        steps=steps,
        t=t,
        u=u,
        p_ref=p_start.copy(),
        theta_ref=at_stage["theta_ref"][:, 0, :].copy(),
    )


def prepare_batch(
    references: list[ReferenceInputs],
    reference_index: np.ndarray,
    params: np.ndarray,
    settings: RunSettings,
    overrides: Mapping[str, np.ndarray] | None = None,
    initial_velocity: np.ndarray | None = None,
) -> RunBatch:
    """Runs of the parameter vectors ``params`` (n, n_params) under ``settings``.

    Parameters
    ----------
    references, reference_index
        The distinct reference inputs and which one each run follows, (n,).
    overrides : dict of str to ndarray, shape (n,), optional
        Per run, settings by name (`.settings.ROW_SETTINGS`) instead of
        ``settings``' own: the step's constants of the same names, the
        controller's period from ``rate``, the start from the offsets
        (``trajectory_scale`` is the references' business).
    initial_velocity : ndarray, shape (n, 3), m/s, optional
        The runs start at rest unless given.
    """
    overrides = overrides or {}
    reference_index = np.asarray(reference_index, dtype=int)
    count = reference_index.shape[0]
    structure = references[0].structure
    starts = np.stack([r.p_ref[0] for r in references])[reference_index]
    offsets = np.column_stack([
        overrides.get(name, np.full(count, value))
        for name, value in zip(OFFSET_NAMES, settings.initial_offset, strict=True)
    ])  # fmt: skip
    constants = np.tile(constants_vector(structure, settings), (count, 1))
    layout = structure.constants
    for name, column in overrides.items():
        if name in layout:
            constants[:, layout[name]] = np.asarray(column, dtype=float)[:, None]
    if "rate" in overrides:
        steps = [period_steps(float(rate), settings.dt)[0] for rate in overrides["rate"]]
        constants[:, layout["period"]] = (np.array(steps) * settings.dt)[:, None]
    return RunBatch(
        references=references,
        reference_index=reference_index,
        x0=initial_states(structure, starts + offsets, initial_velocity),
        params=np.ascontiguousarray(params, dtype=float),
        constants=constants,
    )


def prepare_run(
    reference: ReferenceInputs,
    params: Params,
    settings: RunSettings,
    initial_velocity: np.ndarray | None = None,
) -> RunBatch:
    """The run of ``params`` under ``settings`` on ``reference``: a batch of one, at rest
    on the first point (moved by the settings' offset) unless ``initial_velocity`` (m/s,
    shape (3,)) is given."""
    return prepare_batch(
        [reference], np.zeros(1, dtype=int), params.vector()[None, :], settings,
        initial_velocity=None if initial_velocity is None else np.asarray(initial_velocity)[None],
    )  # fmt: skip


def desired_motion(
    robot: Robot,
    trajectory: Trajectory,
    times: np.ndarray,
    feedforward: Feedforward,
    motor: Motor,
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
    mode: Feedforward,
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
    if mode is Feedforward.NONE:
        return np.zeros_like(p)
    if mode is Feedforward.GRAVITY:
        tau, _ = robot.inverse_dynamics(p, np.zeros_like(p), np.zeros_like(p))
    else:
        tau, _ = robot.inverse_dynamics(p, p_dot, p_ddot)
    return motor.static_voltage(tau, theta_dot)


def initial_states(
    structure: LoopStructure, p0: np.ndarray, p_dot0: np.ndarray | None = None
) -> np.ndarray:
    """States (n, n_x) on ``p0`` (n, 3) m, at rest unless ``p_dot0`` (n, 3) m/s is given,
    controller memory and currents zero (`LoopStructure.state`)."""
    p0 = np.atleast_2d(p0)
    blocks = {name: np.zeros_like(p0, dtype=float) for name in structure.state.names}
    blocks["p"] = p0
    if p_dot0 is not None:
        blocks["p_dot"] = np.broadcast_to(p_dot0, p0.shape)
    return structure.state.join(blocks)


def constants_vector(structure: LoopStructure, settings: RunSettings) -> np.ndarray:
    """The step's constants (`LoopStructure.constants`) of ``settings``, by name."""
    values: dict[str, float] = {
        **setting_values(settings),
        "dt": settings.dt,
        "period": settings.period_steps * settings.dt,
    }
    gains = settings.controller.gains
    if isinstance(gains, CoupledGains):
        entries = np.concatenate([matrix.ravel() for matrix in gains.matrices()])
        values.update(zip(structure.gains.names, entries.tolist(), strict=True))
    return np.array([values[name] for name in structure.constants.names])


def _reference_times(structure: LoopStructure, t: np.ndarray, h: float) -> np.ndarray:
    """Times at which the reference is needed, shape (N + 1, stages)."""
    if structure.mode is ControllerMode.CONTINUOUS:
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
    stages = len(structure.stages)
    floats_per_step = (
        stages * (3 * 3 + 27 + 9 + 9)  # p, p_dot, p_ddot refs; J; theta_ref, theta_dot_ref, v_ff
        + structure.inputs.width  # run inputs (params and constants go per chunk)
        + structure.state.width
        + OUTPUTS.width  # run outputs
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
