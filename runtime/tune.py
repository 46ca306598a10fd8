"""Search the LQR weights for the best nonlinear tracking (``maryland tune``).

The paper tunes its PID gains by LQR on the single-link linear model and
chooses Q and R "by trial and error". This search does the trials on the full
nonlinear coupled model: candidate weights (log-uniform Latin-hypercube
samples of diag(Q) and R within bounds, then a second, narrower round around
the best) become PID gains through `maryland.runtime.tuning.lqr_pid`, every
candidate runs in the batch simulator with the voltage limit applied, and the
objective is the worst limb's RMS joint error over the trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from maryland.runtime.batch import Variant, simulate_batch
from maryland.runtime.errors import ParameterError
from maryland.runtime.params import Params
from maryland.runtime.simulate import Controller
from maryland.runtime.trajectory import Trajectory
from maryland.runtime.tuning import LQRTuning, SingleLinkModel, lqr_pid

#: log10 bounds of (Q1, Q2, Q3, R) searched by default.
DEFAULT_BOUNDS = ((-2.0, 4.0), (-2.0, 4.0), (-2.0, 4.0), (-3.0, 0.0))


@dataclass(frozen=True)
class TuneResult:
    """Best weights found and how they compare with the paper's (Q = I, R = 0.01)."""

    best: LQRTuning
    best_rms: float  # rad, worst limb
    best_rms_quarter_step: float  # rad, the best gains rerun with dt / 4
    paper: LQRTuning
    paper_rms: float  # rad, worst limb
    evaluated: int
    failed: int

    @property
    def step_converged(self) -> bool:
        """True when the best result holds at a quarter of the step (within 10 %).

        Stiff gains can look good only through integration error; this reruns
        the winner with dt / 4 to tell.
        """
        return abs(self.best_rms_quarter_step - self.best_rms) <= 0.1 * self.best_rms

    @property
    def improvement(self) -> float:
        """paper RMS / best RMS (> 1 is better than the paper's weights)."""
        return self.paper_rms / self.best_rms


def _worst_rms(metrics: dict[str, object] | None) -> float:
    if metrics is None:
        return math.inf
    rms = metrics["rms_error_rad"]
    assert isinstance(rms, list)
    return float(max(rms))


def tune(
    params: Params,
    trajectory: Trajectory,
    voltage_limit: float = math.inf,
    candidates: int = 32,
    rounds: int = 2,
    seed: int = 0,
    bounds: tuple[tuple[float, float], ...] = DEFAULT_BOUNDS,
    dt: float = 1e-3,
    duration: float | None = None,
) -> TuneResult:
    """Search diag(Q) and R for the lowest worst-limb RMS error.

    Parameters
    ----------
    voltage_limit : float, V
        Applied in every run (saturation with anti-windup).
    candidates, rounds : int
        Candidates per round; each later round searches a box a quarter as
        wide (in log10) around the best so far.
    bounds : 4 pairs of float
        log10 bounds of Q1, Q2, Q3 and R.
    """
    if candidates < 1 or rounds < 1:
        raise ParameterError(f"candidates = {candidates} and rounds = {rounds} must be >= 1")
    model = SingleLinkModel.from_params(params)
    paper = lqr_pid(model)
    template = Controller(paper.gains, voltage_limit=voltage_limit)

    def evaluate(weights: list[np.ndarray], step: float = dt) -> list[float]:
        tunings = [lqr_pid(model, Q=10.0 ** w[:3], R=10.0 ** w[3]) for w in weights]
        variants = [Variant(params, gains=t.gains) for t in tunings]
        outcomes = simulate_batch(variants, trajectory, template, dt=step, duration=duration)
        return [_worst_rms(o.metrics) for o in outcomes]

    paper_rms = evaluate([np.array([0.0, 0.0, 0.0, -2.0])])[0]
    low, high = np.array(bounds, dtype=float).T
    best_weights, best_rms = np.array([0.0, 0.0, 0.0, -2.0]), paper_rms
    evaluated, failed = 1, 0
    for round_index in range(rounds):
        sample = qmc.LatinHypercube(d=4, seed=seed + round_index).random(candidates)
        weights = [low + (high - low) * row for row in sample]
        scores = evaluate(weights)
        evaluated += len(scores)
        failed += sum(1 for s in scores if not math.isfinite(s))
        k = int(np.argmin(scores))
        if scores[k] < best_rms:
            best_weights, best_rms = weights[k], scores[k]
        half_width = (high - low) / 8
        low = np.maximum(np.array(bounds)[:, 0], best_weights - half_width)
        high = np.minimum(np.array(bounds)[:, 1], best_weights + half_width)
    best = lqr_pid(model, Q=10.0 ** best_weights[:3], R=10.0 ** best_weights[3])
    quarter = evaluate([best_weights], step=dt / 4)[0]
    return TuneResult(best, best_rms, quarter, paper, paper_rms, evaluated, failed)
