"""Platform trajectories: pieces, sequences with automatic transfers, TOML files.

Every piece runs in its own local time tau in [0, duration] and gives the
platform centre p, p_dot, p_ddot (m, m/s, m/s^2, base frame) for arrays of
times. A `Sequence` plays pieces back to back and, wherever one piece does not
start in the state (position, velocity, acceleration) the last one ended in,
inserts a quintic transfer that matches all three at both ends.

The ``paper`` preset is derive/CONVENTIONS.md section 6's reconstruction of the paper's
(garbled) trajectories: descent 0.35 -> 0.10 m in 5 s, a circle of radius
0.06 m in the y-z plane for 2 pi s, and the return 0.10 -> 0.35 m ending at
rest, with 1 s transfers between them.

TOML format (FILES.md, "Trajectory files")::

    transfer_duration = 1.0          # s, optional
    [[segment]]
    type = "polynomial"              # p(tau) = sum_k coefficients[k] tau^k
    duration = 5.0
    coefficients = [[0, 0, 0.35], [0, 0, 0], [0, 0, -0.01]]
    [[segment]]
    type = "circle"                  # center + radius (cos(w tau + phase) u + sin(...) v)
    center = [0, 0, 0.30]
    radius = 0.06
    u = [0, 1, 0]
    v = [0, 0, 1]
    angular_velocity = 1.0           # rad/s
    phase = 0.0                      # rad
    duration = 6.283185307179586
    [[segment]]
    type = "line"                    # rest to rest, quintic time scaling
    start = [0, 0, 0.30]
    end = [0.05, 0, 0.30]
    duration = 2.0
    [[segment]]
    type = "hold"
    point = [0.05, 0, 0.30]
    duration = 1.0
    [[segment]]
    type = "path"                    # a path and its timing (maryland plan writes them)
    waypoints = [[0.05, 0, 0.30], [0.05, 0.05, 0.30]]
    blend_radius = 0.0               # m, the corners' arcs (0: a stop at each)
    s = [0.0, 0.025, 0.05]           # m, arc length: a grid from 0 to the path's length
    s_dot = [0.0, 0.1, 0.0]          # m/s at each; s_ddot constant between them
"""

from __future__ import annotations

import functools
import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.polynomial import polynomial

from ...errors import InputError, ParameterError
from ...fileio import read_toml, toml_string
from .paths import BlendedPath, TimedPath

Motion = tuple[np.ndarray, np.ndarray, np.ndarray]  # p, p_dot, p_ddot, each (N, 3)

TRAJECTORY_PRESETS = ("paper",)
#: The paper's trajectory (reconstructed): what runs use unless told otherwise.
DEFAULT_TRAJECTORY = "paper"
#: Length of the quintic transfers inserted between segments that do not meet, s.
DEFAULT_TRANSFER_DURATION = 1.0


def trajectory_label(name: str) -> str:
    """How a trajectory is named in titles and summaries (the preset says what it is)."""
    if name == "paper":
        return "paper trajectory (reconstruction, derive/CONVENTIONS.md section 6)"
    return name


class Segment(Protocol):
    """A piece of trajectory in local time tau in [0, duration] (s)."""

    @property
    def duration(self) -> float:
        """Length of the piece, s."""
        ...

    def evaluate(self, tau: np.ndarray) -> Motion:
        """(p, p_dot, p_ddot) at local times ``tau`` (shape (N,)), each (N, 3)."""
        ...


@runtime_checkable  # RunSettings checks what it is given
class Trajectory(Protocol):
    """What the simulators need of a trajectory: its duration, a name, evaluate.

    A trajectory may also offer ``cache_key()``: a hashable value equal for
    trajectories that evaluate alike, so that a repeated run reuses its
    reference (`value_key`); the shipped kinds do.
    """

    @property
    def duration(self) -> float:
        """Total duration, s."""
        ...

    @property
    def name(self) -> str:
        """For messages and plots."""
        ...

    def evaluate(self, t: np.ndarray) -> Motion:
        """(p, p_dot, p_ddot) at global times ``t`` (shape (N,), s), each (N, 3)."""
        ...


