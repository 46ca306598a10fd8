"""The picture of a fit (``maryland identify``): measured and simulated angles, and the
residual, over each log's time."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ..studies.identification import Identification
from .plots import png_bytes

#: mrad per rad, for the residual's axis.
MILLIRAD = 1e3


def identification_chart(result: Identification) -> bytes:
    """PNG: per log, the measured (dots) and the fitted (lines) theta1 of the three limbs,
    and below, their difference (mrad); held-out rows are shaded."""
    logs = result.logs
    sources = list(dict.fromkeys(log.source for log in logs))
    figure, axes = plt.subplots(2, len(sources), figsize=(8 * len(sources), 6), squeeze=False,
                                sharex="col")  # fmt: skip
    for column, source in enumerate(sources):
        angles, residual = axes[0, column], axes[1, column]
        for log in (log for log in logs if log.source == source):
            for limb in range(3):
                color = f"C{limb}"
                angles.plot(log.t, log.measured[:, limb], ".", markersize=1.5, color=color,
                            alpha=0.4)  # fmt: skip
                angles.plot(log.t, log.fitted[:, limb], "-", linewidth=0.8, color=color,
                            label=f"limb {limb + 1}" if not log.held_out else None)  # fmt: skip
                residual.plot(log.t, (log.measured[:, limb] - log.fitted[:, limb]) * MILLIRAD,
                              linewidth=0.5, color=color)  # fmt: skip
            if log.held_out:
                for axis in (angles, residual):
                    axis.axvspan(log.t[0], log.t[-1], color="0.9", zorder=0)
        angles.set(ylabel="theta1 [rad]", title=f"{source}: measured (dots) and fitted")
        residual.set(xlabel="t [s]", ylabel="measured - fitted [mrad]")
        angles.legend(fontsize=8, loc="best")
        rms = result.rms_fit_rad * MILLIRAD
        residual.axhline(0.0, color="k", linewidth=0.5)
        residual.set_title(f"RMS {rms:.3g} mrad" + ("" if np.isnan(result.rms_holdout_rad) else
                           f", held out (shaded) {result.rms_holdout_rad * MILLIRAD:.3g} mrad"),
                           fontsize=9)  # fmt: skip
    return png_bytes(figure)
