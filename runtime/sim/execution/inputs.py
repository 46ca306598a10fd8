"""A run's per-step inputs: the desired joint motion, feedforward, state and constants.

`reference_inputs` checks the trajectory for reachability on the run's grid and
computes, with the compiled IK, J and inverse dynamics, what the closed-loop
step reads at each step (`...loop.structure.LoopStructure.inputs`). It
depends on the geometry (and on the masses when feedforward is on) but not on
the gains or the initial error, so batches share it between variants.
`prepare_run` adds what each run has of its own: the initial state, the
parameter vector and the constants (gains, motor, step).

A single run's reference is kept by value (`REFERENCES`: the trajectory's
``cache_key``, the geometry, the step, the grid, the controller's sampling
and, with feedforward, the masses and the motor), so that a repeated run, an
optimiser's or a notebook's, pays only for its compiled call. Its arrays are
read-only: the runs share them.
"""

from __future__ import annotations

import itertools
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...choices import Backend, ControllerMode, Feedforward
from ...errors import InputError, MarylandError, ParameterError, UnreachableError
from ...loop.graph import PID_CONFIG, pid_start, reference_map_name
from ...loop.layout import Layout
from ...loop.settings import CoupledGains, Motor
from ...loop.structure import OUTPUTS, REFERENCE_POINT, STAGE_REFERENCE, LoopStructure
from ...model.params import KINEMATIC_ENTRIES, Params
from ...model.robot import Robot, unreachable_reason
from ..setup.settings import OFFSET_NAMES, RunSettings, held, period_steps
from ..setup.trajectory import Trajectory, checked_motion, value_key
from .noise import noise_inputs
from .whole_run_c import POINT_MAPS, RunLibrary, batch_lanes, load_run_library, thread_pool

#: Refuse runs whose traces would need more memory than this, bytes
#: (override with $MARYLAND_MAX_RUN_BYTES).
DEFAULT_MAX_RUN_BYTES = 4 * 2**30
#: The single runs' references kept for a repeated run, bytes at most (the paper run's
#: is about 5 MB).
REFERENCE_CACHE_BYTES = 64 * 2**20
#: Points a thread of a single geometry's point map takes at least (fewer: one thread).
POINTS_PER_THREAD = 8192
#: The blocks of `...loop.structure.STAGE_REFERENCE` that the point map gives as they
#: are, by the map's names.
MAP_OF_STAGE = {"theta_ref": "theta1", "theta_dot_ref": "theta1_dot"}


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

    The arrays are read-only (runs share them); ``p_ref`` and ``theta_ref`` are
    views of ``u``'s columns.
    """

    structure: LoopStructure
    steps: int
    t: np.ndarray
    u: np.ndarray
    p_ref: np.ndarray
    theta_ref: np.ndarray

    @property
    def nbytes(self) -> int:
        """The arrays' size, bytes (``p_ref`` and ``theta_ref`` are views of ``u``)."""
        return self.t.nbytes + self.u.nbytes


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
        Parameter vectors (`...model.params.PARAM_NAMES` order).
    constants : ndarray, shape (n, n_constants)
        The step's constants (`LoopStructure.constants`).
    seeds : ndarray of int, shape (n,)
        Each run's noise seed (`.noise`; read where its ``noise_std`` is not 0).
    """

    references: list[ReferenceInputs]
    reference_index: np.ndarray
    x0: np.ndarray
    params: np.ndarray
    constants: np.ndarray
    seeds: np.ndarray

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

    def noisy(self, runs: np.ndarray) -> bool:
        """Whether any of ``runs`` (indices) measures with noise."""
        layout = self.structure.constants
        return "noise_std" in layout and bool(self.constants[runs, layout["noise_std"]].any())

    def inputs(self, run: int, out: np.ndarray | None = None) -> np.ndarray:
        """Run ``run``'s per-step inputs (N + 1, n_u) with its own noise draws in the
        ``noise`` block where it measures with noise (`.noise.noise_inputs`; the whole-run
        C makes them in its loop instead): written into ``out`` if given, else the shared
        read-only reference where the run has no noise, or a copy of it."""
        u = self.reference(run).u
        noisy = self.noisy(np.array([run]))
        if out is None and not noisy:
            return u
        if out is None:
            out = np.array(u)
        else:
            out[...] = u
        if noisy:
            ticks = u[:, self.structure.inputs["tick"]][:, 0] != 0
            out[:, self.structure.inputs["noise"]] = noise_inputs(int(self.seeds[run]), ticks)
        return out


class ReferenceCache:
    """Reference inputs by value, the most recently used kept up to a size (thread-safe).

    Parameters
    ----------
    max_bytes : int
        The entries' arrays together at most; the least recently used go first.
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._entries: OrderedDict[Hashable, ReferenceInputs] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> ReferenceInputs | None:
        with self._lock:
            found = self._entries.get(key)
            if found is not None:
                self._entries.move_to_end(key)
            return found

    def put(self, key: Hashable, reference: ReferenceInputs) -> None:
        size = reference.nbytes
        with self._lock:
            if size > self.max_bytes or key in self._entries:
                return
            self._entries[key] = reference
            self._bytes += size
            while self._bytes > self.max_bytes:
                _, dropped = self._entries.popitem(last=False)
                self._bytes -= dropped.nbytes

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
            self._bytes = 0

    def __len__(self) -> int:
        return len(self._entries)


