"""Gradient descent on the PID gains through the nonlinear loop (``tune --method gradient``).

SciPy's L-BFGS-B minimises a run's cost (`..sim.run_gradient.run_cost`: RMS
joint error over the three limbs, optionally plus a voltage term) over the
logarithms of (K_i, K_p, K_d), from the given gains, with the exact
reverse-mode gradient of the whole run (d cost / d log K = K d cost / d K).
Logarithms keep the gains positive and the steps scale-free. Each evaluation
is one run and its gradient. A run that diverges counts as `DIVERGED_COST`
with no gradient, so the line search steps back from it; the best point seen
is kept whatever the optimiser's status.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import DivergenceError, ParameterError
from ..model.robot import Robot
from ..sim.run_gradient import run_cost
from ..sim.settings import PIDGains, RunSettings, require_pid

#: Runs (cost and gradient evaluations) a descent may make unless told otherwise.
DEFAULT_MAX_RUNS = 40
#: log10 bounds of every gain searched (the same box as the weight search spans).
GAIN_LOG10_BOUNDS = (-2.0, 4.0)
#: The cost given to a run that diverged, rad: far above any run that tracks.
DIVERGED_COST = 10.0


@dataclass(frozen=True)
class DescentResult:
    """The best gains the descent found, and how it went.

    Attributes
    ----------
    start, best : PIDGains
    start_cost, best_cost : float
        rad (plus the voltage term, if weighted).
    runs : int
        Cost and gradient evaluations (one run each).
    diverged : int
        Of those, runs that diverged.
    converged : bool
        The optimiser's own verdict; ``message`` is its status.
    message : str
    wall_time : float, s
    """

    start: PIDGains
    best: PIDGains
    start_cost: float
    best_cost: float
    runs: int
    diverged: int
    converged: bool
    message: str
    wall_time: float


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
        ``max_runs`` < 2.
    DivergenceError
        The run with the starting gains diverges (there is nothing to descend from).
    """
    from scipy.optimize import minimize  # on use: SciPy's optimiser imports slowly

    if not (isinstance(max_runs, int) and max_runs >= 2):
        raise ParameterError(f"max_runs = {max_runs!r} must be a whole number >= 2")
    start_time = time.perf_counter()
    start = require_pid(settings.controller.gains, "the gradient descent")
    if min(start.as_array()) <= 0:
        raise ParameterError(f"the starting gains {start} must all be > 0 (the search is in log K)")
    start_cost = run_cost(robot, settings, voltage_weight=voltage_weight).value
    best_cost, best_gains = start_cost, start
    counts = {"runs": 1, "diverged": 0}

    def evaluate(log_gains: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal best_cost, best_gains
        gains = PIDGains(*(10.0**log_gains).tolist())
        controller = dataclasses.replace(settings.controller, gains=gains)
        counts["runs"] += 1
        try:
            result = run_cost(
                robot, dataclasses.replace(settings, controller=controller),
                voltage_weight=voltage_weight,
            )  # fmt: skip
        except DivergenceError:
            counts["diverged"] += 1
            return DIVERGED_COST, np.zeros(3)
        if result.value < best_cost:
            best_cost, best_gains = result.value, gains
        derivative = np.array([result.d_gains[name] for name in ("K_i", "K_p", "K_d")])
        return result.value, derivative * gains.as_array() * math.log(10.0)

    outcome = minimize(
        evaluate, np.log10(start.as_array()), jac=True, method="L-BFGS-B",
        bounds=[GAIN_LOG10_BOUNDS] * 3, options={"maxfun": max_runs - 1},
    )  # fmt: skip
    return DescentResult(
        start=start,
        best=best_gains,
        start_cost=start_cost,
        best_cost=best_cost,
        runs=counts["runs"],
        diverged=counts["diverged"],
        converged=bool(outcome.success),
        message=str(outcome.message),
        wall_time=time.perf_counter() - start_time,
    )
