"""PNG plots of a run (the paper's Figures 6-8, the joint traces) and of a sweep.

Rendered with Matplotlib's Agg backend (selected here, once, for every
picture the package draws) into bytes, so the callers can write each file
atomically. The ``paper`` trajectory is a reconstruction of the paper's
(derive/CONVENTIONS.md section 6), and the titles say so.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from ..loop.metrics import METRICS_BY_NAME
from ..sim.execution.result import SimulationResult
from ..sim.setup.trajectory import trajectory_label

if TYPE_CHECKING:
    from ..studies.sensitivity import Sensitivity

#: Characters per line of a plot's title (wrapped beyond).
TITLE_WIDTH = 60
#: Most points a sweep's summary draws per factor.
SUMMARY_POINTS = 100_000


def png_bytes(figure: plt.Figure, tight: bool = True) -> bytes:
    """The figure as PNG bytes (110 dpi), closed afterwards; ``tight`` runs tight_layout."""
    buffer = io.BytesIO()
    if tight:
        figure.tight_layout()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    return buffer.getvalue()


def _title(axis: plt.Axes, text: str) -> None:
    """A title wrapped to the axes' width, so that a long trajectory name is not cut off."""
    axis.set_title(textwrap.fill(text, TITLE_WIDTH), fontsize="medium")


def _legend_outside(axis: plt.Axes) -> None:
    """The legend right of the axes, where it cannot cover a curve."""
    axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def render_all(result: SimulationResult, linear: np.ndarray | None = None) -> dict[str, bytes]:
    """File name -> PNG bytes for every plot of a run.

    Task-space positions and errors are drawn in mm (the errors are a few mm
    on a path of tens), joint quantities in their SI units.
    """
    t = result.t
    label = trajectory_label(result.settings.trajectory.name)
    figures: dict[str, bytes] = {}

    figure, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6))
    for axis, name, ref, act in zip(axes, "xyz", result.p_ref.T, result.p.T, strict=True):
        axis.plot(t, ref * 1e3, label="desired")
        axis.plot(t, act * 1e3, "--", label="actual")
        axis.set_ylabel(f"p_{name} [mm]")
    _title(axes[0], f"Platform position: {label}")
    _legend_outside(axes[0])
    axes[-1].set_xlabel("t [s]")
    figures["trajectory_xyz.png"] = png_bytes(figure)

    figure, axis = plt.subplots(figsize=(8, 3.5))
    millimetres = result.position_error * 1e3
    distance = np.linalg.norm(millimetres, axis=1)  # drawn first and wide: axes show on top
    axis.plot(t, distance, color="0.75", linewidth=4, label="|p_ref - p|")
    for name, values in zip("xyz", millimetres.T, strict=True):
        axis.plot(t, values, linewidth=1.2, label=f"{name}")
    axis.set(xlabel="t [s]", ylabel="p_ref - p [mm]")
    _title(axis, "Platform position error")
    _legend_outside(axis)
    figures["position_error.png"] = png_bytes(figure)

    figure, axis = plt.subplots(figsize=(8, 3.5))
    axis.plot(t, result.theta_ref[:, 0])
    axis.set(xlabel="t [s]", ylabel="theta11 [rad]")
    _title(axis, f"Desired theta11 from the IK: {label}")
    figures["theta11_desired.png"] = png_bytes(figure)

    figure, axis = plt.subplots(figsize=(8, 3.5))
    axis.plot(t, result.theta_ref[:, 0], label="desired")
    axis.plot(t, result.theta1[:, 0], "--", label="nonlinear model\n(coupled, 3 limbs)")
    if linear is not None:
        axis.plot(t, linear, ":", label="linear single-link\nmodel (paper)")
    axis.set(xlabel="t [s]", ylabel="theta11 [rad]")
    _title(axis, "Desired vs actual theta11")
    _legend_outside(axis)
    figures["theta11_tracking.png"] = png_bytes(figure)

    for name, values, unit, title in (
        ("joint_errors.png", result.error, "theta_ref - theta1 [rad]", "Joint errors"),
        ("voltages.png", result.voltage, "V [V]", "Motor voltages"),
        ("torques.png", result.tau, "tau [N m]", "Joint torques"),
    ):
        figure, axis = plt.subplots(figsize=(8, 3.5))
        for limb in range(3):
            axis.plot(t, values[:, limb], label=f"limb {limb + 1}")
        axis.set(xlabel="t [s]", ylabel=unit)
        _title(axis, title)
        _legend_outside(axis)
        figures[name] = png_bytes(figure)
    return figures


def compare_errors(runs: dict[str, SimulationResult]) -> bytes:
    """PNG of each run's joint errors (limb 1 solid, others thin), one colour per run."""
    figure, axis = plt.subplots(figsize=(8, 3.5))
    for (label, run), colour in zip(runs.items(), ("C0", "C1", "C2", "C3"), strict=False):
        axis.plot(run.t, run.error[:, 0], color=colour, label=f"{label}:\nlimb 1 (2, 3 thin)")
        axis.plot(run.t, run.error[:, 1:], color=colour, linewidth=0.6, alpha=0.6)
    axis.set(xlabel="t [s]", ylabel="theta_ref - theta1 [rad]")
    _title(axis, "Joint errors")
    _legend_outside(axis)
    return png_bytes(figure)


def sweep_summary(overview) -> bytes:
    """PNG of the worst-limb RMS error against each factor of a sweep's runs.

    ``overview`` is a `..studies.sweep_store.SweepOverview` (of `SUMMARY_POINTS`
    for a sweep's command): its sample's factor columns lie between ``variant``
    and ``status``; the title counts every row.
    """
    from ..studies.sweep import FACTOR_UNITS  # here: a run's plots need none of the sweeps

    table = overview.sample
    columns = table.column_names
    names = columns[columns.index("variant") + 1 : columns.index("status")]
    drawn = METRICS_BY_NAME["rms_error_rad"]  # per limb: the worst limb's is drawn
    worst = np.max([table[column].to_numpy() for column in drawn.columns], axis=0)
    figure, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.5), squeeze=False)
    for axis, name in zip(axes[0], names, strict=True):
        axis.plot(table[name].to_numpy(), worst, ".", markersize=2 if len(worst) > 5000 else 4)
        axis.set(xlabel=f"{name} [{FACTOR_UNITS[name]}]",
                 ylabel=f"worst-limb RMS error [{drawn.unit}]")  # fmt: skip
    ok = overview.rows - overview.failed
    shown = f" ({table.num_rows:,} drawn)" if table.num_rows < ok else ""
    figure.suptitle(
        f"{ok:,} runs{shown}"
        + (f", {overview.failed:,} failed (see the table)" if overview.failed else "")
    )
    return png_bytes(figure)


def sensitivity_chart(rows: Sequence[Sensitivity], value: float, cost_label: str) -> bytes:
    """PNG of each parameter's and gain's 1 % effect on the cost, in % of the cost."""
    shown = [row for row in rows if row.effect is not None][::-1]  # largest at the top
    figure, axis = plt.subplots(figsize=(8, 0.32 * len(shown) + 1.6))
    effects = [100 * (row.effect or 0.0) / value for row in shown]
    colours = ["tab:red" if effect > 0 else "tab:blue" for effect in effects]
    axis.barh([f"{row.name} [{row.unit}]" for row in shown], effects, color=colours)
    axis.axvline(0.0, color="0.3", linewidth=0.8)
    axis.set_xlabel(f"change of the {cost_label} for +1 % of the value [% of {value:.4g} rad]")
    _title(axis, "Sensitivity of the tracking (red: +1 % makes it worse)")
    return png_bytes(figure)
