"""Gradient descent through the nonlinear loop (``tune --method gradient``).

SciPy's L-BFGS-B minimises a run's cost (`..sim.run_gradient.run_cost`: RMS
joint error over the three limbs, optionally plus a voltage term) over the
logarithms of (K_i, K_p, K_d) from the given gains (`descend_gains`), or of
the LQR weights (Q1, Q2, Q3, R) of the paper's PID design from the paper's
weights (`descend_weights`, the Latin hypercube's search space), with the
exact reverse-mode gradient of the whole run (chained through the design's
Riccati equation for the weights; d cost / d log x = x ln 10 d cost / d x).
Logarithms keep the values positive and the steps scale-free. Each evaluation
is one run and its gradient. A run that diverges, or whose gains make the
loop too fast for the fixed step (`..sim.step_check`: its numbers would be
wrong), counts as `DIVERGED_COST` with no gradient, so the line search steps
back from it; the best point seen is kept whatever the optimiser's status.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import DivergenceError, ParameterError, StepLimitError
from ..model.robot import Robot
from ..sim.run_gradient import run_cost, run_cost_over_weights
from ..sim.settings import GAIN_UNITS, PAPER_Q, PAPER_R, PIDGains, RunSettings, require_pid
from .weight_search import DEFAULT_BOUNDS

#: Runs (cost and gradient evaluations) a descent may make unless told otherwise.
DEFAULT_MAX_RUNS = 40
#: log10 bounds of every gain searched (the same box as the weight search spans).
GAIN_LOG10_BOUNDS = (-2.0, 4.0)
#: The cost given to a run that diverged, rad: far above any run that tracks.
DIVERGED_COST = 10.0


class _OutOfRunsError(Exception):
    """The descent's runs are spent (raised through the optimiser to stop it)."""


@dataclass(frozen=True)
class DescentResult:
    """The best gains the descent found, and how it went.

    Attributes
    ----------
    start, best : PIDGains
    best_weights : tuple of 4 float or None
        (Q1, Q2, Q3, R) of the best gains when the descent searched the weights.
    start_cost, best_cost : float
        rad (plus the voltage term, if weighted).
    runs : int
        Cost and gradient evaluations (one run each).
    diverged : int
        Of those, runs that diverged.
    beyond_step : int
        Of those, gains refused before their run: the step is beyond RK4's limit for them.
    converged : bool
        The optimiser's own verdict; ``message`` is its status.
    message : str
    wall_time : float, s
    """

    start: PIDGains
    best: PIDGains
    best_weights: tuple[float, float, float, float] | None
    start_cost: float
    best_cost: float
    runs: int
    diverged: int
    beyond_step: int
    converged: bool
    message: str
    wall_time: float


#: One evaluation of a descent: (cost, d cost / d x, the gains of x) at x (not log x).
Evaluation = Callable[[np.ndarray], tuple[float, np.ndarray, PIDGains]]


def descend_gains(
    robot: Robot,
    settings: RunSettings,
    max_runs: int = DEFAULT_MAX_RUNS,
    voltage_weight: float = 0.0,
) -> DescentResult:
    """Minimise the RMS joint error of ``settings``' run over the PID gains, from its gains.

    Raises
    ------
    ParameterError
        ``max_runs`` < 2, or starting gains that are not all > 0.
    DivergenceError
        The run with the starting gains diverges (there is nothing to descend from).
    """
    start = require_pid(settings.controller.gains, "the gradient descent")
    if min(start.as_array()) <= 0:
        raise ParameterError(f"the starting gains {start} must all be > 0 (the search is in log K)")

    def evaluate(x: np.ndarray) -> tuple[float, np.ndarray, PIDGains]:
        gains = PIDGains(*x.tolist())
        controller = dataclasses.replace(settings.controller, gains=gains)
        result = run_cost(
            robot, dataclasses.replace(settings, controller=controller),
            voltage_weight=voltage_weight,
        )  # fmt: skip
        return result.value, np.array([result.d_gains[name] for name in GAIN_UNITS]), gains

    bounds = [GAIN_LOG10_BOUNDS] * 3
    return _descend(evaluate, start.as_array(), bounds, max_runs, with_weights=False)


def descend_weights(
    robot: Robot,
    settings: RunSettings,
    max_runs: int = DEFAULT_MAX_RUNS,
    voltage_weight: float = 0.0,
) -> DescentResult:
    """Minimise the RMS joint error over the LQR weights (Q1, Q2, Q3, R) of the paper's PID
    design, from the paper's weights, within the weight search's bounds (`DEFAULT_BOUNDS`)."""

    def evaluate(x: np.ndarray) -> tuple[float, np.ndarray, PIDGains]:
        result = run_cost_over_weights(robot, settings, x[:3], float(x[3]), "rms", voltage_weight)
        return result.value, np.array(list(result.d_weights.values())), result.gains

    start = np.array([*PAPER_Q, PAPER_R])
    return _descend(evaluate, start, list(DEFAULT_BOUNDS), max_runs, with_weights=True)


def _descend(
    evaluate: Evaluation,
    start: np.ndarray,
    bounds: list[tuple[float, float]],
    max_runs: int,
    with_weights: bool,
) -> DescentResult:
    """L-BFGS-B in log10 x from ``start`` within ``bounds`` (log10), keeping the best point."""
    from scipy.optimize import minimize  # on use: SciPy's optimiser imports slowly

    if not (isinstance(max_runs, int) and max_runs >= 2):
        raise ParameterError(f"max_runs = {max_runs!r} must be a whole number >= 2")
    start_time = time.perf_counter()
    start_cost, _, start_gains = evaluate(start)
    best = (start_cost, start_gains, start)
    counts = {"runs": 1, "diverged": 0, "beyond_step": 0}

    def in_logs(log_x: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal best
        if counts["runs"] >= max_runs:  # L-BFGS-B checks maxfun only between line searches
            raise _OutOfRunsError
        x = 10.0**log_x
        counts["runs"] += 1
        try:
            value, gradient, gains = evaluate(x)
        except DivergenceError:
            counts["diverged"] += 1
            return DIVERGED_COST, np.zeros_like(log_x)
        except StepLimitError:
            counts["beyond_step"] += 1
            return DIVERGED_COST, np.zeros_like(log_x)
        if value < best[0]:
            best = (value, gains, x)
        return value, gradient * x * math.log(10.0)  # d cost / d log10 x

    try:
        outcome = minimize(
            in_logs, np.log10(start), jac=True, method="L-BFGS-B", bounds=bounds,
            options={"maxfun": max_runs - 1},
        )  # fmt: skip
        converged, message = bool(outcome.success), str(outcome.message)
    except _OutOfRunsError:
        converged, message = False, f"stopped within a line search: max_runs = {max_runs} made"
    best_cost, best_gains, best_x = best
    return DescentResult(
        start=start_gains,
        best=best_gains,
        best_weights=tuple(best_x.tolist()) if with_weights else None,  # type: ignore[arg-type]
        start_cost=start_cost,
        best_cost=best_cost,
        runs=counts["runs"],
        diverged=counts["diverged"],
        beyond_step=counts["beyond_step"],
        converged=converged,
        message=message,
        wall_time=time.perf_counter() - start_time,
    )
