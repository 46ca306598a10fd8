"""Geometric paths of the platform centre, by arc length, and a path with its timing.

A `BlendedPath` runs through waypoints on straight lines; at each corner a circular
arc of ``blend_radius`` tangent to both lines rounds it (the lines shortened by
r tan(turn / 2) each side), or, with a radius of 0, the platform stops there (a
corner it cannot take at speed); where the path turns back on itself (a pick and its
place), it stops whatever the radius. It is parametrised by its arc length s (m), so that
|p'(s)| = 1 and p''(s) is the curvature vector: the velocity is p' s_dot and the
acceleration p' s_ddot + p'' s_dot^2.

`TimedPath` is a path and its timing: s_dot (m/s) at a grid of s, with s_ddot constant
on each interval between grid points (what ``maryland plan`` computes: TOPP-RA's
parametrisation), so that s(t) is exactly quadratic in t on each. It is a trajectory
segment (type ``path``, `..setup.trajectory`) from rest to rest.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...fileio import read_toml

#: Turns below this (rad) are straight on: no blend and no stop.
STRAIGHT_TURN = 1e-9
#: A corner's turn above this (rad) reverses the path: a stop whatever the blend radius.
REVERSAL_TURN = math.pi - 1e-3
#: Keys of a path file: its waypoints (m) and the corners' blend radius (m).
PATH_KEYS = ("waypoints", "blend_radius")

PathPoints = tuple[np.ndarray, np.ndarray, np.ndarray]  # p, p' and p'' at each s, (N, 3)


@dataclass(frozen=True)
class _Piece:
    """A line (``radius`` 0) or an arc of the path, from arc length ``start``.

    A line is ``origin + sigma tangent``; an arc of ``radius`` r turns from
    ``tangent`` towards ``normal`` about ``origin`` (its centre) by sigma / r.
    """

    start: float
    length: float
    origin: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    radius: float


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


@dataclass(frozen=True)
class BlendedPath:
    """Straight lines through ``waypoints`` (m, (K, 3), K >= 2), each corner rounded by a
    circular arc of ``blend_radius`` (m) or, with 0, a stop.

    Attributes
    ----------
    length : float, m
        The path's arc length.
    stops : ndarray, shape (S,), m
        Where on the path the platform must stop (the unrounded corners).
    breaks : ndarray, m
        Where its pieces meet (lines and arcs): the curvature jumps there.
    """

    waypoints: np.ndarray
    blend_radius: float = 0.0
    pieces: tuple[_Piece, ...] = field(init=False, repr=False)
    stops: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        points = np.asarray(self.waypoints, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
            raise ParameterError(
                f"waypoints = {points.tolist()}: a path needs at least two [x, y, z] points (m)"
            )
        if not np.isfinite(points).all():
            raise ParameterError(f"waypoints = {points.tolist()}: each must be finite (m)")
        legs = np.diff(points, axis=0)
        lengths = np.linalg.norm(legs, axis=1)
        if (lengths == 0).any():
            k = int(np.argmax(lengths == 0))
            raise ParameterError(
                f"waypoints {k + 1} and {k + 2} are the same point {points[k].tolist()} m: a "
                "path's legs need a length"
            )
        r = self.blend_radius
        if isinstance(r, bool) or not (isinstance(r, int | float) and math.isfinite(r) and r >= 0):
            raise ParameterError(f"blend_radius = {r!r} m must be finite and >= 0 (0: stop)")
        object.__setattr__(self, "waypoints", points)
        directions = legs / lengths[:, None]
        turns = np.arccos(np.clip(np.sum(directions[:-1] * directions[1:], axis=1), -1, 1))
        # a corner that turns the path back on itself is a stop, rounded or not
        rounded = (turns > STRAIGHT_TURN) & (turns <= REVERSAL_TURN) & (r > 0)
        cut = np.where(rounded, r * np.tan(turns / 2), 0.0)  # each line shortened by it
        cut = np.r_[0.0, cut, 0.0]
        for k, length in enumerate(lengths):
            if cut[k] + cut[k + 1] > length * (1 + 1e-12):
                tangents = (math.tan(turns[k - 1] / 2) if k > 0 and rounded[k - 1] else 0.0) + (
                    math.tan(turns[k] / 2) if k < len(turns) and rounded[k] else 0.0
                )
                fit = length / tangents
                raise ParameterError(
                    f"blend_radius = {r:g} m does not fit the leg from waypoint {k + 1} to "
                    f"{k + 2} ({length:g} m long): its corners' arcs need {cut[k] + cut[k + 1]:g} "
                    f"m of it; at most {fit:.6g} m"
                )
        pieces: list[_Piece] = []
        stops: list[float] = []
        s = 0.0
        for k, length in enumerate(lengths):
            straight = length - cut[k] - cut[k + 1]
            origin = points[k] + cut[k] * directions[k]
            if straight > 0:
                pieces.append(_Piece(s, straight, origin, directions[k], directions[k], 0.0))
                s += straight
            if k == len(turns):
                break
            if rounded[k]:
                incoming, outgoing = directions[k], directions[k + 1]
                normal = _unit(outgoing - (outgoing @ incoming) * incoming)
                start = points[k + 1] - cut[k + 1] * incoming
                arc = r * turns[k]
                pieces.append(_Piece(s, arc, start + r * normal, incoming, normal, r))
                s += arc
            elif turns[k] > STRAIGHT_TURN:
                stops.append(s)
        object.__setattr__(self, "pieces", tuple(pieces))
        object.__setattr__(self, "stops", np.array(stops))

    @property
    def length(self) -> float:
        """Arc length, m."""
        return self.pieces[-1].start + self.pieces[-1].length

    @property
    def breaks(self) -> np.ndarray:
        """Where the pieces meet, m (the start of each but the first)."""
        return np.array([piece.start for piece in self.pieces[1:]])

    def cache_key(self) -> Hashable:
        return ("path", self.waypoints.shape, self.waypoints.tobytes(), float(self.blend_radius))

    def evaluate(self, s: np.ndarray) -> PathPoints:
        """p(s), p'(s), p''(s) at arc lengths ``s`` (shape (N,), m; clipped to the path),
        each (N, 3): m, 1, 1/m. At a piece's start, the piece that starts there."""
        s = np.clip(np.asarray(s, dtype=float).reshape(-1), 0.0, self.length)
        starts = np.array([piece.start for piece in self.pieces])
        index = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(self.pieces) - 1)
        p, d1, d2 = (np.empty((len(s), 3)) for _ in range(3))
        for k, piece in enumerate(self.pieces):
            rows = index == k
            if not rows.any():
                continue
            sigma = (s[rows] - piece.start)[:, None]
            if piece.radius == 0:
                p[rows] = piece.origin + sigma * piece.tangent
                d1[rows] = piece.tangent
                d2[rows] = 0.0
            else:  # about the centre: -r cos(a) normal + r sin(a) tangent
                angle = sigma / piece.radius
                cos, sin = np.cos(angle), np.sin(angle)
                p[rows] = piece.origin + piece.radius * (sin * piece.tangent - cos * piece.normal)
                d1[rows] = cos * piece.tangent + sin * piece.normal
                d2[rows] = (cos * piece.normal - sin * piece.tangent) / piece.radius
        return p, d1, d2


