"""An excitation trajectory for identification (``maryland excite``): the run that tells
the most about the named parameters, within the workspace, the voltage limit and a speed
limit.

A candidate starts with a hold at the centre of `WAYPOINT_BOX`, then strings random
pieces of two kinds: a rest-to-rest line (quintic time scaling) to a waypoint drawn
uniformly in the box, whose peak speed (15/8 of its length over its duration) stays
under the speed limit, slowed by a random factor up to `SLOWEST_FACTOR`; and a full
circle in a random one of the three coordinate planes, inside the box, at a random steady
speed up to the limit. Lines reverse and change speed, circles hold one: together they
separate inertia from gravity and the viscous torque from the Coulomb one. Where a piece
does not start where the last ended, the trajectory's quintic transfer joins them; a piece
whose transfer would leave the box or pass the speed limit (checked every `CHECK_STEP`) is
drawn again, so that every candidate keeps both. Each runs the closed loop with the robot
and the controller given, and one the robot cannot reach, whose voltage saturates, or that
diverges is dropped. The winner
(`better`) has the lowest condition number of the Fisher information of the names (its
correlation form, `.identification.run_information`) on the run's noise-free angles and
states: what ``identify`` reports, and what makes the names separable. One name has a
condition number of 1 whatever the run: its winner has the largest information (log det
in relative units: the smallest standard error).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DivergenceError, ParameterError, UnreachableError
from ..model.robot import Robot
from ..sim.execution.result import SimulationResult
from ..sim.setup.settings import RunSettings
from ..sim.setup.trajectory import Sequence as Segments
from ..sim.setup.trajectory import trajectory_from_tables, trajectory_toml
from ..sim.simulate import simulate
from .identification import Information, run_information
from .run_log import RunLog

#: Where the pieces are drawn, m (x, y, z): the paper trajectory's extent (its y and z;
#: x as its y), inside the paper robot's workspace.
WAYPOINT_BOX = ((-0.06, 0.06), (-0.06, 0.06), (0.10, 0.36))
#: The time step at which a candidate is checked against the box and the speed limit, s.
CHECK_STEP = 1e-3
#: The hold at the box's centre that starts a candidate, s.
START_HOLD = 0.5
#: A line takes up to this factor of its fastest time (a random factor from 1).
SLOWEST_FACTOR = 2.0
#: Draws of a piece whose transfer breaks the box or the speed limit, before its candidate
#: is given up.
PIECE_TRIES = 20
#: A line's shortest duration, s.
SHORTEST_LINE = 0.2
#: A circle's radius, m, and its speed as a fraction of the limit: drawn between these.
CIRCLE_RADII, CIRCLE_SPEEDS = (0.02, 0.05), (0.05, 1.0)
#: Defaults of ``maryland excite``.
DEFAULT_DURATION, DEFAULT_SPEED_LIMIT, DEFAULT_CANDIDATES = 10.0, 0.5, 48
#: The quintic's peak speed over its mean speed.
QUINTIC_PEAK = 15 / 8
#: The measurement's standard deviation where the run has no encoder or noise, rad.
DEFAULT_SIGMA = 1e-4
#: The coordinate planes a circle lies in, by their unit vectors (u, v).
_PLANES = (((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)), ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
           ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)))  # fmt: skip


@dataclass(frozen=True)
class Excitation:
    """The chosen trajectory and what it gives against the reference's.

    Attributes
    ----------
    trajectory : Sequence
    tables : list of dict
        Its ``[[segment]]`` tables, as the trajectory file writes them.
    information, reference : Information
        Of the names on the chosen run and on the reference run (the settings' own
        trajectory, the paper's by default).
    candidates, dropped : int
        Candidates tried, and of them dropped (unreachable, saturating, diverging).
    """

    trajectory: Segments
    tables: list[dict[str, Any]]
    information: Information
    reference: Information
    candidates: int
    dropped: int

    def toml(self) -> str:
        """The trajectory as a trajectory file (``simulate --trajectory FILE``)."""
        return trajectory_toml(self.tables, self.trajectory.name,
                               self.trajectory.transfer_duration)  # fmt: skip


def sigma_of(settings: RunSettings) -> float:
    """The measured angle's standard deviation, rad: an encoder's rounding (q^2 / 12) and
    the noise, or `DEFAULT_SIGMA` for ideal sensors."""
    sampling = settings.controller.sampling
    if sampling is None:
        return DEFAULT_SIGMA
    variance = sampling.noise_std**2
    if sampling.encoder_counts:
        variance += (2 * math.pi / sampling.encoder_counts) ** 2 / 12
    return math.sqrt(variance) if variance > 0 else DEFAULT_SIGMA


def candidate_tables(rng: np.random.Generator, duration: float,
                     speed_limit: float) -> list[dict[str, Any]] | None:  # fmt: skip
    """One random candidate's ``[[segment]]`` tables: pieces are added until the
    trajectory, the transfers between them counted, lasts ``duration`` seconds or more; a
    piece whose transfer would leave the box or pass ``speed_limit`` is drawn again, up to
    `PIECE_TRIES` times (None: a candidate that found none)."""
    low, high = np.array(WAYPOINT_BOX).T
    here = (low + high) / 2
    tables: list[dict[str, Any]] = [
        {"type": "hold", "point": here.tolist(), "duration": START_HOLD}
    ]
    length = START_HOLD
    while length < duration:
        for _ in range(PIECE_TRIES):  # a piece whose transfer breaks a limit is drawn again
            piece, end = _piece(rng, here, low, high, speed_limit)
            trajectory = trajectory_from_tables([*tables, piece], "candidate")
            if keeps_its_limits(trajectory, speed_limit, since=length):
                break
        else:
            return None
        tables.append(piece)
        here, length = end, trajectory.duration
    return tables


def _piece(rng: np.random.Generator, here: np.ndarray, low: np.ndarray, high: np.ndarray,
           speed_limit: float) -> tuple[dict[str, Any], np.ndarray]:  # fmt: skip
    """A random piece's ``[[segment]]`` table from ``here``, and where the piece ends: a
    line to a waypoint in the box (``low``, ``high``), or a circle."""
    if rng.random() < 0.5:
        point = np.asarray(rng.uniform(low, high))
        fastest = QUINTIC_PEAK * float(np.linalg.norm(point - here)) / speed_limit
        time = max(fastest, SHORTEST_LINE) * float(rng.uniform(1.0, SLOWEST_FACTOR))
        line = {"type": "line", "start": here.tolist(), "end": point.tolist(), "duration": time}
        return line, point
    u, v = (np.array(axis) for axis in _PLANES[rng.integers(len(_PLANES))])
    radius = float(rng.uniform(*CIRCLE_RADII))
    inner = np.abs(u) * radius + np.abs(v) * radius
    center = np.asarray(rng.uniform(low + inner, high - inner))
    speed = float(rng.uniform(*CIRCLE_SPEEDS)) * speed_limit
    circle = {"type": "circle", "center": center.tolist(), "radius": radius, "u": u.tolist(),
              "v": v.tolist(), "angular_velocity": speed / radius,
              "duration": 2 * math.pi * radius / speed}  # fmt: skip
    return circle, center + radius * u  # where it starts and ends (phase 0)


def keeps_its_limits(trajectory: Segments, speed_limit: float, since: float = 0.0) -> bool:
    """Whether ``trajectory``, transfers included, stays within `WAYPOINT_BOX` and under
    ``speed_limit`` (m/s) at every `CHECK_STEP` from ``since`` (s) on (the pieces keep both
    by construction; the quintic transfers that join them need not)."""
    t = np.arange(since, trajectory.duration + CHECK_STEP, CHECK_STEP)
    p, p_dot, _ = trajectory.evaluate(t)
    low, high = np.array(WAYPOINT_BOX).T
    inside = bool(((p >= low - 1e-12) & (p <= high + 1e-12)).all())
    return inside and float(np.linalg.norm(p_dot, axis=1).max()) <= speed_limit * (1 + 1e-9)


def _information(robot: Robot, result: SimulationResult, names: Sequence[str],
                 settings: RunSettings) -> Information:  # fmt: skip
    log = RunLog("run", result.t, result.voltage, "voltage", result.theta1, (), ())
    states = np.hstack([result.p, result.p_dot])
    return run_information(log, states, robot.params, names, settings.motor.K_m,
                           sigma_of(settings), settings.motor.torque_limit)  # fmt: skip


def better(information: Information, than: Information, names: int) -> bool:
    """Whether ``information`` of a run about ``names`` names beats ``than``: a lower
    condition number, or for one name (whose condition is always 1) a larger log det."""
    if names == 1:
        return information.log_det > than.log_det
    return information.condition < than.condition


def excite(
    robot: Robot,
    settings: RunSettings,
    names: Sequence[str],
    duration: float = DEFAULT_DURATION,
    speed_limit: float = DEFAULT_SPEED_LIMIT,
    candidates: int = DEFAULT_CANDIDATES,
    seed: int = 0,
) -> Excitation:
    """The candidate whose run carries the most information about ``names`` (see the
    module's docstring), and the information of ``settings``' own trajectory for
    comparison.

    Raises
    ------
    ParameterError
        A bad duration, speed limit or count; names a fit cannot estimate.
    MarylandError
        The reference run fails, or no candidate runs.
    """
    for label, value in (("--duration", duration), ("--speed-limit", speed_limit)):
        if not (value > 0 and math.isfinite(value)):
            raise ParameterError(f"{label} {value!r}: it must be > 0 and finite")
    if duration < 2 * START_HOLD:
        raise ParameterError(f"--duration {duration!r}: it must be at least {2 * START_HOLD} s")
    if settings.motor.armature is not None:
        raise ParameterError(
            "--armature: excite scores the plant as identify fits it, tau = K_m V; give the "
            "run without an armature"
        )
    if not (isinstance(candidates, int) and candidates >= 1):
        raise ParameterError(f"--candidates {candidates!r}: a whole number >= 1")
    reference = _information(robot, simulate(robot, settings), names, settings)
    rng = np.random.default_rng(seed)
    best: tuple[Information, Segments, list[dict[str, Any]]] | None = None
    dropped = 0
    for _ in range(candidates):
        tables = candidate_tables(rng, duration, speed_limit)
        if tables is None:
            dropped += 1
            continue
        trajectory = trajectory_from_tables(tables, "excitation")
        run = dataclasses.replace(settings, trajectory=trajectory, duration=None)
        try:
            result = simulate(robot, run)
        except (UnreachableError, DivergenceError):
            dropped += 1
            continue
        if result.metrics.longest_saturation_s > 0:
            dropped += 1
            continue
        information = _information(robot, result, names, run)
        if best is None or better(information, best[0], len(names)):
            best = (information, trajectory, tables)
    if best is None:
        raise DivergenceError(
            f"none of the {candidates} candidates ran within the workspace and the voltage "
            "limit: lower --speed-limit, or raise the voltage limit"
        )
    information, trajectory, tables = best
    return Excitation(trajectory, tables, information, reference, candidates, dropped)
