"""Pictures of a workspace map (`..studies.workspace`): slices and a 3D cloud, PNG bytes."""

from __future__ import annotations

import numpy as np

from ..studies.workspace import TrajectoryCheck, WorkspaceMap
from .plots import plt, png_bytes  # plots selects Matplotlib's Agg backend


def render_workspace(
    workspace: WorkspaceMap, title: str, path: TrajectoryCheck | None = None
) -> dict[str, bytes]:
    """File name -> PNG bytes: three slices through the centre and a 3D view.

    Slices are the grid planes nearest x = 0, y = 0 and the middle z of the
    reachable set, coloured by 1/cond(J), unreachable cells blank. A
    trajectory is drawn in every view: solid inside, red crosses outside.
    """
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
