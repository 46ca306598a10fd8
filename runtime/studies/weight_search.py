"""Search the LQR weights for the best nonlinear tracking (``maryland tune``).

The paper tunes its PID gains by LQR on the single-link linear model and
chooses Q and R "by trial and error". This search does the trials on the full
nonlinear coupled model: candidate weights (log-uniform Latin-hypercube
samples of diag(Q) and R within bounds, then a second, narrower round around
the best) become PID gains through `..sim.single_link.lqr_pid`, every
candidate runs in the batch simulator under the settings' controller (voltage
limit, mode, feedforward), and the objective is the worst limb's RMS joint
error over the trajectory.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.params import Params
from ..sim.settings import PAPER_Q, PAPER_R, RunSettings
from ..sim.single_link import LQRTuning, SingleLinkModel, lqr_pid
from .batch import Variant, simulate_batch

#: log10 bounds of (Q1, Q2, Q3, R) searched by default.
DEFAULT_BOUNDS = ((-2.0, 4.0), (-2.0, 4.0), (-2.0, 4.0), (-3.0, 0.0))
#: Candidates per round and rounds unless told otherwise.
DEFAULT_CANDIDATES = 32
DEFAULT_ROUNDS = 2
#: The voltage limit of ``maryland tune`` unless told otherwise, V (a common supply).
DEFAULT_TUNE_VOLTAGE_LIMIT = 24.0
#: The paper's weights in the search's coordinates, log10 (Q1, Q2, Q3, R).
_PAPER_WEIGHTS = np.log10([*PAPER_Q, PAPER_R])


@dataclass(frozen=True)
class WeightSearchResult:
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


def search_weights(
    params: Params,
    settings: RunSettings,
    candidates: int = DEFAULT_CANDIDATES,
    rounds: int = DEFAULT_ROUNDS,
    seed: int = 0,
    bounds: tuple[tuple[float, float], ...] = DEFAULT_BOUNDS,
) -> WeightSearchResult:
    """Search diag(Q) and R for the lowest worst-limb RMS error.

    Parameters
    ----------
    settings : RunSettings
        The run every candidate makes; its controller's gains are replaced by
        each candidate's.
    candidates, rounds : int
        Candidates per round; each later round searches a box a quarter as
        wide (in log10) around the best so far.
    bounds : 4 pairs of float
        log10 bounds of Q1, Q2, Q3 and R.
    """
    from scipy.stats import qmc  # on use: SciPy's stats takes most of a second to import

    if candidates < 1 or rounds < 1:
        raise ParameterError(f"candidates = {candidates} and rounds = {rounds} must be >= 1")
    model = SingleLinkModel.from_params(params)
    paper = lqr_pid(model)

    def evaluate(weights: list[np.ndarray], run: RunSettings = settings) -> list[float]:
        tunings = [lqr_pid(model, Q=10.0 ** w[:3], R=10.0 ** w[3]) for w in weights]
        variants = [Variant(params, gains=t.gains) for t in tunings]
        outcomes = simulate_batch(variants, run)
        return [math.inf if o.metrics is None else o.metrics.worst_rms_error_rad for o in outcomes]

    paper_rms = evaluate([_PAPER_WEIGHTS])[0]
    low, high = np.array(bounds, dtype=float).T
    best_weights, best_rms = _PAPER_WEIGHTS, paper_rms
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
    quarter = evaluate([best_weights], dataclasses.replace(settings, dt=settings.dt / 4))[0]
    return WeightSearchResult(best, best_rms, quarter, paper, paper_rms, evaluated, failed)
