"""Search the LQR weights for the best nonlinear tracking (``maryland tune``).

The paper tunes its PID gains by LQR on the single-link linear model and
chooses Q and R "by trial and error". This search does the trials on the full
nonlinear coupled model: candidate weights (log-uniform Latin-hypercube
samples of diag(Q) and R within bounds, then a second, narrower round around
the best) become PID gains through `..sim.design.single_link.lqr_pid`, every
candidate runs in the batch simulator under the settings' controller (voltage
limit, mode, feedforward), and the objective is the worst limb's RMS joint
error over the trajectory.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DivergenceError, InfeasibleError, MarylandError, ParameterError
from ..loop.settings import PIDGains
from ..model.params import Params
from ..model.robot import Robot
from ..sim.design.single_link import LQRTuning, SingleLinkModel, lqr_pid
from ..sim.setup.settings import PAPER_Q, PAPER_R, RunSettings
from ..sim.simulate import simulate
from .tuning_constraints import DesignCheck, TuningConstraints, check_design
from .variants import Outcome, Variant, simulate_batch

if TYPE_CHECKING:
    from .uncertainty import Uncertainty  # (it imports the sweeps, and pyarrow with them)

#: log10 bounds of (Q1, Q2, Q3, R) searched by default.
DEFAULT_BOUNDS = ((-2.0, 4.0), (-2.0, 4.0), (-2.0, 4.0), (-3.0, 0.0))
#: Candidates per round and rounds unless told otherwise.
DEFAULT_CANDIDATES = 32
DEFAULT_ROUNDS = 2
#: The voltage limit of ``maryland tune`` unless told otherwise, V (a common supply).
DEFAULT_TUNE_VOLTAGE_LIMIT = 24.0
#: The paper's weights in the search's coordinates, log10 (Q1, Q2, Q3, R).
_PAPER_WEIGHTS = np.log10([*PAPER_Q, PAPER_R])


#: A tuned gain or weight this close to its search box's edge (log10) is at the box.
AT_BOUND_DECADES = 0.05


def at_box_edge(
    names: Sequence[str], logs: Sequence[float], bounds: Sequence[tuple[float, float]]
) -> list[str]:
    """The names of the tuned values (log10 ``logs``) within `AT_BOUND_DECADES` of their
    search box's edge (``bounds``, log10 pairs): stiffer still would have been chosen."""
    return [
        name for name, value, (low, high) in zip(names, logs, bounds, strict=True)
        if not low + AT_BOUND_DECADES < value < high - AT_BOUND_DECADES
    ]  # fmt: skip


#: How far (relative) a tuned run's error may move when rerun at a quarter of the step.
STEP_TOLERANCE = 0.1


def holds_at_quarter_step(rms: float, rms_quarter_step: float) -> bool:
    """True when a result (rad) holds at dt / 4 within `STEP_TOLERANCE`: stiff gains can
    look good through integration error alone."""
    return abs(rms_quarter_step - rms) <= STEP_TOLERANCE * rms


@dataclass(frozen=True)
class FailedCandidate:
    """A candidate whose run failed, or that missed a constraint: its weights (diag(Q), R)
    and why (the run's reason, or the limits it missed)."""

    Q: tuple[float, float, float]
    R: float
    reason: str