def line_path(start: Any, end: Any) -> BlendedPath:
    """The straight line from ``start`` to ``end`` (m)."""
    return BlendedPath(np.array([start, end], dtype=float))


def path_from_toml(path: str | Path) -> BlendedPath:
    """A path file: ``waypoints = [[x, y, z], ...]`` (m) and ``blend_radius`` (m, default
    0: a stop at each corner)."""
    path = Path(path)
    data = read_toml(path, "path")
    for key in data:
        if key not in PATH_KEYS:
            raise ParameterError(f"{path}: unknown key {key}; valid: {', '.join(PATH_KEYS)}")
    if "waypoints" not in data:
        raise ParameterError(f"{path}: waypoints is missing (waypoints = [[x, y, z], ...], m)")
    try:
        waypoints = np.asarray(data["waypoints"], dtype=float)
    except (ValueError, TypeError):
        raise ParameterError(
            f"{path}: waypoints = {data['waypoints']!r} must be [x, y, z] rows of numbers (m)"
        ) from None
    try:
        return BlendedPath(waypoints, data.get("blend_radius", 0.0))
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from exc


@dataclass(frozen=True)
class TimedPath:
    """A path and its timing: ``s_dot`` (m/s) at the grid ``s`` (m), s_ddot constant on each
    interval, from rest to rest (a trajectory segment).

    Parameters
    ----------
    path : BlendedPath
    s : ndarray, shape (N,), m
        Increasing, from 0 to the path's length.
    s_dot : ndarray, shape (N,), m/s
        >= 0, 0 at both ends; two neighbours are not both 0.
    """

    path: BlendedPath
    s: np.ndarray
    s_dot: np.ndarray
    times: np.ndarray = field(init=False, repr=False)
    s_ddot: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.s, dtype=float)
        v = np.asarray(self.s_dot, dtype=float)
        if s.ndim != 1 or v.shape != s.shape or len(s) < 2:
            raise ParameterError(
                f"a timed path's s and s_dot must be lists of one length >= 2 (got {s.shape} "
                f"and {v.shape})"
            )
        if not (np.isfinite(s).all() and np.isfinite(v).all()):
            raise ParameterError("a timed path's s and s_dot must be finite numbers")
        if (np.diff(s) <= 0).any() or abs(s[0]) > 1e-12 or abs(s[-1] - self.path.length) > 1e-9:
            raise ParameterError(
                f"a timed path's s must increase from 0 to the path's length {self.path.length:.9g}"
                f" m (got {s[0]:g} to {s[-1]:.9g})"
            )
        if (v < 0).any() or v[0] != 0 or v[-1] != 0 or ((v[1:] == 0) & (v[:-1] == 0)).any():
            raise ParameterError(
                "a timed path's s_dot must be >= 0, 0 at both ends (rest to rest), and never 0 "
                "at two neighbours"
            )
        at = np.clip(np.searchsorted(s, self.path.stops), 0, len(s) - 1)
        held = (np.abs(s[at] - self.path.stops) <= 1e-12) & (v[at] == 0)
        if not held.all():
            stop = float(self.path.stops[np.argmin(held)])
            raise ParameterError(
                f"a timed path stops at its path's corner s = {stop:.9g} m: s must hold that "
                "point, with s_dot 0 there"
            )
        ds = np.diff(s)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "s_dot", v)
        object.__setattr__(self, "s_ddot", (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds))
        object.__setattr__(self, "times", np.r_[0.0, np.cumsum(2 * ds / (v[1:] + v[:-1]))])

    @property
    def duration(self) -> float:
        """s."""
        return float(self.times[-1])

    def cache_key(self) -> Hashable:
        return ("timed path", self.path.cache_key(), self.s.tobytes(), self.s_dot.tobytes())

    def arc(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, s_dot, s_ddot at local times ``tau`` (s; clipped to the duration), each (N,)."""
        tau = np.clip(np.asarray(tau, dtype=float).reshape(-1), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.times, tau, side="right") - 1, 0, len(self.s) - 2)
        h, a, v0 = tau - self.times[k], self.s_ddot[k], self.s_dot[k]
        return self.s[k] + v0 * h + 0.5 * a * h**2, np.maximum(v0 + a * h, 0.0), a

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, p_dot, p_ddot) at local times ``tau``, each (N, 3)."""
        s, v, a = self.arc(tau)
        p, d1, d2 = self.path.evaluate(s)
        return p, d1 * v[:, None], d1 * a[:, None] + d2 * (v**2)[:, None]

    def table(self) -> dict[str, Any]:
        """The trajectory file's ``[[segment]]`` table of it (type ``path``)."""
        return {
            "type": "path",
            "waypoints": self.path.waypoints.tolist(),
            "blend_radius": float(self.path.blend_radius),
            "s": self.s.tolist(),
            "s_dot": self.s_dot.tolist(),
        }
