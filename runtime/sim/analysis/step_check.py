"""The check that refuses a fixed RK4 step beyond the loop's stability limit.

A step between RK4's stability limit and a few times it does not always make
the state blow up: the loop can go on, bounded by its nonlinearity, with
numbers that are nonsense (on the paper run, ``dt = 3.5 ms`` gives 866 V and
errors of 0.15 rad). So a run's step is held to the limit before it runs:

- a single run (`check_step`, or `step_verdict` then `enforce_step`, as
  `..simulate` does beside the compiled call): the loop linearised at the
  `SAMPLES` points of the trajectory (`.linearisation.loop_matrices`, what
  ``dt = auto`` chooses from); a step is accepted at once where the balanced
  infinity norm of every matrix bounds its eigenvalues inside `LEFT_HALF_DISC`
  (RK4 is stable there), else its eigenvalues decide
  (`.linearisation.rk4_limit`). The result is kept by value for a repeated run.
- a batch's rows (`rows_beyond_step_limit`): each row's loop (its parameters,
  gains, motor and trajectory scale) at the `ROW_POSES` poses where the first
  row's limit is lowest (the limit varies along a trajectory by a factor of 2
  or so, at the same poses for similar robots), a few microseconds a row.

``allow_unstable_step`` (`..setup.settings.RunSettings`, ``--allow-unstable-step``)
runs such a step anyway.
"""

from __future__ import annotations

import dataclasses
import threading
import warnings
from collections import OrderedDict
from collections.abc import Hashable, Mapping
from dataclasses import dataclass

import numpy as np

from ...choices import ControllerMode, Feedforward
from ...errors import StepLimitError
from ...loop.graph import reference_map_name
from ...loop.settings import PIDGains
from ...loop.structure import REFERENCE_POINT, STAGE_REFERENCE, LoopStructure
from ...model.params import Params, with_friction, without_dry_friction
from ...model.robot import Robot
from ..execution.inputs import MAP_OF_STAGE, constants_rows
from ..execution.whole_run_c import POINT_MAPS, RunLibrary, batch_lanes, load_run_library
from ..setup.settings import RunSettings, with_settings
from ..setup.trajectory import Scaled, Trajectory, value_key
from .linearisation import LEFT_HALF_DISC, loop_matrices, rk4_limit, rk4_row_limits, sample_times
from .loop_jacobians import loop_jacobians

#: Poses of the trajectory a batch's rows are checked at: the first row's worst.
ROW_POSES = 4
#: Every how many of `sample_times` the first row's loop is looked at to choose the poses.
_POSE_CHOICE_STRIDE = 4
#: A row whose limit at the poses is within this factor of its step is checked along its
#: whole trajectory (`check_step`): its own worst pose may be another.
_NEAR = 1.1
#: Rows whose matrices are built at once (a few MB each thousand).
_BLOCK = 2048
#: Limits kept for repeated runs.
_KEPT = 64


@dataclass(frozen=True)
class StepLimit:
    """RK4's stability limit of a run's linearised loop.

    Attributes
    ----------
    limit : float, s
    fastest : complex, 1/s
        The eigenvalue that sets it.
    time : float, s
        The trajectory's time where it is set.
    """

    limit: float
    fastest: complex
    time: float

    def message(self, dt: float) -> str:
        """Why a step ``dt`` (s) beyond the limit is refused, and what to do."""
        lam = self.fastest
        return (
            f"dt = {dt * 1e3:.4g} ms is beyond RK4's stability limit {self.limit * 1e3:.4g} ms "
            f"for this loop (its fastest eigenvalue {lam.real:.4g}{lam.imag:+.4g}j 1/s, at t = "
            f"{self.time:.3g} s of the trajectory): such a run need not diverge, but its numbers "
            "are wrong. Use a smaller step or dt = auto, or allow_unstable_step "
            "(--allow-unstable-step) to run it anyway"
        )

    def allowed(self, dt: float) -> str:
        """The warning of a step ``dt`` (s) beyond the limit that the user allowed."""
        return (
            f"dt = {dt * 1e3:.4g} ms is beyond RK4's stability limit {self.limit * 1e3:.4g} ms "
            "for this loop, run as allowed (allow_unstable_step): its numbers need not mean "
            "anything"
        )