def checked_motion(trajectory: Trajectory, t: np.ndarray) -> Motion:
    """``trajectory.evaluate(t)``, held to the protocol: three (N, 3) arrays of finite
    numbers for the N times ``t`` (the shipped kinds are by construction; a user's own
    class is checked here, so that its mistake is named rather than seen as a point
    outside the workspace or a NumPy broadcasting error).

    Raises
    ------
    InputError
        Naming the trajectory, the array, what it gave and the first bad time.
    """
    motion = trajectory.evaluate(t)
    where = f"trajectory {getattr(trajectory, 'name', '?')!r}: evaluate(t) for {len(t)} times"
    if not isinstance(motion, tuple | list) or len(motion) != 3:
        raise InputError(f"{where} gave {type(motion).__name__}; it must give (p, p_dot, p_ddot)")
    arrays = []
    for name, unit, value in zip(
        ("p", "p_dot", "p_ddot"), ("m", "m/s", "m/s^2"), motion, strict=True
    ):
        array = np.asarray(value)
        if array.shape != (len(t), 3) or not np.isrealobj(array):
            raise InputError(
                f"{where} gave {name} of shape {array.shape} ({array.dtype}); it must be "
                f"({len(t)}, 3) real numbers, {unit}: one row per time"
            )
        bad = ~np.isfinite(array).all(axis=1)
        if bad.any():
            first = int(np.argmax(bad))
            raise InputError(f"{where} gave {name} = {array[first]} {unit} at t = {t[first]:.4g} s")
        arrays.append(array.astype(float, copy=False))
    return arrays[0], arrays[1], arrays[2]


def value_key(trajectory: Any) -> Hashable | None:
    """``trajectory``'s ``cache_key()``: equal for trajectories that evaluate alike (the
    shipped kinds, by their values), or None for one that has none (never cached)."""
    key = getattr(trajectory, "cache_key", None)
    return key() if callable(key) else None


def _array_key(array: np.ndarray) -> tuple:
    return (array.shape, array.tobytes())


def _vector(name: str, value: Any) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise ParameterError(f"{name} = {value!r} must be three finite numbers (m)")
    return array


def _positive_duration(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ParameterError(f"{name} = {value!r} s must be a positive finite number")
    return float(value)


def _evaluated(segment: Any, tau: np.ndarray) -> Motion:
    """A shipped segment's motion at ``tau`` through its ``evaluate_into``: each (N, 3), the
    transposes of (3, N) rows."""
    rows = np.empty((3, 3, np.size(tau)))
    motion = (rows[0].T, rows[1].T, rows[2].T)
    segment.evaluate_into(tau, *motion)
    return motion


@dataclass(frozen=True)
class Polynomial:
    """p(tau) = sum_k coefficients[k] tau^k; ``coefficients`` shape (K, 3), SI."""

    coefficients: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        c = np.asarray(self.coefficients, dtype=float)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] == 0 or not np.isfinite(c).all():
            raise ParameterError(
                "polynomial coefficients must be a list of [x, y, z] rows (m, m/s, ...), "
                f"got {self.coefficients!r}"
            )
        object.__setattr__(self, "coefficients", c)
        _positive_duration("polynomial duration", self.duration)

    def cache_key(self) -> Hashable:
        return ("polynomial", _array_key(self.coefficients), float(self.duration))

    def evaluate(self, tau: np.ndarray) -> Motion:
        return _evaluated(self, tau)

    def evaluate_into(
        self, tau: np.ndarray, p: np.ndarray, p_dot: np.ndarray, p_ddot: np.ndarray
    ) -> None:
        """`evaluate` written into ``p``, ``p_dot``, ``p_ddot`` (each (N, 3), views allowed).

        Horner's rule in place on the (3, N) transposes (rows contiguous when the
        destinations are the entry-major rows of a reference): numpy's ``polyval``'s
        arithmetic, c[-1] + 0 tau then c[-i] + acc tau, without its temporaries."""
        tau = np.asarray(tau, dtype=float).reshape(-1)
        for out, c in zip((p, p_dot, p_ddot), self._derivatives, strict=True):
            acc = out.T  # (3, N)
            np.multiply(tau, 0.0, out=acc)
            acc += c[-1][:, None]
            for row in c[-2::-1]:
                acc *= tau
                acc += row[:, None]

    @functools.cached_property
    def _derivatives(self) -> tuple[np.ndarray, ...]:
        """The coefficients of p, p_dot and p_ddot, each (K, 3) (exact: whole multiples)."""
        return tuple(polynomial.polyder(self.coefficients, k, axis=0) for k in range(3))


