"""The reachable workspace on a grid, with the conditioning of J.

A grid point is reachable when the knee-out IK exists for all three limbs
(`..model.robot.Robot.reachable`). Conditioning is the inverse
condition number of J (theta1_dot = J p_dot, rad/m; all three task
coordinates are lengths, so the ratio is unit-free): 1 where the robot moves
equally well in every direction, 0 at a singularity (the workspace boundary,
where a limb is stretched or folded flat, has J unbounded).

The default box is above the base plane (z >= 0, where the working mode puts
the platform; the IK's mirror image below the base is not drawn) and wide
enough for any point a limb can reach. `..outputs.workspace_plots` draws the
map.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.robot import Robot
from ..sim.setup.settings import DEFAULT_DT
from ..sim.setup.trajectory import Trajectory

#: The least inverse condition number of J at a pose (1 isotropic, 0 singular).
MIN_CONDITIONING = 0.1

#: Grid lines per axis unless told otherwise.
DEFAULT_RESOLUTION = 41


@dataclass(frozen=True)
class WorkspaceMap:
    """Reachability and conditioning on a grid.

    Attributes
    ----------
    x, y, z : ndarray, shapes (nx,), (ny,), (nz,), m
        Grid lines.
    reachable : ndarray of bool, shape (nx, ny, nz)
    conditioning : ndarray, shape (nx, ny, nz)
        1 / cond(J) in [0, 1]; NaN where unreachable.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    reachable: np.ndarray
    conditioning: np.ndarray

    @property
    def cell_volume(self) -> float:
        """Volume of one grid cell, m^3."""
        return float(np.prod([np.diff(axis[:2])[0] for axis in (self.x, self.y, self.z)]))

    @property
    def volume(self) -> float:
        """Reachable volume estimated by counting cells, m^3."""
        return float(self.reachable.sum()) * self.cell_volume

    def points(self) -> np.ndarray:
        """Every grid point, shape (nx * ny * nz, 3), m, in the arrays' C order."""
        return grid_points(self.x, self.y, self.z)

    def to_npz(self) -> bytes:
        """The map as NPZ bytes (keys x, y, z, reachable, conditioning)."""
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer, allow_pickle=False, x=self.x, y=self.y, z=self.z,
            reachable=self.reachable, conditioning=self.conditioning,
        )  # fmt: skip
        return buffer.getvalue()


def grid_points(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The points of the grid x by y by z, shape (nx * ny * nz, 3), C order (z fastest)."""
    grids = np.meshgrid(x, y, z, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def enclosing_bounds(robot: Robot) -> tuple[tuple[float, float], ...]:
    """A box (m) that holds every reachable point above the base plane (loose): the
    farthest limb's."""
    g = robot.params
    reaches = [a + b + d + e for a, b, d, e in zip(g.a, g.b, g.d, g.e, strict=True)]
    radius = max(
        reach + abs(r - h) + abs(s) + abs(f)
        for reach, r, h, s, f in zip(reaches, g.r, g.h, g.s, g.f, strict=True)
    )
    return ((-radius, radius), (-radius, radius), (0.0, max(reaches)))


def usable(robot: Robot, points: np.ndarray, margin: float) -> np.ndarray:
    """Which ``points`` ((n, 3), m) are reachable ``margin`` away along each axis and
    ``margin`` above the base plane, with J's inverse condition number at least
    `MIN_CONDITIONING` (bool, (n,))."""
    keep = robot.reachable(points) & (points[:, 2] >= margin)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            step = np.zeros(3)
            step[axis] = sign * margin
            keep &= robot.reachable(points + step)
    if keep.any():
        conditioning = 1.0 / np.linalg.cond(robot.jacobian(points[keep]))
        keep[np.flatnonzero(keep)[conditioning < MIN_CONDITIONING]] = False
    return keep


def default_bounds(robot: Robot, probe: int = 25) -> tuple[tuple[float, float], ...]:
    """The reachable set's bounding box (m), found on a ``probe``^3 grid, one probe cell wider.

    x and y are symmetric about 0 (so an odd resolution has grid lines on the
    axes for the slices); z stays at or above the base plane.
    """
    loose = enclosing_bounds(robot)
    axes = [np.linspace(lo, hi, probe) for lo, hi in loose]
    points = grid_points(*axes)
    inside = points[robot.reachable(points)]
    if inside.size == 0:
        return loose
    cells = [axis[1] - axis[0] for axis in axes]
    low, high = inside.min(axis=0) - cells, inside.max(axis=0) + cells
    half_x, half_y = (max(abs(low[k]), abs(high[k])) for k in (0, 1))
    return ((-half_x, half_x), (-half_y, half_y), (max(0.0, low[2]), high[2]))


def compute_workspace(
    robot: Robot,
    resolution: int = DEFAULT_RESOLUTION,
    bounds: tuple[tuple[float, float], ...] | None = None,
) -> WorkspaceMap:
    """Reachability and 1/cond(J) on a ``resolution``^3 grid over ``bounds``.

    Parameters
    ----------
    robot : Robot
        Geometry (masses not needed).
    resolution : int
        Grid lines per axis, at least 3. Odd values put a grid line on x = 0 and y = 0.
    bounds : ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)), m, optional
        Default `default_bounds`.
    """
    if not (isinstance(resolution, int) and 3 <= resolution <= 301):
        raise ParameterError(f"resolution = {resolution!r} must be a whole number in [3, 301]")
    bounds = bounds or default_bounds(robot)
    if len(bounds) != 3 or any(not lo < hi for lo, hi in bounds):
        raise ParameterError(f"bounds = {bounds!r} must be three (low, high) pairs, low < high (m)")
    x, y, z = (np.linspace(lo, hi, resolution) for lo, hi in bounds)
    points = grid_points(x, y, z)
    reachable = robot.reachable(points)
    conditioning = np.full(points.shape[0], np.nan)
    if reachable.any():
        singular_values = np.linalg.svd(robot.jacobian(points[reachable]), compute_uv=False)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = singular_values[:, -1] / singular_values[:, 0]
        conditioning[reachable] = np.nan_to_num(ratio, nan=0.0)
    shape = (resolution,) * 3
    return WorkspaceMap(x, y, z, reachable.reshape(shape), conditioning.reshape(shape))


@dataclass(frozen=True)
class TrajectoryCheck:
    """A trajectory sampled against the workspace.

    Attributes
    ----------
    t : ndarray, shape (N,), s
    p : ndarray, shape (N, 3), m
    inside : ndarray of bool, shape (N,)
    """

    t: np.ndarray
    p: np.ndarray
    inside: np.ndarray

    @property
    def first_outside(self) -> float | None:
        """The first sampled time outside the workspace, s, or None."""
        outside = np.flatnonzero(~self.inside)
        return float(self.t[outside[0]]) if outside.size else None


def check_trajectory(
    robot: Robot, trajectory: Trajectory, dt: float = DEFAULT_DT
) -> TrajectoryCheck:
    """Sample ``trajectory`` every ``dt`` s and mark the points the IK reaches."""
    t = np.linspace(0.0, trajectory.duration, max(2, round(trajectory.duration / dt) + 1))
    p = trajectory.evaluate(t)[0]
    return TrajectoryCheck(t=t, p=p, inside=robot.reachable(p))
