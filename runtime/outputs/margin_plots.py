"""The stability margins along a trajectory, drawn (``maryland margins``)."""

from __future__ import annotations

import numpy as np

from ..sim.analysis.margins import Margins
from .plots import _legend_outside, _title, plt, png_bytes


def margins_chart(margins: Margins, label: str) -> bytes:
    """Each loop's disk margin, phase margin and delay margin over the trajectory's time
    (``label`` names the run), as PNG bytes."""
    t = np.array([pose.t for pose in margins.poses])
    figure, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    rows = (
        ("disk_margin", "disk margin alpha"),
        ("phase_margin_deg", "phase margin (deg)"),
        ("delay_margin_s", "delay margin (ms)"),
    )
    for axis, (name, text) in zip(axes, rows, strict=True):
        scale = 1e3 if name == "delay_margin_s" else 1.0
        for loop in range(3):
            values = [getattr(pose.loops[loop], name) * scale for pose in margins.poses]
            axis.plot(t, values, marker=".", label=f"loop {loop + 1}")
        if name == "disk_margin":
            simultaneous = [pose.simultaneous_disk_margin for pose in margins.poses]
            axis.plot(t, simultaneous, "k--", label="all loops at once")
        axis.set_ylabel(text)
        axis.grid(True, alpha=0.3)
        _legend_outside(axis)
    axes[-1].set_xlabel("t (s)")
    _title(axes[0], f"stability margins along the trajectory: {label}")
    return png_bytes(figure)