def quintic_coefficients(
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    end: tuple[np.ndarray, np.ndarray, np.ndarray],
    duration: float,
) -> np.ndarray:
    """Coefficients (6, 3) of the quintic matching (p, p_dot, p_ddot) at 0 and ``duration``."""
    T = duration
    boundary = np.array(
        [
            [1, 0, 0, 0, 0, 0],
            [0, 1, 0, 0, 0, 0],
            [0, 0, 2, 0, 0, 0],
            [1, T, T**2, T**3, T**4, T**5],
            [0, 1, 2 * T, 3 * T**2, 4 * T**3, 5 * T**4],
            [0, 0, 2, 6 * T, 12 * T**2, 20 * T**3],
        ]
    )
    values = np.vstack([*start, *end])  # (6, 3)
    return np.linalg.solve(boundary, values)


def quintic_transfer(
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    end: tuple[np.ndarray, np.ndarray, np.ndarray],
    duration: float,
) -> Polynomial:
    """The quintic from state ``start`` to state ``end`` (each (p, p_dot, p_ddot))."""
    duration = _positive_duration("transfer duration", duration)
    return Polynomial(quintic_coefficients(start, end, duration), duration)


def line(start: Any, end: Any, duration: float) -> Polynomial:
    """A straight line from rest to rest (quintic time scaling)."""
    zero = np.zeros(3)
    duration = _positive_duration("line duration", duration)
    return quintic_transfer(
        (_vector("line start", start), zero, zero), (_vector("line end", end), zero, zero), duration
    )


def hold(point: Any, duration: float) -> Polynomial:
    """Stay at ``point`` for ``duration``."""
    return Polynomial(
        _vector("hold point", point)[None, :], _positive_duration("hold duration", duration)
    )


@dataclass(frozen=True)
class Circle:
    """center + radius (cos(w tau + phase) u + sin(w tau + phase) v), in any plane.

    ``u`` and ``v`` must be orthonormal (they span the circle's plane).
    """

    center: np.ndarray
    radius: float
    u: np.ndarray
    v: np.ndarray
    angular_velocity: float
    duration: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        for name in ("center", "u", "v"):
            object.__setattr__(self, name, _vector(f"circle {name}", getattr(self, name)))
        u, v = self.u, self.v
        if abs(u @ u - 1) > 1e-9 or abs(v @ v - 1) > 1e-9 or abs(u @ v) > 1e-9:
            raise ParameterError(
                f"circle u = {u.tolist()} and v = {v.tolist()} must be orthonormal"
            )
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ParameterError(f"circle radius = {self.radius!r} m must be positive")
        if not math.isfinite(self.angular_velocity):
            raise ParameterError(f"circle angular_velocity = {self.angular_velocity!r} rad/s")
        _positive_duration("circle duration", self.duration)

    def cache_key(self) -> Hashable:
        vectors = tuple(_array_key(getattr(self, name)) for name in ("center", "u", "v"))
        numbers = (self.radius, self.angular_velocity, self.duration, self.phase)
        return ("circle", vectors, tuple(float(x) for x in numbers))

    def evaluate(self, tau: np.ndarray) -> Motion:
        return _evaluated(self, tau)

    def evaluate_into(
        self, tau: np.ndarray, p: np.ndarray, p_dot: np.ndarray, p_ddot: np.ndarray
    ) -> None:
        """`evaluate` written into ``p``, ``p_dot``, ``p_ddot`` (each (N, 3), views allowed),
        computed on their (3, N) transposes (long rows)."""
        angle = self.angular_velocity * np.asarray(tau, dtype=float).reshape(-1) + self.phase
        w, r = self.angular_velocity, self.radius
        cos, sin = np.cos(angle), np.sin(angle)
        u, v, center = self.u[:, None], self.v[:, None], self.center[:, None]
        p, p_dot, p_ddot = p.T, p_dot.T, p_ddot.T
        scratch = np.empty_like(p)
        radial = p_ddot  # the unit vector from the centre, cos u + sin v, then scaled
        np.multiply(cos, u, out=radial)
        radial += np.multiply(sin, v, out=scratch)
        np.multiply(radial, r, out=p)
        p += center  # center + r radial
        np.multiply(np.negative(sin, out=sin), u, out=p_dot)
        p_dot += np.multiply(cos, v, out=scratch)
        p_dot *= r * w  # r w (-sin u + cos v)
        radial *= -r * w**2  # -r w^2 radial


