"""A robustness study's failures over its two most influential factors, drawn."""

from __future__ import annotations

import numpy as np

from ..studies.robustness import Robustness
from .plots import _legend_outside, _title, plt, png_bytes


def failures_chart(result: Robustness) -> bytes:
    """Each variant at its values of the two most influential factors (one factor: on a
    line), failed ones marked, as PNG bytes."""
    names = [name for name, _ in result.influence[:2]]
    figure, axis = plt.subplots(figsize=(7, 5))
    x = result.factors[names[0]]
    y = result.factors[names[1]] if len(names) > 1 else np.zeros_like(x)
    passed = ~result.failed
    axis.scatter(x[passed], y[passed], s=12, c="tab:blue", label="passes")
    axis.scatter(x[result.failed], y[result.failed], s=18, c="tab:red", marker="x",
                 label="fails")  # fmt: skip
    axis.set_xlabel(names[0])
    axis.set_ylabel(names[1] if len(names) > 1 else "")
    low, high = result.interval
    _title(axis, f"{result.failures} of {result.variants} variants fail: p = "
                 f"{result.probability:.3g}, 95 % [{low:.3g}, {high:.3g}]")  # fmt: skip
    axis.grid(True, alpha=0.3)
    _legend_outside(axis)
    return png_bytes(figure)
