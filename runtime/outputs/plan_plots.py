"""The picture of a plan (``maryland plan``): the phase plane and the motors' voltages."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np

from ..studies.planning import Plan
from .plots import png_bytes


def plan_chart(plan: Plan) -> bytes:
    """PNG: left, the phase plane (s_dot over s) with the maximum velocity curve and the
    planned profile; right, each motor's feedforward voltage over time (the full model's)
    against the supply and the part the plan may use."""
    figure, (phase, volts) = plt.subplots(1, 2, figsize=(13, 5))
    s = plan.s * 1e3
    limit = np.minimum(plan.s_dot_limit, 1.5 * max(plan.s_dot.max(), 1e-9))
    phase.plot(s, limit, color="0.6", label="velocity limit curve (clipped at 1.5x the peak)")
    phase.plot(s, plan.s_dot, color="C0", label=f"plan: {plan.duration * 1e3:.1f} ms")
    phase.set(xlabel="s [mm] along the path", ylabel="s_dot [m/s]",
              title="phase plane")  # fmt: skip
    phase.legend(loc="upper right")
    t = plan.samples["t"] * 1e3
    for j in range(3):
        volts.plot(t, plan.samples["voltage"][:, j], color=f"C{j}", label=f"motor {j + 1}")
    lines = ((plan.limits.voltage, "--", "supply"),
             (plan.limits.usable_voltage, ":", "supply less the margin"))  # fmt: skip
    for value, style, label in lines:
        if math.isfinite(value) and (style == "--" or plan.limits.margin > 0):
            for sign in (1, -1):
                volts.axhline(sign * value, color="k", linestyle=style,
                              label=label if sign > 0 else None)  # fmt: skip
    ignored = f" (planned without {', '.join(plan.ignored)})" if plan.ignored else ""
    volts.set(xlabel="t [ms]", ylabel="V [V]",
              title=f"feedforward voltage by the full model{ignored}")  # fmt: skip
    volts.legend(loc="upper right")
    figure.tight_layout()
    return png_bytes(figure)