#: The single runs' references (`reference_inputs`).
REFERENCES = ReferenceCache(REFERENCE_CACHE_BYTES)


def reference_key(params: Params, settings: RunSettings, source: str) -> Hashable | None:
    """What a run's reference depends on, as a hashable value, or None where the
    trajectory has no ``cache_key`` (a custom one: never cached). ``source`` names what
    computes it (the generated point map, or a robot backend's functions)."""
    trajectory = value_key(settings.trajectory)
    if trajectory is None:
        return None
    controller, vector = settings.controller, params.vector()
    feedforward = controller.feedforward is not Feedforward.NONE
    entries = vector if feedforward else vector[list(KINEMATIC_ENTRIES)]
    motor = settings.motor if feedforward else None
    grid = (settings.dt, settings.steps, settings.structure, settings.period_steps)
    return (source, trajectory, entries.tobytes(), grid, controller.feedforward, motor)


def reference_inputs(robot: Robot, settings: RunSettings) -> ReferenceInputs:
    """Check the run of ``robot`` and compute its per-step reference inputs, or take them
    from `REFERENCES` when the same reference was computed before.

    With the generated C, the point map runs W points a call (the batches'
    build, so a point's numbers are a batch's), its points split over the
    cores, else (the CasADi VM backend, no compiler) with the robot's own IK,
    J and inverse dynamics.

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
    _check_memory(settings.steps, settings.structure)  # the run's traces, cached or not
    library = reference_library(robot)
    source = str(robot.backend) if library is None else f"generated, {library.path.parent.name}"
    key = reference_key(robot.params, settings, source)  # the build: its numbers
    cached = None if key is None else REFERENCES.get(key)
    if cached is not None:
        return cached
    robot.params.masses()
    if library is not None:
        computed = _generated_reference(library, robot.params, settings, os.cpu_count() or 1)
    else:
        computed = _robot_reference(robot, settings)
    if key is not None:
        REFERENCES.put(key, computed)
    return computed


def reference_library(robot: Robot) -> RunLibrary | None:
    """The build whose point map computes ``robot``'s references (the batches' lanes), or
    None: then `reference_inputs` calls the robot's own functions."""
    return None if robot.backend == Backend.CASADI_VM else load_run_library(batch_lanes())


def _robot_reference(robot: Robot, settings: RunSettings) -> ReferenceInputs:
    """`reference_inputs` with the robot's own IK, J and inverse dynamics (its masses
    checked by the caller)."""
    structure, t = _grid(settings)
    filled = _Filled.empty(structure, t)
    stage_times = _reference_times(structure, t, settings.dt)
    p_ref, theta_ref, theta_dot_ref, v_ff = desired_motion(
        robot, settings.trajectory, stage_times.ravel(), settings.controller.feedforward,
        settings.motor,
    )  # fmt: skip
    stages = len(structure.stages)
    reference = {
        stage: {name: values.reshape(-1, stages, 3)[:, s]
                for name, values in (("theta_ref", theta_ref), ("theta_dot_ref", theta_dot_ref),
                                     ("v_ff", v_ff))}
        for s, stage in enumerate(structure.stages)
    }  # fmt: skip
    filled.fill(settings, p_ref.reshape(-1, stages, 3)[:, 0], reference)
    return filled.done(settings)


