"""The picture of a calibration (``maryland calibrate``): each pose's position residual
over the workspace, at the start and at the estimates."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from ..studies.calibration import Calibration
from .plots import png_bytes

#: um per m, for the residuals.
MICROMETRE = 1e6


def calibration_chart(result: Calibration) -> bytes:
    """PNG: the measured poses seen from above (x, y) and from the side (x, z), each
    coloured by its residual's length (um) at the start (top) and after (bottom); the
    held-out poses are squares."""
    figure, axes = plt.subplots(2, 2, figsize=(11, 9), squeeze=False)
    positions = result.positions * 1e3
    rows = (
        ("start", result.residuals_before, result.rms_before, result.holdout_rms_before),
        ("calibrated", result.residuals_after, result.rms_after, result.holdout_rms_after),
    )
    for row, (label, residuals, rms, holdout_rms) in enumerate(rows):
        length = np.linalg.norm(residuals, axis=1) * MICROMETRE
        held = f", held out {holdout_rms * MICROMETRE:.1f} um" if holdout_rms is not None else ""
        for column, (j, name) in enumerate(((1, "y"), (2, "z"))):
            axis = axes[row, column]
            for rows_of, marker in ((~result.held_out, "o"), (result.held_out, "s")):
                shown = axis.scatter(
                    positions[rows_of, 0], positions[rows_of, j], c=length[rows_of], marker=marker,
                    cmap="viridis", vmin=0.0, vmax=float(length.max()), s=28,
                )  # fmt: skip
            axis.set(xlabel="x [mm]", ylabel=f"{name} [mm]",
                     title=f"{label}: |residual|, RMS {rms * MICROMETRE:.1f} um{held}")  # fmt: skip
            figure.colorbar(shown, ax=axis, label="|measured - model| [um]")
    return png_bytes(figure)
