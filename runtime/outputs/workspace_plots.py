"""Pictures of a workspace map (`..studies.workspace`): slices and a 3D cloud, PNG bytes."""

from __future__ import annotations

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D

from ..studies.workspace import TrajectoryCheck, WorkspaceMap
from .plots import plt, png_bytes  # plots selects Matplotlib's Agg backend

#: Most reachable points the 3D view draws (an even subsample beyond).
CLOUD_POINTS = 5000


def render_workspace(
    workspace: WorkspaceMap, title: str, path: TrajectoryCheck | None = None
) -> dict[str, bytes]:
    """File name -> PNG bytes: three slices through the centre and a 3D view.

    Slices are the grid planes nearest x = 0, y = 0 and the middle z of the
    reachable set, coloured by 1/cond(J), unreachable cells blank. A
    trajectory is drawn in every view: in the slices projected onto the
    plane (and labelled so), in 3D as it is; red crosses where it leaves the
    workspace.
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
    if path is not None:
        axes[0].legend(
            handles=[Line2D([], [], color="black", label="trajectory, projected onto each plane")],
            loc="upper left", bbox_to_anchor=(0.0, -0.14), frameon=False,
        )  # fmt: skip
    figure.suptitle(f"Reachable workspace: {title} ({_volume(workspace)})")
    figures = {"workspace_slices.png": png_bytes(figure, tight=False)}

    figure = plt.figure(figsize=(7.5, 6))
    axis = figure.add_subplot(projection="3d")
    points = w.points()[w.reachable.ravel()]
    stride = max(1, points.shape[0] // CLOUD_POINTS)  # a readable cloud, not every point
    values = w.conditioning.ravel()[w.reachable.ravel()]
    axis.scatter(*points[::stride].T, c=values[::stride], vmin=0, vmax=1, s=6,
                 alpha=0.45, cmap="viridis", depthshade=False, edgecolors="none")  # fmt: skip
    if path is not None:
        axis.plot(*path.p.T, color="black", linewidth=1.5, label="trajectory")
        outside = path.p[~path.inside]
        if outside.size:
            axis.scatter(*outside.T, color="red", marker="x", s=12, label="outside")
        axis.legend(loc="upper left")
    axis.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    axis.set_title(f"Workspace: {title} ({_volume(workspace)})", fontsize="medium")
    axis.set_box_aspect((1, 1, 1))
    # The bar from the colour map itself: opaque, though the cloud is drawn see-through.
    scale = ScalarMappable(Normalize(0.0, 1.0), cmap="viridis")
    figure.colorbar(scale, ax=axis, label="1 / cond(J)", shrink=0.7, pad=0.1)
    figures["workspace_3d.png"] = png_bytes(figure)
    return figures


def _volume(workspace: WorkspaceMap) -> str:
    """The reachable volume in the units people quote: m^3 and litres."""
    return f"{workspace.volume:.3g} m^3 = {workspace.volume * 1e3:.3g} L reachable"


def _draw_path(axis, path: TrajectoryCheck, a: int, b: int) -> None:
    axis.plot(path.p[:, a], path.p[:, b], color="white", linewidth=2.5)
    axis.plot(path.p[:, a], path.p[:, b], color="black", linewidth=1.0)
    outside = path.p[~path.inside]
    if outside.size:
        axis.plot(outside[:, a], outside[:, b], "x", color="red", markersize=4)