def _state(segment: Segment, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p, p_dot, p_ddot = segment.evaluate(np.array([tau]))
    return p[0], p_dot[0], p_ddot[0]


@dataclass(frozen=True)
class Sequence:
    """Segments back to back; mismatched joints get a quintic transfer.

    Parameters
    ----------
    pieces : list of Segment
        In order. Where a piece does not start in the end state of the one
        before (position, velocity or acceleration differing by more than
        ``tolerance``), a transfer of ``transfer_duration`` seconds is inserted.
    name : str
        For messages and plots.
    """

    pieces: list[Segment]
    transfer_duration: float = DEFAULT_TRANSFER_DURATION
    tolerance: float = 1e-9
    name: str = "custom"
    segments: list[Segment] = field(init=False)
    starts: np.ndarray = field(init=False)  # start time of each segment, s

    def __post_init__(self) -> None:
        if not self.pieces:
            raise ParameterError("a trajectory needs at least one segment")
        _positive_duration("transfer_duration", self.transfer_duration)
        segments: list[Segment] = [self.pieces[0]]
        for piece in self.pieces[1:]:
            end = _state(segments[-1], segments[-1].duration)
            start = _state(piece, 0.0)
            if any(np.abs(a - b).max() > self.tolerance for a, b in zip(end, start, strict=True)):
                segments.append(quintic_transfer(end, start, self.transfer_duration))
            segments.append(piece)
        object.__setattr__(self, "segments", segments)
        durations = [s.duration for s in segments]
        object.__setattr__(self, "starts", np.concatenate([[0.0], np.cumsum(durations)[:-1]]))

    @property
    def duration(self) -> float:
        """Total duration, s."""
        return float(self.starts[-1] + self.segments[-1].duration)

    def cache_key(self) -> Hashable | None:
        pieces = tuple(value_key(piece) for piece in self.pieces)
        if any(key is None for key in pieces):
            return None
        return ("sequence", pieces, float(self.transfer_duration), float(self.tolerance))

    def evaluate(self, t: np.ndarray) -> Motion:
        """(p, p_dot, p_ddot) at global times ``t`` (shape (N,), s), each (N, 3).

        Outside [0, duration] the platform holds the first or last point at
        rest (zero velocity and acceleration).
        """
        size = np.asarray(t).size
        motion = (np.empty((size, 3)), np.empty((size, 3)), np.empty((size, 3)))
        self.evaluate_into(t, *motion)
        return motion

    def evaluate_into(
        self, t: np.ndarray, p: np.ndarray, p_dot: np.ndarray, p_ddot: np.ndarray
    ) -> None:
        """`evaluate` written into ``p``, ``p_dot``, ``p_ddot`` (each (N, 3), views allowed:
        the columns of a caller's wider array)."""
        requested = np.asarray(t, dtype=float)
        t = np.clip(requested, 0.0, self.duration)
        index = np.clip(
            np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments) - 1
        )
        pieces: list[Any]  # a slice each, or the rows of each
        if t.size < 2 or bool((index[1:] >= index[:-1]).all()):  # in order: a slice each
            bounds = np.searchsorted(index, np.arange(len(self.segments) + 1))
            pieces = [slice(bounds[k], bounds[k + 1]) for k in range(len(self.segments))]
        else:
            pieces = [np.flatnonzero(index == k) for k in range(len(self.segments))]
        for k, (segment, rows) in enumerate(zip(self.segments, pieces, strict=True)):
            if np.size(t[rows]):
                local = np.minimum(t[rows] - self.starts[k], segment.duration)
                into = getattr(segment, "evaluate_into", None)
                if into is not None and isinstance(rows, slice):  # straight into the views
                    into(local, p[rows], p_dot[rows], p_ddot[rows])
                else:
                    p[rows], p_dot[rows], p_ddot[rows] = segment.evaluate(local)
        # held at rest (a few rows: by index, not a mask over every row of the views)
        outside = np.flatnonzero((requested < 0.0) | (requested > self.duration))
        p_dot[outside] = 0.0
        p_ddot[outside] = 0.0