def _generated_reference(
    library: RunLibrary, params: Params, settings: RunSettings, threads: int
) -> ReferenceInputs:
    """One geometry's reference from the generated point map, W points a call (the
    library's lanes), the points in stretches over ``threads`` (ctypes releases the GIL).

    The map writes each stage's joint reference (`MAP_OF_STAGE`) straight into the run's
    rows of inputs where the stage's points are the rows' own (`_direct_block`), and keeps
    its whole outputs only where they are read after: the ends of the continuous steps
    that are not the next step's start, and the torques a feedforward turns into volts.
    A point out of reach: the generic path (`_MappedStages`) names it."""
    structure, t = _grid(settings)
    feedforward = settings.controller.feedforward is not Feedforward.NONE
    name = reference_map_name(feedforward, not params.friction.is_zero)
    layout, vector = POINT_MAPS[name], np.ascontiguousarray(params.vector())
    blocks, repeated = _stage_blocks(structure, t, settings.dt)
    points = _stage_points(settings.trajectory, blocks)
    filled = _Filled.empty(structure, t)
    rows, n = len(t), points.shape[1]
    stages = structure.stages
    aligned = stages[:2] if structure.mode is ControllerMode.CONTINUOUS else stages
    starts = [s * rows for s in range(len(aligned) + 1)] + [n]
    targets = [filled.u[:, _direct_block(structure, layout, stage)] for stage in aligned]
    out = np.empty((n, layout.width))  # its pages touched only where written
    count = max(1, min(threads, n // POINTS_PER_THREAD))
    stretches: list[tuple[slice, np.ndarray | None, bool]] = []
    for (first, last), into in zip(itertools.pairwise(starts), [*targets, None], strict=True):
        bounds = np.linspace(first, last, count + 1).astype(int)
        for start, stop in itertools.pairwise(bounds):
            if stop > start:
                part = None if into is None else into[start - first : stop - first]
                stretches.append((slice(start, stop), part, feedforward or into is None))

    def stretch(k: int) -> bool:
        """Whether stretch ``k`` has a point out of reach or not finite."""
        at, into, keep = stretches[k]
        kept = out[at] if keep else None
        return library.points_along(name, points[:, at], vector, kept, into) >= 0

    pool = thread_pool(count) if count > 1 else None
    if any(list(pool.map(stretch, range(len(stretches))) if pool else
                map(stretch, range(len(stretches))))):  # fmt: skip

        def every_output(every: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            whole = np.empty((every.shape[1], layout.width))
            first_bad = library.points_along(name, every, vector, whole)
            return whole[None], np.array([first_bad])

        # the same function then names the earliest bad time, from all its outputs
        raise _MappedStages.of(settings, structure, t, layout, every_output).failure(0, params)
    reference: dict[str, dict[str, np.ndarray | None]] = {
        stage: dict.fromkeys(STAGE_REFERENCE.names) for stage in stages
    }
    for s, stage in enumerate(aligned):  # (the torques are in `out` only with feedforward)
        parts = layout.split(out[starts[s] : starts[s + 1]])
        reference[stage]["v_ff"] = _feedforward_voltage(settings, parts)
    filled.fill(settings, points[REFERENCE_POINT["p"], :rows].T, reference)
    if structure.mode is ControllerMode.CONTINUOUS:
        _fill_step_ends(filled.u, settings, layout, out[starts[-2] :], repeated)
    return filled.done(settings)


def _fill_step_ends(
    u: np.ndarray,
    settings: RunSettings,
    layout: Layout,
    ends: np.ndarray,
    repeated: np.ndarray,
) -> None:
    """The joint reference at the ends of a continuous run's steps in its inputs ``u``:
    the next step's start, then, where the end is not the next step's start
    (``repeated`` False), the point map's outputs ``ends`` (``layout``'s, one row each)."""
    structure = settings.structure
    start, end = structure.stages[0], structure.stages[-1]
    own, inputs = np.flatnonzero(~repeated), structure.inputs
    direct = _direct_block(structure, layout, end)
    columns = [(direct, _direct_block(structure, layout, start)),
               (inputs[_input_name(structure, "v_ff", end)],
                inputs[_input_name(structure, "v_ff", start)])]  # fmt: skip
    values = [ends[:, : direct.stop - direct.start],
              _feedforward_voltage(settings, layout.split(ends))]  # fmt: skip
    for (at_end, at_start), value in zip(columns, values, strict=True):
        if value is not None:  # (None: no feedforward, zero at both ends)
            u[:-1, at_end] = u[1:, at_start]  # whole blocks: cheaper than picking the rows
            u[own, at_end] = value


def _direct_block(structure: LoopStructure, layout: Layout, stage: str) -> slice:
    """The columns of ``structure``'s inputs that the point map's first outputs (``layout``)
    fill for ``stage`` as they are: every `MAP_OF_STAGE` block the inputs have, in order,
    side by side in both (checked: a reordered layout is a bug, not a slower path)."""
    inputs = structure.inputs
    start = inputs[_input_name(structure, "theta_ref", stage)].start
    width = 0
    for stage_name, map_name in MAP_OF_STAGE.items():
        input_name = _input_name(structure, stage_name, stage)
        if input_name not in inputs:
            continue
        if inputs[input_name].start != start + width or layout[map_name].start != width:
            raise ValueError(
                f"the point map's {map_name} and the inputs' {input_name} are not at the same "
                "place after the blocks before them: the map cannot fill the inputs directly"
            )
        width = inputs[input_name].stop - start
    return slice(start, start + width)


def _input_name(structure: LoopStructure, name: str, stage: str) -> str:
    """The name among ``structure``'s inputs of `STAGE_REFERENCE` block ``name`` at ``stage``
    (a discrete controller reads one stage: its names are the blocks')."""
    return f"{name}_{stage}" if structure.mode is ControllerMode.CONTINUOUS else name


def reference_inputs_many(
    params: Sequence[Params], settings: RunSettings, threads: int = 1, lanes: int | None = None
) -> list[ReferenceInputs | MarylandError]:
    """The reference inputs of ``settings`` for each geometry of ``params``, in one map call.

    The task-space reference is evaluated once; the joint reference (IK, J
    p_dot and, with feedforward, the inverse dynamics) of every parameter set
    comes from the generated point map, W sets per call
    (`.whole_run_c.RunLibrary.points`, ``lanes`` as in `.executor.execute`),
    lane groups over ``threads``.

    Returns
    -------
    list
        Per parameter set its `ReferenceInputs`, or the error that set would
        raise alone (no masses, the trajectory leaves its workspace).
    """
    structure, t = _grid(settings)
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
    feedforward = settings.controller.feedforward is not Feedforward.NONE
    # A feedforward's map reads the dynamics: the parameter sets with frictionless joints
    # in lane groups of their own, in its frictionless specialisation (as a single run's)
    frictional = {k: not (feedforward and params[k].friction.is_zero) for k in usable}
    groups = [
        (friction, members[i : i + library.lanes])
        for friction in (False, True)
        for members in [[k for k in usable if frictional[k] is friction]]
        for i in range(0, len(members), library.lanes)
    ]

    points = _stage_points(settings.trajectory, _stage_blocks(structure, t, settings.dt)[0])
    point_rows = np.ascontiguousarray(points.T)  # as the parameter-set-lanes map reads them

    def joint_reference(kind_and_group: tuple[bool, list[int]]) -> _MappedStages:
        friction, group = kind_and_group
        name = reference_map_name(feedforward, friction)
        vectors = np.stack([params[k].vector() for k in group])
        return _MappedStages.of(
            settings, structure, t, POINT_MAPS[name],
            lambda _: library.points(name, point_rows, vectors), points,
        )  # fmt: skip

    pool = thread_pool(threads) if threads > 1 and len(groups) > 1 else None
    mapped = list(pool.map(joint_reference, groups) if pool else map(joint_reference, groups))
    for (_, group), stages in zip(groups, mapped, strict=True):
        for slot, k in enumerate(group):
            if stages.first_bad[slot] >= 0:
                results[k] = stages.failure(slot, params[k])
                continue
            filled = _Filled.empty(structure, t)
            filled.fill(settings, stages.p_ref, stages.reference(settings, slot))
            results[k] = filled.done(settings)
    return [r for r in results if r is not None]


@dataclass(frozen=True)
class _MappedStages:
    """The point map's outputs at the stage times of some steps, each stage's rows in step
    order.

    A continuous run's reference at the end of step k (t_k + h) is the one at the start
    of step k + 1 wherever the two times are the same float (about two steps in three):
    those points are mapped once.

    Attributes
    ----------
    layout : Layout
        The map's outputs (`.whole_run_c.POINT_MAPS`).
    p_ref : ndarray, shape (m, 3)
        The task-space reference at the steps' starts.
    stages : dict of str to ndarray, shape (L, m, n_out)
        Per stage (`...loop.structure.STAGES`), the map's outputs for each of its L
        parameter sets.
    times, points, out, first_bad
        What was mapped: times (n,), points (n, 9), outputs (L, n, n_out), and per
        parameter set the first point out of reach or not finite (-1: none).
    """

    layout: Layout
    p_ref: np.ndarray
    stages: dict[str, np.ndarray]
    times: np.ndarray
    points: np.ndarray
    out: np.ndarray
    first_bad: np.ndarray

    @classmethod
    def of(
        cls,
        settings: RunSettings,
        structure: LoopStructure,
        t: np.ndarray,
        layout: Layout,
        map_points: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
        points: np.ndarray | None = None,
    ) -> _MappedStages:
        """The stage times of steps ``t`` mapped by ``map_points``: (n_point, n) points,
        entry-major (`_stage_points`, or ``points`` where the caller has them already) ->
        ((L, n, n_out) outputs, (L,) first bad points)."""
        m = len(t)
        blocks, repeated = _stage_blocks(structure, t, settings.dt)
        if points is None:
            points = _stage_points(settings.trajectory, blocks)
        out, first_bad = map_points(points)
        stages = {structure.stages[0]: out[:, :m]}
        if structure.mode is ControllerMode.CONTINUOUS:
            end = np.empty_like(out[:, :m])
            end[:, repeated] = out[:, 1:m][:, repeated[:-1]]
            end[:, ~repeated] = out[:, 2 * m :]
            stages.update({structure.stages[1]: out[:, m : 2 * m], structure.stages[2]: end})
        times = np.concatenate(blocks)
        return cls(layout, points[:3, :m].T, stages, times, points.T, out, first_bad)

    def reference(self, settings: RunSettings, slot: int) -> dict:
        """Parameter set ``slot``'s joint reference per stage: theta_ref, theta_dot_ref and
        the feedforward voltage, each (m, 3)."""
        reference = {}
        for stage, out in self.stages.items():
            parts = self.layout.split(out[slot])
            reference[stage] = {name: parts[map_name] for name, map_name in MAP_OF_STAGE.items()}
            reference[stage]["v_ff"] = _feedforward_voltage(settings, parts)
        return reference

    def failure(self, slot: int, params: Params) -> MarylandError:
        """Parameter set ``slot``'s error at the earliest point out of reach or not finite."""
        out = self.out[slot]
        parts = self.layout.split(out)
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(out).all(axis=1) | ~(np.abs(parts["reach"]) <= 1.0).all(axis=1)
        row = int(np.flatnonzero(bad)[np.argmin(self.times[bad])])
        return _reference_failure(parts, row, params, self.points[:, :3], self.times)


def _stage_blocks(
    structure: LoopStructure, t: np.ndarray, h: float
) -> tuple[list[np.ndarray], np.ndarray]:
    """The times of steps ``t`` at which each stage needs the reference, a block per stage,
    and which steps end where the next starts, (N + 1,) bool: a continuous run's end of
    step k (t_k + h) is the start of step k + 1 wherever the two times are the same float
    (about two steps in three), and those are not in the last block."""
    stage_times = _reference_times(structure, t, h)
    blocks = [stage_times[:, s] for s in range(stage_times.shape[1])]
    repeated = np.zeros(len(t), dtype=bool)
    if structure.mode is ControllerMode.CONTINUOUS:
        repeated[:-1] = stage_times[:-1, 2] == stage_times[1:, 0]  # the same float
        blocks[2] = blocks[2][~repeated]
    return blocks, repeated


def _stage_points(trajectory: Trajectory, blocks: list[np.ndarray]) -> np.ndarray:
    """The task-space reference at the times of ``blocks`` (each in order), one after the
    other: (n_point, n), entry-major (`...loop.structure.REFERENCE_POINT`'s entries, a row
    each, as the one-geometry point map reads them), written in place where the trajectory
    can (`..setup.trajectory.Sequence.evaluate_into`: its (3, N) rows then copy whole)."""
    points = np.empty((REFERENCE_POINT.width, sum(len(b) for b in blocks)))
    into = getattr(trajectory, "evaluate_into", None)
    start = 0
    for times in blocks:
        rows = points[:, start : start + len(times)].T  # (N, n_point) view
        start += len(times)
        if into is not None:
            into(times, *(rows[:, REFERENCE_POINT[name]] for name in REFERENCE_POINT.names))
        else:
            motion = dict(
                zip(REFERENCE_POINT.names, checked_motion(trajectory, times), strict=True)
            )
            REFERENCE_POINT.join(motion, out=rows)
    return points


def _feedforward_voltage(settings: RunSettings, parts: dict[str, np.ndarray]) -> np.ndarray | None:
    """The feedforward voltage of the point map's outputs ``parts``, (n, 3) V, or None
    without feedforward (the zeros `_Filled` starts from)."""
    feedforward = settings.controller.feedforward
    if feedforward is Feedforward.NONE:
        return None
    tau = parts["tau_hold" if feedforward is Feedforward.GRAVITY else "tau_computed"]
    return settings.motor.static_voltage(tau, parts["theta1_dot"])


def _grid(settings: RunSettings) -> tuple[LoopStructure, np.ndarray]:
    """The run's structure and step times (N + 1,), s (refused when too long for memory)."""
    structure, steps, dt = settings.structure, settings.steps, settings.dt
    _check_memory(steps, structure)
    return structure, np.arange(steps + 1) * dt


def _reference_failure(
    parts: dict[str, np.ndarray], row: int, params: Params, p: np.ndarray, times: np.ndarray
) -> MarylandError:
    """The error of reference point ``row``, which the point map found unreachable or not
    finite."""
    point = ", ".join(f"{v:.6g}" for v in p[row])
    reach = parts["reach"][row]  # per limb (cos theta3, cos theta2)
    for limb in (1, 2, 3):
        cos_theta3, cos_theta2 = reach[2 * limb - 2 : 2 * limb]
        reason = unreachable_reason(limb, cos_theta3, cos_theta2, params.b[limb - 1])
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


@dataclass(frozen=True)
class _Filled:
    """A run's reference inputs being filled in."""

    structure: LoopStructure
    t: np.ndarray
    u: np.ndarray

    @classmethod
    def empty(cls, structure: LoopStructure, t: np.ndarray) -> _Filled:
        # zeros: what a block left None means (calloc: fresh pages need no clearing)
        return cls(structure, t, np.zeros((len(t), structure.inputs.width)))

    def fill(
        self,
        settings: RunSettings,
        p_ref: np.ndarray,
        reference: Mapping[str, Mapping[str, np.ndarray | None]],
    ) -> None:
        """The steps from the task-space reference at their starts (N + 1, 3) and, per stage,
        the joint reference (`...loop.structure.STAGE_REFERENCE`'s blocks, each (N + 1, 3); None:
        left as it is, zero unless written before), by the names of `LoopStructure.inputs`."""
        structure = self.structure
        if structure.mode is ControllerMode.CONTINUOUS:
            parts: dict[str, np.ndarray | None] = {
                _input_name(structure, name, stage): value
                for stage in structure.stages
                for name, value in reference[stage].items()
            }
        else:  # the sampled reference (its rate is the controller's filtered difference)
            start = reference[structure.stages[0]]
            steps = np.arange(len(self.t))
            tick = (steps % settings.period_steps == 0).astype(float)[:, None]
            parts = {"theta_ref": start["theta_ref"], "v_ff": start["v_ff"], "tick": tick}
        parts["p_ref"] = p_ref
        inputs = structure.inputs
        for name, value in parts.items():
            if value is not None:
                self.u[:, inputs[name]] = value

    def done(self, settings: RunSettings) -> ReferenceInputs:
        """The filled inputs, read-only: the runs that follow share them."""
        for array in (self.t, self.u):
            array.flags.writeable = False
        inputs, start = self.structure.inputs, self.structure.stages[0]
        return ReferenceInputs(
            self.structure, settings.steps, self.t, self.u, self.u[:, inputs["p_ref"]],
            self.u[:, inputs[_input_name(self.structure, "theta_ref", start)]],
        )  # fmt: skip


def prepare_batch(
    references: list[ReferenceInputs],
    reference_index: np.ndarray,
    params: np.ndarray,
    settings: RunSettings,
    overrides: Mapping[str, np.ndarray] | None = None,
    initial_velocity: np.ndarray | None = None,
    seeds: np.ndarray | None = None,
) -> RunBatch:
    """Runs of the parameter vectors ``params`` (n, n_params) under ``settings``.

    Parameters
    ----------
    references, reference_index
        The distinct reference inputs and which one each run follows, (n,).
    overrides : dict of str to ndarray, shape (n,), optional
        Per run, settings by name (`..setup.settings.ROW_SETTINGS`) instead of
        ``settings``' own: the step's constants of the same names, the
        controller's period from ``rate``, the start from the offsets
        (``trajectory_scale`` is the references' business).
    initial_velocity : ndarray, shape (n, 3), m/s, optional
        The runs start at rest unless given.
    seeds : ndarray of int, shape (n,), optional
        Each run's noise seed (default: ``settings.seed`` for all).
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
    x0 = initial_states(structure, starts + offsets, initial_velocity)
    constants = constants_rows(structure, settings, overrides, count)
    if "error_previous" in structure.state:  # a discrete PID: its start (`pid_start`)
        first = np.stack([r.theta_ref[0] for r in references])[reference_index]
        weight = constants[:, structure.constants["setpoint_weight_d"]]
        x0[:, structure.state["error_previous"]] = pid_start(first, weight)["error_previous"]
    return RunBatch(
        references=references,
        reference_index=reference_index,
        x0=x0,
        params=np.ascontiguousarray(params, dtype=float),
        constants=constants,
        seeds=np.full(count, settings.seed) if seeds is None else np.asarray(seeds),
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
    p_ref, p_dot_ref, p_ddot_ref = checked_motion(trajectory, times)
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
    motor's static inverse (`..setup.settings.Motor.static_voltage`).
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
    controller memory, delay line and currents zero (`LoopStructure.state`)."""
    p0 = np.atleast_2d(p0)
    blocks = {name: np.zeros((len(p0), width)) for name, width in structure.state.blocks}
    blocks["p"] = p0
    if p_dot0 is not None:
        blocks["p_dot"] = np.broadcast_to(p_dot0, p0.shape)
    return structure.state.join(blocks)


def _loop_values(settings: RunSettings) -> dict[str, Any]:
    """What a loop may read of ``settings`` by constant name: the step, the period and
    each declared setting the run has (None as its `absent` value: an encoder's 0)."""
    values: dict[str, Any] = {"dt": settings.dt, "period": settings.period_steps * settings.dt}
    for declaration, value in held(settings):
        entries = value if declaration.vector else (value,)
        for setting, entry in zip(declaration.settings, entries, strict=True):
            values[setting.name] = setting.absent if entry is None else entry
    return values


def constants_vector(structure: LoopStructure, settings: RunSettings) -> np.ndarray:
    """The step's constants (`LoopStructure.constants`) of ``settings``, by name."""
    values = _loop_values(settings)
    gains = settings.controller.gains
    if isinstance(gains, CoupledGains):
        entries = np.concatenate([matrix.ravel() for matrix in gains.matrices()])
        values.update(zip(structure.gains.names, entries.tolist(), strict=True))
    return np.array([values[name] for name in structure.constants.names])


def pid_config(settings: RunSettings) -> np.ndarray:
    """The independent-joint PID's settings of ``settings`` as `PID_CONFIG` orders them
    (the config of `...loop.graph.build_pid_continuous_law` and of the C export's PID). A
    continuous controller's period is the step; the discrete law's settings it has not
    (its derivative filter) are 0, which its law does not read."""
    if settings.controller.coupled:
        raise ParameterError("a coupled law has no PID config: its gains are matrices")
    values = _loop_values(settings)
    return np.array([float(values.get(name, 0.0)) for name in PID_CONFIG.names])


def constants_rows(
    structure: LoopStructure, settings: RunSettings, overrides: Mapping[str, np.ndarray], count: int
) -> np.ndarray:
    """The constants of ``count`` runs of ``settings``, some settings per run by name
    (``overrides``, `..setup.settings.ROW_SETTINGS`: the constants of the same names, the period
    from ``rate``); shape (count, n_constants)."""
    constants = np.tile(constants_vector(structure, settings), (count, 1))
    layout = structure.constants
    for name, column in overrides.items():
        if name in layout:
            constants[:, layout[name]] = np.asarray(column, dtype=float)[:, None]
    if "rate" in overrides and "period" in layout:
        steps = [period_steps(float(rate), settings.dt)[0] for rate in overrides["rate"]]
        constants[:, layout["period"]] = (np.array(steps) * settings.dt)[:, None]
    return constants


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