def _balanced_bounds(A: np.ndarray, sweeps: int = 2) -> np.ndarray:
    """Per matrix of ``A`` (n, m, m) an upper bound of its spectral radius: the infinity
    norm after diagonal balancing (row and column sums equalised, as LAPACK's gebal does);
    two sweeps bring it within 20 % of the radius on the paper's loop (a factor up to 9
    without)."""
    A = np.abs(A)
    for _ in range(sweeps):
        rows, columns = A.sum(axis=2), A.sum(axis=1)
        both = (rows > 0) & (columns > 0)
        scale = np.sqrt(np.divide(columns, rows, out=np.ones_like(rows), where=both))
        A *= scale[:, :, None]
        A /= scale[:, None, :]
    return A.sum(axis=2).max(axis=1)


def _limit_beyond(A: np.ndarray, times: np.ndarray, dt: float) -> StepLimit | None:
    """The limit of the matrices ``A`` (n, m, m) at ``times`` (n,) where ``dt`` is beyond it,
    else None (the balanced bound accepts it, or the eigenvalues do)."""
    doubtful = dt * _balanced_bounds(A) >= LEFT_HALF_DISC
    if not doubtful.any():
        return None
    eigenvalues = np.linalg.eigvals(A[doubtful])
    limit, fastest = rk4_limit(eigenvalues)
    if dt <= limit:
        return None
    where = int(np.argmax((eigenvalues == fastest).any(axis=1)))
    return StepLimit(limit, fastest, float(times[doubtful][where]))


class _Kept:
    """The last few runs' verdicts by value (thread-safe)."""

    def __init__(self) -> None:
        self._entries: OrderedDict[Hashable, StepLimit | None] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> tuple[bool, StepLimit | None]:
        with self._lock:
            if key not in self._entries:
                return False, None
            self._entries.move_to_end(key)
            return True, self._entries[key]

    def put(self, key: Hashable, value: StepLimit | None) -> None:
        with self._lock:
            self._entries[key] = value
            while len(self._entries) > _KEPT:
                self._entries.popitem(last=False)


_VERDICTS = _Kept()


def check_step(robot: Robot, settings: RunSettings) -> None:
    """Refuse ``settings``' step where it is beyond RK4's stability limit for the run's loop
    (unless ``settings.allow_unstable_step``: then a `RuntimeWarning` says so).

    Raises
    ------
    StepLimitError
        With the limit, the eigenvalue that sets it and where (`StepLimit.message`).
    """
    enforce_step(settings, step_verdict(robot, settings), stacklevel=4)


def step_verdict(robot: Robot, settings: RunSettings) -> StepLimit | None:
    """The limit of ``settings``' run where its step is beyond it (along the whole
    trajectory), else None; kept by value for a repeated run (thread-safe, but ``robot``'s
    own functions are used: not beside another user of the same robot)."""
    key = _verdict_key(robot, settings)
    known, verdict = _known(key)
    if not known:
        verdict = _run_verdict(robot, settings)
        if key is not None:
            _VERDICTS.put(key, verdict)
    return verdict


def known_verdict(robot: Robot, settings: RunSettings) -> tuple[bool, StepLimit | None]:
    """(True, `step_verdict`) where a run with the same values was judged before, else
    (False, None); nothing computed."""
    return _known(_verdict_key(robot, settings))


def _known(key: Hashable | None) -> tuple[bool, StepLimit | None]:
    return (False, None) if key is None else _VERDICTS.get(key)


def _verdict_key(robot: Robot, settings: RunSettings) -> Hashable | None:
    """What a run's verdict depends on, or None (a trajectory without a ``cache_key``)."""
    trajectory = value_key(settings.trajectory)
    if trajectory is None:
        return None
    structure = _linearised(settings)
    constants = constants_rows(structure, _held(settings), {}, 1)
    return (trajectory, robot.params.vector().tobytes(), constants.tobytes(), structure,
            settings.controller.mode, settings.dt)  # fmt: skip


