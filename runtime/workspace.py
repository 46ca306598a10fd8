"""The reachable workspace on a grid, with the conditioning of J, and its plots.

A grid point is reachable when the knee-out IK exists for all three limbs
(`maryland.runtime.robot.Robot.reachable`). Conditioning is the inverse
condition number of J (theta1_dot = J p_dot, rad/m; all three task
coordinates are lengths, so the ratio is unit-free): 1 where the robot moves
equally well in every direction, 0 at a singularity (the workspace boundary,
where a limb is stretched or folded flat, has J unbounded).

The default box is above the base plane (z >= 0, where the working mode puts
the platform; the IK's mirror image below the base is not drawn) and wide
enough for any point a limb can reach.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from maryland.runtime.errors import ParameterError
from maryland.runtime.robot import Robot
from maryland.runtime.trajectory import Trajectory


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
    """A box (m) that holds every reachable point above the base plane (loose)."""
    g = robot.params
    reach = g.a + g.b + g.d + g.e
    radius = reach + abs(g.r - g.h) + abs(g.s) + abs(g.f)
    return ((-radius, radius), (-radius, radius), (0.0, reach))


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
    resolution: int = 41,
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


def check_trajectory(robot: Robot, trajectory: Trajectory, dt: float = 1e-3) -> TrajectoryCheck:
    """Sample ``trajectory`` every ``dt`` s and mark the points the IK reaches."""
    t = np.linspace(0.0, trajectory.duration, max(2, round(trajectory.duration / dt) + 1))
    p = trajectory.evaluate(t)[0]
    return TrajectoryCheck(t=t, p=p, inside=robot.reachable(p))


def render_workspace(
    workspace: WorkspaceMap, title: str, path: TrajectoryCheck | None = None
) -> dict[str, bytes]:
    """File name -> PNG bytes: three slices through the centre and a 3D view.

    Slices are the grid planes nearest x = 0, y = 0 and the middle z of the
    reachable set, coloured by 1/cond(J), unreachable cells blank. A
    trajectory is drawn in every view: solid inside, red crosses outside.
    """
    # plots selects Matplotlib's Agg backend before importing pyplot.
    from maryland.runtime.plots import plt, png_bytes

    w = workspace
    ix, iy = int(np.argmin(np.abs(w.x))), int(np.argmin(np.abs(w.y)))
    reachable_z = np.flatnonzero(w.reachable.any(axis=(0, 1)))
    iz = int(reachable_z[reachable_z.size // 2]) if reachable_z.size else w.z.size // 2
    slices = (
        ("x-z plane at y = {:.3g} m", w.x, w.z, w.conditioning[:, iy, :], w.y[iy], (0, 2)),
        ("y-z plane at x = {:.3g} m", w.y, w.z, w.conditioning[ix, :, :], w.x[ix], (1, 2)),
        ("x-y plane at z = {:.3g} m", w.x, w.y, w.conditioning[:, :, iz], w.z[iz], (0, 1)),
    )
    figure, axes = plt.subplots(1, 3, figsize=(14, 4.6), layout="constrained")
    images = []
    for axis, (label, u, v, values, level, (a, b)) in zip(axes, slices, strict=True):
        image = axis.pcolormesh(u, v, values.T, vmin=0, vmax=1, cmap="viridis", shading="nearest")
        if path is not None:
            _draw_path(axis, path, a, b)
        level = 0.0 if abs(level) < 1e-12 else level  # a grid line on the axis
        axis.set(title=label.format(level), xlabel=f"{'xyz'[a]} [m]", ylabel=f"{'xyz'[b]} [m]")
        axis.set_aspect("equal")
        images.append(image)
    figure.colorbar(images[0], ax=axes, label="1 / cond(J)", shrink=0.85)
    figure.suptitle(f"Reachable workspace: {title}")
    figures = {"workspace_slices.png": png_bytes(figure, tight=False)}

    figure = plt.figure(figsize=(7, 6))
    axis = figure.add_subplot(projection="3d")
    points = w.points()[w.reachable.ravel()]
    stride = max(1, points.shape[0] // 6000)  # a readable cloud, not every point
    values = w.conditioning.ravel()[w.reachable.ravel()]
    cloud = axis.scatter(*points[::stride].T, c=values[::stride], vmin=0, vmax=1, s=3,
                         alpha=0.25, cmap="viridis")  # fmt: skip
    if path is not None:
        axis.plot(*path.p.T, color="black", linewidth=1.5, label="trajectory")
        outside = path.p[~path.inside]
        if outside.size:
            axis.scatter(*outside.T, color="red", marker="x", s=12, label="outside")
        axis.legend(loc="upper left")
    axis.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title=f"Workspace: {title}")
    figure.colorbar(cloud, ax=axis, label="1 / cond(J)", shrink=0.7)
    figures["workspace_3d.png"] = png_bytes(figure)
    return figures


def _draw_path(axis, path: TrajectoryCheck, a: int, b: int) -> None:
    axis.plot(path.p[:, a], path.p[:, b], color="white", linewidth=2.5)
    axis.plot(path.p[:, a], path.p[:, b], color="black", linewidth=1.0)
    outside = path.p[~path.inside]
    if outside.size:
        axis.plot(outside[:, a], outside[:, b], "x", color="red", markersize=4)