@dataclass(frozen=True)
class Scaled:
    """A trajectory with its excursion from the start scaled: p0 + scale (p(t) - p0).

    Velocities and accelerations scale likewise; the timing is unchanged.
    """

    trajectory: Trajectory
    scale: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ParameterError(
                f"trajectory_scale = {self.scale!r} must be a positive finite number"
            )

    @property
    def duration(self) -> float:
        return self.trajectory.duration

    @property
    def name(self) -> str:
        return f"{self.trajectory.name} x{self.scale:g}"

    def cache_key(self) -> Hashable | None:
        inner = value_key(self.trajectory)
        return None if inner is None else ("scaled", inner, float(self.scale))

    def evaluate(self, t: np.ndarray) -> Motion:
        p, p_dot, p_ddot = self.trajectory.evaluate(t)
        start = self.trajectory.evaluate(np.array([0.0]))[0][0]
        return start + self.scale * (p - start), self.scale * p_dot, self.scale * p_ddot


def paper_trajectory() -> Sequence:
    """The reconstruction of the paper's three trajectories (derive/CONVENTIONS.md section 6)."""
    descent = Polynomial(np.array([[0, 0, 0.35], [0, 0, 0], [0, 0, -0.01]]), 5.0)
    circle = Circle(
        center=np.array([0.0, 0.0, 0.30]), radius=0.06,
        u=np.array([0.0, 1.0, 0.0]), v=np.array([0.0, 0.0, 1.0]),
        angular_velocity=1.0, duration=2 * math.pi,
    )  # fmt: skip
    # 0.35 - (5 - tau)^2/100 = 0.10 + tau/10 - tau^2/100
    ascent = Polynomial(np.array([[0, 0, 0.10], [0, 0, 0.10], [0, 0, -0.01]]), 5.0)
    return Sequence([descent, circle, ascent], name="paper")


def _polynomial(t: dict[str, Any]) -> Segment:
    return Polynomial(np.asarray(t["coefficients"], dtype=float), t["duration"])


def _circle(t: dict[str, Any]) -> Segment:
    return Circle(
        t["center"], t["radius"], t["u"], t["v"], t["angular_velocity"], t["duration"],
        t.get("phase", 0.0),
    )  # fmt: skip


def _line(t: dict[str, Any]) -> Segment:
    return line(t["start"], t["end"], t["duration"])


def _hold(t: dict[str, Any]) -> Segment:
    return hold(t["point"], t["duration"])


def _path(t: dict[str, Any]) -> Segment:
    path = BlendedPath(np.asarray(t["waypoints"], dtype=float), t.get("blend_radius", 0.0))
    return TimedPath(path, np.asarray(t["s"], dtype=float), np.asarray(t["s_dot"], dtype=float))


