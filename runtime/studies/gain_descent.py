"""Gradient descent through the nonlinear loop (``tune --method gradient``).

SciPy's L-BFGS-B minimises a run's cost (`..sim.analysis.gradients.run_cost`: RMS
joint error over the three limbs, optionally plus a voltage term) over the
logarithms of (K_i, K_p, K_d) from the given gains (`descend_gains`), or of
the LQR weights (Q1, Q2, Q3, R) of the paper's PID design from the paper's
weights (`descend_weights`, the Latin hypercube's search space), with the
exact reverse-mode gradient of the whole run (chained through the design's
Riccati equation for the weights; d cost / d log x = x ln 10 d cost / d x).
Logarithms keep the values positive and the steps scale-free. Each evaluation
is one run and its gradient. A run that diverges, or whose gains make the
loop too fast for the fixed step (`..sim.analysis.step_check`: its numbers would be
wrong), counts as `DIVERGED_COST` with no gradient, so the line search steps
back from it; the best point seen is kept whatever the optimiser's status.

With `.tuning_constraints.TuningConstraints` (disk and delay margins along the
trajectory, chatter) the descent minimises the cost plus a penalty: `PENALTY_WEIGHT`
times the starting cost times the squared relative shortfall of each limit, aimed
`PENALTY_AIM` inside it so that the descent settles on the right side of the edge; the
penalty's gradient is a forward difference (`PENALTY_STEP` in log10 x) where a limit is
missed and 0 elsewhere (margins have no run gradient). The best point is then the best
that meets every limit as given.

With an `.uncertainty.Uncertainty` each evaluation runs every variant: the cost is the
worst variant's, with its gradient (a subgradient of the maximum), and the limits are
checked on every variant.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DivergenceError, InfeasibleError, ParameterError, StepLimitError
from ..loop.settings import GAIN_UNITS, PIDGains
from ..model.robot import Robot
from ..sim.analysis.gradients import run_cost
from ..sim.design.single_link import SingleLinkModel, lqr_pid, lqr_pid_jacobian
from ..sim.setup.settings import PAPER_Q, PAPER_R, RunSettings, require_pid
from ..sim.simulate import simulate
from .tuning_constraints import DesignCheck, TuningConstraints, check_design
from .weight_search import DEFAULT_BOUNDS

if TYPE_CHECKING:
    from .uncertainty import Uncertainty  # (it imports the sweeps, and pyarrow with them)

#: Runs (cost and gradient evaluations) a descent may make unless told otherwise.
DEFAULT_MAX_RUNS = 40
#: log10 bounds of every gain searched (the same box as the weight search spans).
GAIN_LOG10_BOUNDS = (-2.0, 4.0)
#: The cost given to a run that diverged, rad: far above any run that tracks.
DIVERGED_COST = 10.0
#: The penalty on a missed limit: this times the starting cost times the squared relative
#: shortfall; the limits tightened by `PENALTY_AIM` for it; its forward-difference step,
#: log10 x.
PENALTY_WEIGHT, PENALTY_AIM, PENALTY_STEP = 100.0, 0.02, 0.01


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
    rejected : tuple of (PIDGains, str)
        Points that ran but missed a constraint, with the limits they missed.
    best_check : DesignCheck or None
        The best point against the constraints (None without constraints).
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
    rejected: tuple[tuple[PIDGains, str], ...]
    best_check: DesignCheck | None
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
    constraints: TuningConstraints | None = None,
    uncertainty: Uncertainty | None = None,
) -> DescentResult:
    """Minimise the RMS joint error of ``settings``' run over the PID gains, from its gains
    (within ``constraints``, if given; of the worst variant of ``uncertainty``, if given: the
    gradient is then the worst variant's, a subgradient of the maximum).

    Raises
    ------
    ParameterError
        ``max_runs`` < 2, or starting gains that are not all > 0.
    DivergenceError
        The run with the starting gains diverges (there is nothing to descend from).
    InfeasibleError
        No point the descent ran met the constraints (names the nearest miss).
    """
    start = require_pid(settings.controller.gains, "the gradient descent")
    if min(start.as_array()) <= 0:
        raise ParameterError(f"the starting gains {start} must all be > 0 (the search is in log K)")

    def evaluate(x: np.ndarray) -> tuple[float, np.ndarray, PIDGains]:
        gains = PIDGains(*x.tolist())
        return (*_worst_run_cost(robot, settings, gains, uncertainty, voltage_weight), gains)

    bounds = [GAIN_LOG10_BOUNDS] * 3
    penalty = _penalty(robot, settings, constraints, uncertainty, lambda x: PIDGains(*x.tolist()))
    return _descend(evaluate, start.as_array(), bounds, max_runs, penalty, with_weights=False)


def descend_weights(
    robot: Robot,
    settings: RunSettings,
    max_runs: int = DEFAULT_MAX_RUNS,
    voltage_weight: float = 0.0,
    constraints: TuningConstraints | None = None,
    uncertainty: Uncertainty | None = None,
) -> DescentResult:
    """Minimise the RMS joint error over the LQR weights (Q1, Q2, Q3, R) of the paper's PID
    design (on the nominal robot's single-link model), from the paper's weights, within the
    weight search's bounds (`DEFAULT_BOUNDS`), ``constraints`` and over ``uncertainty``'s
    variants (as `descend_gains`)."""
    model = SingleLinkModel.from_params(robot.params, motor_constant=settings.motor.K_m)

    def gains_at(x: np.ndarray) -> PIDGains:
        return lqr_pid(model, x[:3], x[3]).gains

    def evaluate(x: np.ndarray) -> tuple[float, np.ndarray, PIDGains]:
        gains = gains_at(x)
        value, d_gains = _worst_run_cost(robot, settings, gains, uncertainty, voltage_weight)
        return value, d_gains @ lqr_pid_jacobian(model, x[:3], x[3]), gains

    penalty = _penalty(robot, settings, constraints, uncertainty, gains_at)
    start = np.array([*PAPER_Q, PAPER_R])
    return _descend(evaluate, start, list(DEFAULT_BOUNDS), max_runs, penalty, with_weights=True)


def _cases(
    robot: Robot, settings: RunSettings, gains: PIDGains, uncertainty: Uncertainty | None
) -> list[tuple[Robot, RunSettings]]:
    """The runs a point makes with ``gains``: the nominal one, or each variant's."""
    run = dataclasses.replace(settings, controller=dataclasses.replace(settings.controller,
                                                                       gains=gains))  # fmt: skip
    return [(robot, run)] if uncertainty is None else uncertainty.cases(run)


def _worst_run_cost(
    robot: Robot,
    settings: RunSettings,
    gains: PIDGains,
    uncertainty: Uncertainty | None,
    voltage_weight: float,
) -> tuple[float, np.ndarray]:
    """The cost (`run_cost`) with ``gains`` and d cost / d (K_i, K_p, K_d): the nominal
    run's, or the worst variant's."""
    results = [run_cost(r, s, voltage_weight=voltage_weight) for r, s in
               _cases(robot, settings, gains, uncertainty)]  # fmt: skip
    worst = max(results, key=lambda result: result.value)
    return worst.value, np.array([worst.d_gains[name] for name in GAIN_UNITS])


class _Penalty:
    """The constraints' penalty at log10 x: its value, forward-difference gradient and the
    point's check (`check_design` on the runs of `_cases` with the gains of x)."""

    def __init__(
        self,
        robot: Robot,
        settings: RunSettings,
        constraints: TuningConstraints,
        uncertainty: Uncertainty | None,
        gains_at: Callable[[np.ndarray], PIDGains],
    ):
        self.robot, self.settings, self.constraints = robot, settings, constraints
        self.uncertainty, self.gains_at = uncertainty, gains_at
        self.weight = math.nan  # PENALTY_WEIGHT x the starting cost, set by the descent

    def check(self, log_x: np.ndarray) -> DesignCheck:
        """The point's check; raises DivergenceError if one of its runs diverges."""
        cases = _cases(self.robot, self.settings, self.gains_at(10.0**log_x), self.uncertainty)
        measured = [(robot, run, simulate(robot, run).metrics) for robot, run in cases]
        return check_design(measured, self.constraints, aim=PENALTY_AIM)

    def gradient(self, log_x: np.ndarray, at: DesignCheck) -> np.ndarray:
        """d penalty / d log10 x by forward differences (0 where every limit is met)."""
        gradient = np.zeros_like(log_x)
        if at.shortfall == 0.0:
            return gradient
        for j in range(len(log_x)):
            step = np.zeros_like(log_x)
            step[j] = PENALTY_STEP
            try:
                ahead = self.check(log_x + step).shortfall
            except DivergenceError:  # a step towards divergence: steeply worse
                ahead = at.shortfall + 1.0
            gradient[j] = self.weight * (ahead - at.shortfall) / PENALTY_STEP
        return gradient


def _penalty(
    robot: Robot,
    settings: RunSettings,
    constraints: TuningConstraints | None,
    uncertainty: Uncertainty | None,
    gains_at: Callable[[np.ndarray], PIDGains],
) -> _Penalty | None:
    """The penalty of ``constraints``, or None when none is set."""
    if constraints is None or not constraints.active:
        return None
    return _Penalty(robot, settings, constraints, uncertainty, gains_at)


def _descend(
    evaluate: Evaluation,
    start: np.ndarray,
    bounds: list[tuple[float, float]],
    max_runs: int,
    penalty: _Penalty | None,
    with_weights: bool,
) -> DescentResult:
    """L-BFGS-B in log10 x from ``start`` within ``bounds`` (log10), keeping the best point
    (the best that meets the penalty's constraints, if any)."""
    from scipy.optimize import minimize  # on use: SciPy's optimiser imports slowly

    if not (isinstance(max_runs, int) and max_runs >= 2):
        raise ParameterError(
            f"max_runs (--max-runs) = {max_runs!r}: it must be a whole number >= 2"
        )
    start_time = time.perf_counter()
    start_cost, _, start_gains = evaluate(start)
    counts = {"runs": 1, "diverged": 0, "beyond_step": 0}
    rejected: list[tuple[PIDGains, str]] = []
    checks: list[DesignCheck] = []

    def judge(log_x: np.ndarray, gains: PIDGains) -> tuple[DesignCheck | None, float]:
        """The point's check (None without constraints) and its penalty."""
        if penalty is None:
            return None, 0.0
        check = penalty.check(log_x)
        checks.append(check)
        if not check.ok:
            rejected.append((gains, ", ".join(check.violated)))
        return check, penalty.weight * check.shortfall

    if penalty is not None:
        penalty.weight = PENALTY_WEIGHT * start_cost
    start_check, _ = judge(np.log10(start), start_gains)
    start_ok = start_check is None or start_check.ok
    best = (start_cost if start_ok else math.inf, start_gains, start, start_check)

    def in_logs(log_x: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal best
        if counts["runs"] >= max_runs:  # L-BFGS-B checks maxfun only between line searches
            raise _OutOfRunsError
        x = 10.0**log_x
        counts["runs"] += 1
        try:
            value, gradient, gains = evaluate(x)
            gradient = gradient * x * math.log(10.0)  # d cost / d log10 x
            check, extra = judge(log_x, gains)
            if penalty is not None and check is not None:
                gradient = gradient + penalty.gradient(log_x, check)
        except DivergenceError:
            counts["diverged"] += 1
            return DIVERGED_COST, np.zeros_like(log_x)
        except StepLimitError:
            counts["beyond_step"] += 1
            return DIVERGED_COST, np.zeros_like(log_x)
        if (check is None or check.ok) and value < best[0]:
            best = (value, gains, x, check)
        return value + extra, gradient

    try:
        outcome = minimize(
            in_logs, np.log10(start), jac=True, method="L-BFGS-B", bounds=bounds,
            options={"maxfun": max_runs - 1},
        )  # fmt: skip
        converged, message = bool(outcome.success), str(outcome.message)
    except _OutOfRunsError:
        converged, message = False, f"stopped within a line search: max_runs = {max_runs} made"
    best_cost, best_gains, best_x, best_check = best
    if best_cost == math.inf:
        assert penalty is not None
        nearest = min(checks, key=lambda check: check.shortfall)
        raise InfeasibleError(
            f"none of the {len(checks)} points the descent ran meets "
            f"{penalty.constraints.describe()}: the nearest {', '.join(nearest.violated)}; "
            "loosen the limits, start from gains that meet them, or give it more --max-runs"
        )
    return DescentResult(
        start=start_gains,
        best=best_gains,
        best_weights=tuple(best_x.tolist()) if with_weights else None,  # type: ignore[arg-type]
        start_cost=start_cost,
        best_cost=best_cost,
        runs=counts["runs"],
        diverged=counts["diverged"],
        beyond_step=counts["beyond_step"],
        rejected=tuple(rejected),
        best_check=best_check,
        converged=converged,
        message=message,
        wall_time=time.perf_counter() - start_time,
    )