@dataclass(frozen=True)
class WeightSearchResult:
    """Best weights found and how they compare with the paper's (Q = I, R = 0.01)."""

    best: LQRTuning
    best_rms: float  # rad, worst limb
    best_max_voltage: float  # V, the largest |V| of the best run
    best_rms_quarter_step: float  # rad, the best gains rerun with dt / 4
    paper: LQRTuning
    paper_rms: float  # rad, worst limb
    evaluated: int
    failures: tuple[FailedCandidate, ...]
    rejected: tuple[FailedCandidate, ...] = ()  # ran, but missed a constraint
    best_check: DesignCheck | None = None  # the best against the constraints, if any

    @property
    def failed(self) -> int:
        """How many candidates' runs failed."""
        return len(self.failures)

    @property
    def step_converged(self) -> bool:
        """True when the best result holds at a quarter of the step (within 10 %).

        Stiff gains can look good only through integration error; this reruns
        the winner with dt / 4 to tell.
        """
        return holds_at_quarter_step(self.best_rms, self.best_rms_quarter_step)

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
    constraints: TuningConstraints | None = None,
    uncertainty: Uncertainty | None = None,
) -> WeightSearchResult:
    """Search diag(Q) and R for the lowest worst-limb RMS error (of the candidates that
    meet ``constraints``, if given; of the worst variant of ``uncertainty``, if given).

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
    constraints : TuningConstraints, optional
        Limits every candidate that reaches the end is checked against.
    uncertainty : Uncertainty, optional
        Variants of the robot and run every candidate runs: its score is its worst
        variant's, its limits are checked on every variant, and it fails if one does.

    Raises
    ------
    DivergenceError
        No run reached the end, the paper's weights' included (with its reason).
    InfeasibleError
        Runs reached the end, but none met the constraints (names the nearest miss).
    """
    from scipy.stats import qmc  # on use: SciPy's stats takes most of a second to import

    if candidates < 1 or rounds < 1:
        raise ParameterError(f"candidates = {candidates} and rounds = {rounds} must be >= 1")
    model = SingleLinkModel.from_params(params, motor_constant=settings.motor.K_m)
    paper = lqr_pid(model)

    def gains_of(weights: np.ndarray) -> PIDGains:
        return lqr_pid(model, Q=10.0 ** weights[:3], R=10.0 ** weights[3]).gains

    def evaluate(weights: list[np.ndarray], run: RunSettings = settings) -> list[list[Outcome]]:
        """Each candidate's outcomes: the nominal run's, or one per variant."""
        gains = [gains_of(w) for w in weights]
        if uncertainty is None:
            return [[o] for o in simulate_batch([Variant(params, gains=g) for g in gains], run)]
        outcomes, n = simulate_batch(uncertainty.with_gains(gains), run), len(uncertainty)
        return [
            [
                dataclasses.replace(outcome, index=v)
                for v, outcome in enumerate(outcomes[c * n :][:n])
            ]
            for c in range(len(gains))
        ]

    def _reason(robot: Robot, cases: list[Outcome], weights: np.ndarray) -> str:
        """A failed candidate's reason; a divergence rerun alone, which names its likely cause
        (an uncertainty's: the first variant that failed, and why)."""
        if uncertainty is not None:
            failed = next(o for o in cases if o.failure is not None)
            return f"{uncertainty.describe(failed.index)}: {failed.failure}"
        alone = dataclasses.replace(
            settings, controller=dataclasses.replace(settings.controller, gains=gains_of(weights))
        )
        try:
            simulate(robot, alone)
        except MarylandError as exc:
            return str(exc)
        failure = str(cases[0].failure)
        if failure.startswith("diverged at t = "):  # lanes round differently: a marginal loop
            when = failure.split(" (")[0]
            return f"{when} in its batch but not when run alone: on the edge of stability"
        return failure

    robot = Robot(params)
    limits = constraints if constraints is not None and constraints.active else None
    checks: dict[bytes, DesignCheck] = {}
    rejected: list[FailedCandidate] = []

    def meets_limits(weights: np.ndarray, cases: list[Outcome]) -> bool:
        """True when the finished candidate meets every limit (on every variant); else it is
        listed."""
        if limits is None:
            return True
        gains = gains_of(weights)
        run = dataclasses.replace(
            settings, controller=dataclasses.replace(settings.controller, gains=gains)
        )
        where = [(robot, run)] if uncertainty is None else uncertainty.cases(run)
        measured = [  # (every run finished: the candidate scored)
            (r, s, o.metrics)
            for (r, s), o in zip(where, cases, strict=True)
            if o.metrics is not None
        ]
        check = checks[weights.tobytes()] = check_design(measured, limits)
        if not check.ok:
            why = "misses " + ", ".join(check.violated)
            rejected.append(FailedCandidate(tuple(10.0 ** weights[:3]), float(10.0**weights[3]),
                                            why))  # fmt: skip
        return check.ok

    paper_cases = evaluate([_PAPER_WEIGHTS])[0]
    paper_rms = _score(paper_cases)
    low, high = np.array(bounds, dtype=float).T
    best_weights, best_cases, best_score = _PAPER_WEIGHTS, paper_cases, math.inf
    pool: list[tuple[np.ndarray, list[Outcome]]] = [(_PAPER_WEIGHTS, paper_cases)]
    evaluated, failures, finished = 1, [], _finished(paper_cases)
    for round_index in range(rounds):
        sample = qmc.LatinHypercube(d=4, seed=seed + round_index).random(candidates)
        weights = [low + (high - low) * row for row in sample]
        outcomes = evaluate(weights)
        evaluated += len(outcomes)
        failures += [
            FailedCandidate(tuple(10.0 ** w[:3]), float(10.0 ** w[3]), _reason(robot, o, w))
            for w, o in zip(weights, outcomes, strict=True)
            if not _finished(o)
        ]
        finished = finished or any(_finished(o) for o in outcomes)
        # The limits are checked best-tracking first, and only while a candidate could win:
        # the listed rejects are those that tracked better than the winner
        pool += list(zip(weights, outcomes, strict=True))
        for w, o in sorted(pool, key=lambda candidate: _score(candidate[1])):
            if _score(o) >= best_score:
                break
            if meets_limits(w, o):
                best_weights, best_cases, best_score = w, o, _score(o)
                break
        pool = []
        half_width = (high - low) / 8
        low = np.maximum(np.array(bounds)[:, 0], best_weights - half_width)
        high = np.minimum(np.array(bounds)[:, 1], best_weights + half_width)
    if not finished:  # the paper's weights failed, and so did every candidate
        raise DivergenceError(
            f"none of the {evaluated} candidates (the paper's weights and every other) ran to "
            f"the end; the paper's weights: {_reason(robot, paper_cases, _PAPER_WEIGHTS)}"
        )
    if best_score == math.inf:  # runs finished, but none met the limits
        assert limits is not None
        nearest = min(checks.values(), key=lambda check: check.shortfall)
        raise InfeasibleError(
            f"none of the {len(checks)} candidates that ran to the end meets "
            f"{limits.describe()}: the nearest {', '.join(nearest.violated)}; loosen the "
            "limits, or search wider (--candidates, --rounds)"
        )
    best = lqr_pid(model, Q=10.0 ** best_weights[:3], R=10.0 ** best_weights[3])
    quarter = _score(evaluate([best_weights], dataclasses.replace(settings, dt=settings.dt / 4))[0])
    return WeightSearchResult(
        best,
        best_score,
        max(o.metrics.max_abs_voltage_V for o in best_cases if o.metrics is not None),
        quarter,
        paper,
        paper_rms,
        evaluated,
        tuple(failures),
        tuple(rejected),
        checks.get(best_weights.tobytes()),
    )


def _finished(cases: list[Outcome]) -> bool:
    """True when every run of a candidate (the nominal, or each variant) reached the end."""
    return all(o.metrics is not None for o in cases)


def _score(cases: list[Outcome]) -> float:
    """The objective: the worst limb's RMS joint error, rad, of the worst run of a candidate
    (inf if one failed)."""
    return max(
        (math.inf if o.metrics is None else o.metrics.worst_rms_error_rad for o in cases),
        default=math.inf,
    )