# type: (required keys, optional keys, builder)
_SEGMENT_TYPES = {
    "polynomial": (("coefficients", "duration"), (), _polynomial),
    "circle": (("center", "radius", "u", "v", "angular_velocity", "duration"), ("phase",), _circle),
    "line": (("start", "end", "duration"), (), _line),
    "hold": (("point", "duration"), (), _hold),
    "path": (("waypoints", "s", "s_dot"), ("blend_radius",), _path),
}


def _segment_from_table(index: int, table: dict[str, Any]) -> Segment:
    where = f"segment[{index}]"
    kind = table.get("type")
    if kind not in _SEGMENT_TYPES:
        raise ParameterError(f"{where}.type = {kind!r}; valid types: {', '.join(_SEGMENT_TYPES)}")
    required, optional, build = _SEGMENT_TYPES[kind]
    for key in table:
        if key != "type" and key not in required + optional:
            valid = ", ".join(required + optional)
            raise ParameterError(f"unknown key {where}.{key} for a {kind}; valid: {valid}")
    for key in required:
        if key not in table:
            raise ParameterError(f"{where}.{key} is missing (a {kind} needs {', '.join(required)})")
    try:
        return build(table)
    except (ParameterError, TypeError, ValueError) as exc:
        raise ParameterError(f"{where}: {exc}") from exc


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


def trajectory_toml(
    tables: list[dict[str, Any]], name: str, transfer_duration: float = DEFAULT_TRANSFER_DURATION
) -> str:
    """A trajectory file of ``[[segment]]`` tables (by the file's keys: strings, numbers
    and lists of them, nested), as `trajectory_from_toml` reads it."""
    lines = [f"name = {_toml_value(name)}", f"transfer_duration = {transfer_duration!r}"]
    for table in tables:
        lines += ["", "[[segment]]"]
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


def trajectory_from_toml(path: str | Path) -> Sequence:
    """Load a trajectory file (format in this module's docstring)."""
    path = Path(path)
    data = read_toml(path, "trajectory")
    try:
        for key in data:
            if key not in ("segment", "transfer_duration", "name"):
                raise ParameterError(f"unknown key {key}; valid: segment, transfer_duration, name")
        tables = data.get("segment", [])
        if not isinstance(tables, list) or not tables:
            raise ParameterError("no [[segment]] tables")
        return trajectory_from_tables(
            tables, str(data.get("name", path.stem)),
            data.get("transfer_duration", DEFAULT_TRANSFER_DURATION),
        )  # fmt: skip
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from exc


def trajectory_from_tables(
    tables: list[dict[str, Any]], name: str, transfer_duration: float = DEFAULT_TRANSFER_DURATION
) -> Sequence:
    """The trajectory of a file's ``[[segment]]`` tables (as dicts, by the file's keys)."""
    pieces = [_segment_from_table(i, table) for i, table in enumerate(tables)]
    return Sequence(pieces, transfer_duration=transfer_duration, name=name)


def trajectory_preset(name: str) -> Sequence:
    """A shipped trajectory: `TRAJECTORY_PRESETS`."""
    if name == "paper":
        return paper_trajectory()
    raise ParameterError(f"unknown trajectory {name!r}; valid: {', '.join(TRAJECTORY_PRESETS)}")


def load_trajectory(name: str, folder: Path | None = None) -> Sequence:
    """A preset by name (`TRAJECTORY_PRESETS`), else a TOML file (relative to ``folder``)."""
    if name in TRAJECTORY_PRESETS:
        return trajectory_preset(name)
    path = Path(folder or ".") / name
    if not path.exists() and path.suffix != ".toml":  # a mistyped preset, most likely
        raise ParameterError(
            f"trajectory {name!r} is neither a preset ({', '.join(TRAJECTORY_PRESETS)}) "
            f"nor a file ({path} does not exist)"
        )
    return trajectory_from_toml(path)