def enforce_step(settings: RunSettings, verdict: StepLimit | None, stacklevel: int = 3) -> None:
    """`check_step` of a known `step_verdict`: refuse, or warn where the step is allowed
    (``stacklevel`` as `warnings.warn`'s, seen from this function: 3 names its caller's
    caller)."""
    if verdict is None:
        return
    if settings.allow_unstable_step:
        warnings.warn(verdict.allowed(settings.dt), RuntimeWarning, stacklevel=stacklevel)
    else:
        raise StepLimitError(verdict.message(settings.dt))


def _run_verdict(robot: Robot, settings: RunSettings) -> StepLimit | None:
    """The run's limit where its step is beyond it (along the whole trajectory), else None."""
    times = sample_times(settings)
    return _limit_beyond(loop_matrices(robot, settings, times), times, settings.dt)


def step_limit(robot: Robot, settings: RunSettings) -> StepLimit:
    """RK4's stability limit of the run's loop along its trajectory (its eigenvalues all)."""
    times = sample_times(settings)
    A = loop_matrices(robot, settings, times)
    eigenvalues = np.linalg.eigvals(A)
    limit, fastest = rk4_limit(eigenvalues)
    where = int(np.argmax((eigenvalues == fastest).any(axis=1)))
    return StepLimit(limit, fastest, float(times[where]))


def rows_beyond_step_limit(
    settings: RunSettings,
    params: np.ndarray,
    overrides: Mapping[str, np.ndarray],
    rows: np.ndarray,
) -> dict[int, str]:
    """The rows of a batch whose step is beyond RK4's limit for their own loop (their
    parameters, gains, motor and trajectory scale), with the reason: checked at the
    `ROW_POSES` poses where the first row's loop is fastest, unsaturated and without
    feedforward (what makes a loop fastest).

    Parameters
    ----------
    settings : RunSettings
        The template of the batch.
    params : ndarray, shape (n, n_params)
    overrides : dict of str to ndarray, shape (n,)
        Per-row settings by name (`..setup.settings.ROW_SETTINGS`).
    rows : ndarray of int
        The rows to check (those that are valid otherwise).
    """
    if settings.allow_unstable_step or rows.size == 0:
        return {}
    library = load_run_library(batch_lanes())
    if library is None:
        return {}
    structure = _linearised(settings)
    first = int(rows[0])
    alone = _row_settings(settings, overrides, first)
    times = sample_times(alone)[::_POSE_CHOICE_STRIDE]
    bounds = _balanced_bounds(loop_matrices(Robot(Params.from_vector(params[first])), alone, times))
    poses = times[np.sort(np.argsort(-bounds, kind="stable")[:ROW_POSES])]
    unsaturated = dict(overrides)
    unsaturated["voltage_limit"] = np.full(len(params), np.inf)
    constants = constants_rows(structure, _held(settings), unsaturated, len(params))
    scales = overrides.get("trajectory_scale", np.ones(len(params)))
    # the rows' loops at the poses are theirs where nothing saturates or is fed forward
    limited = overrides.get("voltage_limit", np.array([settings.controller.voltage_limit]))
    plain = settings.controller.feedforward is Feedforward.NONE and bool(np.isinf(limited).all())
    failures: dict[int, str] = {}
    for scale in np.unique(scales[rows]):
        members = rows[scales[rows] == scale]
        trajectory = settings.trajectory if scale == 1.0 else Scaled(settings.trajectory, scale)
        for start in range(0, members.size, _BLOCK):
            block = members[start : start + _BLOCK]
            matrices = _row_matrices(library, settings, structure, trajectory, poses,
                                     params[block], constants[block])  # fmt: skip
            bounds = _balanced_bounds(matrices.reshape(-1, *matrices.shape[2:]))
            doubtful = np.flatnonzero(
                (
                    settings.dt * _NEAR * bounds.reshape(block.size, poses.size) >= LEFT_HALF_DISC
                ).any(axis=1)
            )
            if doubtful.size == 0:
                continue
            eigenvalues = np.linalg.eigvals(matrices[doubtful])  # (k, poses, n_x)
            limits, fastest = rk4_row_limits(eigenvalues.reshape(doubtful.size, -1))
            for k in np.flatnonzero(settings.dt * _NEAR > limits):
                row = int(block[doubtful[k]])
                if settings.dt > limits[k] and plain:  # beyond at these poses: beyond
                    pose = int(np.argmax((eigenvalues[k] == fastest[k]).any(axis=1)))
                    verdict: StepLimit | None = StepLimit(
                        float(limits[k]), complex(fastest[k]), float(poses[pose])
                    )
                else:  # near (or saturated, fed forward): the row's whole trajectory, as a
                    # run of its own would be
                    own = _row_settings(settings, overrides, row)
                    verdict = _run_verdict(Robot(Params.from_vector(params[row])), own)
                if verdict is not None:
                    failures[row] = verdict.message(settings.dt)
    return failures


def _row_settings(
    settings: RunSettings, overrides: Mapping[str, np.ndarray], row: int
) -> RunSettings:
    """The settings of batch row ``row``: the template with the row's overrides."""
    return with_settings(settings, {name: float(values[row]) for name, values in overrides.items()})


def _row_matrices(
    library: RunLibrary,
    settings: RunSettings,
    structure: LoopStructure,
    trajectory: Trajectory,
    poses: np.ndarray,
    params: np.ndarray,
    constants: np.ndarray,
) -> np.ndarray:
    """The loop's Jacobians of each row (its ``params`` and ``constants``, (n, .)) at the
    platform's reference at ``poses`` (P,) s, the integrator empty; shape (n, P, n_x, n_x)."""
    n = params.shape[0]
    p, p_dot, p_ddot = trajectory.evaluate(poses)
    points = REFERENCE_POINT.join({"p": p, "p_dot": p_dot, "p_ddot": p_ddot})
    armature = settings.motor.armature is not None  # a holding current (a feedforward map)
    map_name = reference_map_name(armature, bool(with_friction(params).any()))
    parts = POINT_MAPS[map_name].split(library.points_of_rows(map_name, points, params))
    shape = (n, poses.size, 3)
    state = {"p": np.broadcast_to(p, shape), "p_dot": np.broadcast_to(p_dot, shape),
             "integral": np.zeros(shape)}  # fmt: skip
    if settings.motor.armature is not None:
        K_t = constants[:, structure.constants["armature_K_t"]]
        state["current"] = parts["tau_hold"] / K_t[:, :, None]
    reference = {name: parts[map_name] for name, map_name in MAP_OF_STAGE.items()}
    reference["v_ff"] = np.zeros(shape)
    x = structure.state.join(state).reshape(-1, structure.state.width)
    r = STAGE_REFERENCE.join(reference).reshape(-1, STAGE_REFERENCE.width)
    linear_params = without_dry_friction(params)  # as every linearisation (`loop_matrices`)
    matrices = loop_jacobians(structure)(
        x, r, np.repeat(linear_params, poses.size, axis=0),
        np.repeat(constants, poses.size, axis=0),
    )  # fmt: skip
    return matrices.reshape(n, poses.size, *matrices.shape[1:])


def _linearised(settings: RunSettings) -> LoopStructure:
    """The continuous structure the check linearises (a discrete controller's plant alone)."""
    return LoopStructure(
        ControllerMode.CONTINUOUS, settings.motor.armature is not None, settings.controller.coupled
    )


def _held(settings: RunSettings) -> RunSettings:
    """``settings`` as the check linearises them: a discrete controller holds its voltage over
    a step, so its loop is the plant's (gains zero)."""
    if settings.controller.sampling is None or settings.controller.coupled:
        return settings
    zero = dataclasses.replace(settings.controller, gains=PIDGains(0.0, 0.0, 0.0))
    return dataclasses.replace(settings, controller=zero)
