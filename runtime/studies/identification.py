"""Fit a robot's parameters to logged runs (``maryland identify``): multiple-shooting
output error, with the identifiability of the asked names checked first.

The method. Each log (`.run_log.RunLog`: times, the inputs that drove the plant, the
measured input-joint angles) is cut into segments of `SEGMENT_ROWS` rows. On each
segment the plant (the generated task-space forward dynamics with the joints' friction;
tau = K_m V, the driver's torque limit if any, the input held from row to row; RK4 on
the log's own times) starts from a state of its own, p and p_dot, fitted with the
parameters. No simulation runs longer than a segment, so the plant, open-loop unstable
(gravity on a raised input link), cannot run away from the data, as it does in an
output-error fit over a whole 18 s log; and no controller is simulated, so neither its
gains nor its noise enter: the logged inputs are what drove the robot. The fit minimises
the squared difference of the measured and the simulated angles over every row
(Levenberg-Marquardt, the segments' states eliminated by a Schur complement at each
iteration) with exact sensitivities of the discrete RK4 map: CasADi's algorithmic
differentiation through the generated model, compiled once into the cache.

Whether the model is right. The intervals assume it is (the held values exact, the
errors the measurement's), so the fit checks what the residuals say: their RMS against the
logs' measurement floor (`measurement_floor`, from the angles' second differences) and
their whiteness (`residual_whiteness`, a Ljung-Box test): either one failing warns that the
model misses something the logs hold. Rows further apart than usual warn too (a logger's
dropped rows hold the wrong input), as does a log given twice.

What it costs. The segments are independent given the parameters, so the normal
equations are accumulated `CHUNK_SEGMENTS` segments at a time: time linear in the rows,
memory bounded. The derivatives are taken along the names' directions only (`DIRECTIONS`
at a time), and only where a step was accepted: a trial step costs the angles alone. A
long log's fit starts from the fit of an evenly spread subset of its segments
(`COARSE_SEGMENTS`), so the passes over every row are few. A static torque estimated with
the Coulomb one of the same joints is fitted as its excess over it, bounded below by 0:
the parameter file's rule static >= coulomb holds at every step.

The measurement error (an encoder's rounding, noise) is then the only error, so the
least-squares covariance s^2 N^-1 of the reduced normal matrix N (the parameters' block
with the segments' states eliminated) gives the standard errors and 95 % intervals, and
N / s^2 is the Fisher information of the names on these logs: its rank and condition
number (of its correlation form, unit-free) are reported, and a set it cannot separate
is refused before the fit. The masses are checked by the model's structure first: m_a,
m_b, m_p and I_m enter only through m_P, I_eq and the gravity coefficient
(derive/CONVENTIONS.md section 4).
"""

from __future__ import annotations

import copy
import functools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import FitFailedError, IdentificationError, IdentificationWarning, ParameterError
from ..loop.graph import model_functions, rk4
from ..model.compiled import compile_cached
from ..model.fastcall import BufferedFunction
from ..model.params import (
    FIELD_BOUNDS,
    FIELD_UNITS,
    FRICTION_KEYS,
    FRICTION_NAMES,
    FRICTION_UNITS,
    LENGTH_KEYS,
    LENGTH_NAMES,
    MASS_NAMES,
    PARAM_NAMES,
    Params,
    check_length_pairs,
    field_key,
)
from ..model.robot import Robot
from ..sim.design.single_link import design_link
from ..sim.setup.settings import SETTINGS
from .run_log import RunLog

#: A fit of more than twice this many segments starts from the fit of about this many,
#: spread evenly over the logs: the whole then needs a few iterations, not a dozen.
COARSE_SEGMENTS = 96
#: Rows of a segment: each starts from a state of its own (0.25 s of a 1 kHz log).
SEGMENT_ROWS = 250
#: The compiler's flags for the fit's derivative function (1.4 MB of C, one row's exact
#: sensitivities): -Og builds it in a sixth of -O3's time and it runs as fast (measured on
#: the 2-core VM: the fit's first use 5.7 s against 33.9 s, a segment's call 3.76 ms
#: against 3.73; the fits' times in scripts/README.md, "Identification").
FIT_FLAGS = ("-Og", "-fPIC", "-shared")
#: A log's last rows fewer than this make no segment of their own (too few to fit its state).
MIN_SEGMENT_ROWS = 20
#: A fit needs this many angles (3 a row) per unknown (the states and the names) at least.
ROWS_PER_UNKNOWN = 10
#: The parameter-vector entries a fit may estimate (the lengths, not phi or gravity), which
#: the segment function differentiates; then K_m.
_ENTRIES = (*LENGTH_NAMES, *MASS_NAMES, *FRICTION_NAMES)
_Z = (*_ENTRIES, "K_m")
#: The names that stand for three entries, the limbs' or the joints': a length (``b``) or a
#: friction entry (``viscous``), estimated as one value for the three.
_TRIPLE_KEYS = (*LENGTH_KEYS, *FRICTION_KEYS)
#: Every name ``--estimate`` takes: a length for the three limbs (``b``) or one (``b_2``),
#: a mass, a friction entry for the three joints (``viscous``) or one (``viscous_2``), the
#: motor constant.
ESTIMABLE = (*LENGTH_KEYS, *LENGTH_NAMES, *MASS_NAMES, *FRICTION_KEYS, *FRICTION_NAMES, "K_m")
#: The unit of each estimable name.
UNITS = {
    **{name: FIELD_UNITS[field_key(name)] for name in (*LENGTH_KEYS, *LENGTH_NAMES, *MASS_NAMES)},
    **FRICTION_UNITS,
    "K_m": SETTINGS["K_m"].unit,
}
#: Below this fraction of the largest eigenvalue of the Fisher information's correlation
#: form, a direction is unseen (rank); a pair correlated beyond `NEAR_CORRELATION` warns.
RANK_TOLERANCE, NEAR_CORRELATION = 1e-9, 0.99
#: The fit stops when an accepted step lowers the squared error by less than this
#: fraction (a step of about 0.01 standard errors on a 1 kHz log), the first fit of the
#: segments' states alone at `STATES_CONVERGENCE`; after `MAX_ITERATIONS` it stops
#: unconverged.
CONVERGENCE, STATES_CONVERGENCE, MAX_ITERATIONS = 1e-9, 1e-4, 60
#: Or when a step moved every estimated name by less than this fraction of its standard
#: error (the next, near Gauss-Newton's quadratic convergence, far less): what ends a long
#: log's fit, where the squared error's fraction would ask for steps no estimate feels.
STEP_CONVERGENCE = 0.01
#: A fit whose RMS residual is above this multiple of the logs' measurement floor warns:
#: the model misses something the logs hold (a right model leaves 0.99 to 1.0 of it).
FLOOR_WARNING = 2.0
#: Held-out rows fitting worse than the fitted ones by more than this factor warn: the
#: model misses something (with the right model the two agree within a few per cent).
HOLDOUT_WARNING = 1.2
#: Standard normal quantile of the two-sided 95 % interval.
Z95 = 1.959963984540054
METHOD = (
    "multiple-shooting output error: the plant driven by the logged inputs from a fitted "
    f"state every {SEGMENT_ROWS} rows, Levenberg-Marquardt with exact RK4 sensitivities; "
    "standard errors from the least-squares covariance"
)


@dataclass(frozen=True)
class Estimate:
    """One estimated name: its value, standard error and 95 % interval, in its unit
    (`UNITS`), and where the fit started."""

    value: float
    standard_error: float
    ci95: tuple[float, float]
    start: float

    def record(self) -> dict[str, object]:
        return {"value": self.value, "standard_error": self.standard_error,
                "ci95": list(self.ci95), "start": self.start}  # fmt: skip


@dataclass(frozen=True)
class FittedLog:
    """A log's fitted rows: times (s), measured and simulated angles (rad), (rows, 3)."""

    source: str
    t: np.ndarray
    measured: np.ndarray
    fitted: np.ndarray
    held_out: bool


@dataclass(frozen=True)
class Identification:
    """What ``identify`` found.

    Attributes
    ----------
    estimates : dict of str to Estimate
    params : Params
        The start with the estimates in.
    K_m : float
        The motor constant, N m/V (estimated, or the start's).
    rms_fit_rad, rms_holdout_rad : float
        RMS of measured minus simulated angles over the fitted rows, and over the held-out
        rows (their segments' states fitted, the parameters held; NaN without a holdout).
    fisher_rank : int
    fisher_condition : float
        Of the Fisher information's correlation form (unit-free).
    correlations : ndarray, shape (k, k)
    iterations : int
    converged : bool
    logs : tuple of FittedLog
    measurement_floor_rad : float
        The RMS a right model leaves, estimated from the fitted logs' own angles
        (`measurement_floor`: the encoder's quantisation and the noise).
    whiteness : Whiteness or None
        The fitted residuals' autocorrelation and Ljung-Box test (`residual_whiteness`).
    """

    estimates: dict[str, Estimate]
    params: Params
    K_m: float
    rms_fit_rad: float
    rms_holdout_rad: float
    fisher_rank: int
    fisher_condition: float
    correlations: np.ndarray
    iterations: int
    converged: bool
    logs: tuple[FittedLog, ...]
    measurement_floor_rad: float = math.nan
    whiteness: Whiteness | None = None

    def record(self) -> dict[str, object]:
        """identification.json."""
        return {
            "residual_whiteness": None if self.whiteness is None else self.whiteness.record(),
            "estimates": {name: e.record() for name, e in self.estimates.items()},
            "K_m": self.K_m,
            "rms_fit_rad": self.rms_fit_rad,
            "rms_holdout_rad": None if math.isnan(self.rms_holdout_rad) else self.rms_holdout_rad,
            "measurement_floor_rad": self.measurement_floor_rad,
            "fisher_rank": self.fisher_rank,
            "fisher_condition": self.fisher_condition,
            "correlations": self.correlations.tolist(),
            "iterations": self.iterations,
            "converged": self.converged,
            "method": METHOD,
        }


# --- the names ----------------------------------------------------------------------


def _entries_of(name: str, params: Params, names: Sequence[str]) -> list[str]:
    """The `_Z` entries one name moves: a length key its three limbs', a friction key its
    three joints', a Coulomb entry its joint's static one too where the start's static
    follows it (no ``static`` in the file) and neither ``static`` nor that joint's
    ``static_i`` is estimated."""
    if name in _TRIPLE_KEYS:
        moved = [f"{name}_{i}" for i in (1, 2, 3)]
    else:
        moved = [name]
    if params.friction.static is None:
        for entry in [m for m in moved if m.startswith("coulomb_")]:
            static = entry.replace("coulomb", "static")
            if "static" not in names and static not in names:
                moved.append(static)
    return moved


def check_names(
    names: Sequence[str], params: Params, input_kind: str | None, option: str = "--estimate"
) -> None:
    """Refuse names that do not exist, repeat, overlap, or that the model's structure
    cannot separate (with the combinations it sees); messages name them as ``option``.
    ``input_kind`` (the logs' "voltage" or "tau"; None: not read yet) refuses K_m where
    torques drive."""
    if not names:
        raise ParameterError(f"{option}: give at least one name; valid: {', '.join(ESTIMABLE)}")
    for name in names:
        if name not in ESTIMABLE:
            raise ParameterError(
                f"{option} {name}: not a parameter a fit can estimate; valid: "
                f"{', '.join(ESTIMABLE)}"
            )
    if len(set(names)) < len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise ParameterError(f"{option} {twice} is given twice")
    for key in _TRIPLE_KEYS:
        parts, whose = ("limbs", "limb") if key in LENGTH_KEYS else ("joints", "joint")
        ones = [n for n in names if n in (f"{key}_1", f"{key}_2", f"{key}_3")]
        if key in names and ones:
            raise ParameterError(
                f"{option} {key} and {ones[0]} overlap: {key} is the three {parts}' "
                f"value; give {key}, or {key}_1 .. {key}_3"
            )
        if key in names:
            values = (
                getattr(params, key) if key in LENGTH_KEYS
                else getattr(params.friction, key if key != "static" else "breakaway")
            )  # fmt: skip
            if len(set(values)) > 1:
                raise ParameterError(
                    f"{option} {key}: the start's {key} differs by {whose} {values}; estimate "
                    f"{key}_1 .. {key}_3 instead"
                )
    if input_kind == "tau" and "K_m" in names:
        raise ParameterError(
            f"{option} K_m: the log gives the torques (tau_1..3), so the motor constant "
            "does not enter; a log of voltages (voltage_1..3) can estimate it"
        )
    if not params.has_dynamics:
        raise ParameterError(
            f"{params.name}: the start has no masses ([mass]); identification needs a start "
            "value of every mass (a guess will do)"
        )
    _check_mass_structure(names, params, option)
    check_length_pairs(names, option)


def _check_mass_structure(names: Sequence[str], params: Params, option: str) -> None:
    """m_a, m_b, m_p and I_m enter the dynamics only through m_P = m_p + 3 m_b, I_eq =
    I_m + m_a a^2/3 + m_b a^2 and the gravity coefficient (m_a/2 + m_b) g a: a set of
    them whose columns in those three are dependent cannot be estimated. Checked at the
    limbs' mean a: a built robot's limbs differ by tenths of a millimetre, which makes the
    columns independent on paper and leaves them as inseparable in any data."""
    asked = [name for name in MASS_NAMES if name in names]
    if len(asked) < 2:
        return
    a, g = float(design_link(params.a)), float(np.linalg.norm(params.gravity))
    columns = {"m_a": (0.0, a * a / 3, g * a / 2), "m_b": (3.0, a * a, g * a),
               "m_p": (1.0, 0.0, 0.0), "I_m": (0.0, 1.0, 0.0)}  # fmt: skip
    matrix = np.array([columns[name] for name in asked]).T
    matrix = matrix / np.linalg.norm(matrix, axis=0)
    rank = int(np.linalg.matrix_rank(matrix, tol=1e-9))
    if rank < len(asked):
        raise ParameterError(
            f"{option} {', '.join(asked)}: they enter the dynamics only through "
            "m_P = m_p + 3 m_b, I_eq = I_m + m_a a^2/3 + m_b a^2 and the gravity coefficient "
            f"(m_a/2 + m_b) g a (derive/CONVENTIONS.md section 4), so any data sees {rank} "
            f"combinations of these {len(asked)}: estimate at most {rank} of them and hold "
            "the others at their values"
        )


def check_holdout(holdout: float) -> None:
    """Refuse a holdout that is not a fraction of the rows."""
    if not 0.0 <= holdout < 1.0:
        raise ParameterError(f"--holdout {holdout!r}: a fraction of the rows, from 0 to below 1")


# --- the segment function -----------------------------------------------------------

#: Names one pass of the segment function differentiates by (more take more passes): the
#: derivatives' cost grows with the columns (the state's 6 and these), so few.
DIRECTIONS = 4
#: Segments per call of the compiled function: the derivatives of this many (each
#: (3 L, 6 + DIRECTIONS)) are held at once, whatever the logs' length.
CHUNK_SEGMENTS = 64


def _row_model() -> tuple[ca.SX, ...]:
    """One row's symbols and RK4 step: (x, u, h, params, K_m, torque_limit, z, x_next,
    theta1), z the `_Z` entries in ``params`` and K_m."""
    f = model_functions()
    x, u, h = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("h")
    params = ca.SX.sym("params", len(PARAM_NAMES))
    motor, limit = ca.SX.sym("K_m"), ca.SX.sym("torque_limit")
    z = ca.vertcat(*(params[PARAM_NAMES.index(name)] for name in _ENTRIES), motor)
    tau = ca.fmin(ca.fmax(motor * u, -limit), limit)

    def rates(state: ca.SX) -> ca.SX:
        p_ddot, _ = f["forward_dynamics"](state[:3], state[3:], tau, ca.SX.zeros(3), params)
        return ca.vertcat(state[3:], p_ddot)

    x_next = rk4(lambda state, _: rates(state), x, h)
    theta, _ = f["ik"](x[:3], params)
    return x, u, h, params, motor, limit, z, x_next, theta[0, :].T


#: The segment functions' inputs, by name (the derivatives' function adds "D").
_SEGMENT_INPUTS = ["x0", "u", "h", "params", "K_m", "torque_limit"]


def _segment_symbols() -> tuple[ca.MX, ...]:
    """A segment's inputs: x0 [6], u [3 x L], h [1 x L], params, K_m, torque_limit."""
    return (
        ca.MX.sym("x0", 6), ca.MX.sym("u", 3, SEGMENT_ROWS), ca.MX.sym("h", 1, SEGMENT_ROWS),
        ca.MX.sym("params", len(PARAM_NAMES)), ca.MX.sym("K_m"), ca.MX.sym("torque_limit"),
    )  # fmt: skip


def _per_row(*values: ca.MX) -> list[ca.MX]:
    return [ca.repmat(value, 1, SEGMENT_ROWS) for value in values]


@functools.cache
def segment_angles_function() -> ca.Function:
    """(x0 [6], u [3 x L], h [1 x L], params, K_m, torque_limit) -> theta [3 x L]: one
    segment of `SEGMENT_ROWS` rows from the state x0 = (p, p_dot) (m, m/s), row k's input
    u held for h_k seconds (RK4), the angles theta1 at each row (rad); compiled into the
    cache. What a trial step of the fit costs (no derivatives)."""
    x, u, h, params, motor, limit, _, x_next, theta1 = _row_model()
    step = ca.Function("identify_angle_row", [x, u, h, params, motor, limit], [x_next, theta1])
    rows = step.mapaccum("identify_angle_rows", SEGMENT_ROWS, [0], [0])
    x0, u_rows, h_rows, p, k_m, tl = _segment_symbols()
    _, angles = rows(x0, u_rows, h_rows, *_per_row(p, k_m, tl))
    return compile_cached(
        ca.Function(
            "identify_angles",
            [x0, u_rows, h_rows, p, k_m, tl],
            [angles],
            _SEGMENT_INPUTS,
            ["angles"],
        )
    )


@functools.cache
def segment_function() -> ca.Function:
    """(x0 [6], u [3 x L], h [1 x L], params, K_m, torque_limit, D [n_z x DIRECTIONS]) ->
    (theta [3 x L], dtheta [3 x (6 + DIRECTIONS) L]): `segment_angles_function`'s angles
    and their derivatives with respect to x0 and along the directions D in `_Z` (row k's
    block at columns k (6 + DIRECTIONS) ...): exact sensitivities of the discrete RK4
    map, forward through the rows, compiled into the cache."""
    x, u, h, params, motor, limit, z, x_next, theta1 = _row_model()
    directions = ca.SX.sym("D", len(_Z), DIRECTIONS)
    sensitivity = ca.SX.sym("S", 6, 6 + DIRECTIONS)

    def along(value: ca.SX) -> ca.SX:  # d value / d (x0, directions) from d x / d (x0, D)
        return ca.jacobian(value, x) @ sensitivity + ca.horzcat(
            ca.SX.zeros(value.shape[0], 6), ca.jacobian(value, z) @ directions
        )

    step = ca.Function(
        "identify_row", [x, sensitivity, u, h, params, motor, limit, directions],
        [x_next, along(x_next), theta1, along(theta1)],
    )  # fmt: skip
    rows = step.mapaccum("identify_rows", SEGMENT_ROWS, [0, 1], [0, 1])
    x0, u_rows, h_rows, p, k_m, tl = _segment_symbols()
    d = ca.MX.sym("D", len(_Z), DIRECTIONS)
    start = ca.DM(np.hstack([np.eye(6), np.zeros((6, DIRECTIONS))]))
    _, _, angles, derivatives = rows(x0, start, u_rows, h_rows, *_per_row(p, k_m, tl, d))
    segment = ca.Function(
        "identify_segment",
        [x0, u_rows, h_rows, p, k_m, tl, d],
        [angles, derivatives],
        [*_SEGMENT_INPUTS, "D"],
        ["angles", "derivatives"],
    )
    return compile_cached(segment, FIT_FLAGS)


def load_fit_functions() -> None:
    """Compile (on a machine's first use) or load the fit's two functions from the cache."""
    segment_angles_function()
    segment_function()


@functools.lru_cache(maxsize=8)
def _mapped(count: int, derivatives: bool) -> ca.Function:
    function = segment_function() if derivatives else segment_angles_function()
    return function.map(count, "thread", 2)


# --- the problem --------------------------------------------------------------------


@dataclass
class _Segments:
    """The segments of the logs, stacked: inputs u (n, L, 3), steps h (n, L), measured
    angles (n, L, 3), row weights (n, L: 1 a row of the log, 0 padding), and where each
    came from (log index, first row)."""

    u: np.ndarray
    h: np.ndarray
    measured: np.ndarray
    weight: np.ndarray
    origin: list[tuple[int, int]]

    def __len__(self) -> int:
        return len(self.u)

    def every(self, step: int) -> _Segments:
        """Every ``step``-th segment."""
        return _Segments(self.u[::step], self.h[::step], self.measured[::step],
                         self.weight[::step], self.origin[::step])  # fmt: skip


def _cut(logs: Sequence[RunLog]) -> _Segments:
    u, h, measured, weight, origin = [], [], [], [], []
    for index, log in enumerate(logs):
        for first in range(0, len(log), SEGMENT_ROWS):
            rows = min(SEGMENT_ROWS, len(log) - first)
            if rows < MIN_SEGMENT_ROWS:
                continue
            stop = first + rows
            steps = np.zeros(SEGMENT_ROWS)
            steps[: rows - 1] = np.diff(log.t[first:stop])
            pad = ((0, SEGMENT_ROWS - rows), (0, 0))
            u.append(np.pad(log.inputs[first:stop], pad))
            measured.append(np.pad(log.theta[first:stop], pad))
            h.append(steps)
            weight.append(np.r_[np.ones(rows), np.zeros(SEGMENT_ROWS - rows)])
            origin.append((index, first))
    return _Segments(np.array(u), np.array(h), np.array(measured), np.array(weight), origin)


class _Problem:
    """The fit's model of the segments: evaluation, the normal equations, the step."""

    def __init__(self, segments: _Segments, params: Params, K_m: float, torque_limit: float,
                 names: Sequence[str], input_kind: str) -> None:  # fmt: skip
        self.segments, self.params, self.names = segments, params, list(names)
        self._functions: dict[tuple[int, bool], BufferedFunction] = {}
        self.K_m, self.torque_limit = (K_m if input_kind == "voltage" else 1.0), torque_limit
        self.z0 = np.r_[params.vector()[[PARAM_NAMES.index(n) for n in _ENTRIES]], self.K_m]
        # the directions each name moves z in: z = z0 + D (theta - theta0)
        directions = np.zeros((len(_Z), len(self.names)))
        for j, name in enumerate(self.names):
            for entry in _entries_of(name, params, self.names):
                directions[_Z.index(entry), j] = 1.0
        start = self.z0[np.argmax(directions, axis=0)]  # each name's first entry
        # The fit's own coordinates: a static torque estimated with the Coulomb one of the
        # same joints is fitted as its excess over it, bounded below by 0 (breakaway is at
        # least sliding: a parameter file's rule kept during the fit), theta = T eta.
        self.to_names = np.eye(len(self.names))
        self.labels = list(self.names)
        for j, name in enumerate(self.names):
            coulomb = name.replace("static", "coulomb")
            if name.startswith("static") and coulomb in self.names:
                self.to_names[j, self.names.index(coulomb)] = 1.0
                self.labels[j] = f"{name} - {coulomb}"
        self.directions = directions @ self.to_names
        self.start = np.linalg.solve(self.to_names, start)
        self.lower = np.array([_lower_bound(name) for name in self.names])
        self.upper = np.full(len(self.names), math.inf)
        self._bound_by_breakaway()

    def named(self, eta: np.ndarray) -> np.ndarray:
        """The names' values of the fit's coordinates ``eta``."""
        return self.to_names @ eta

    def covariance_in_names(self, covariance: np.ndarray) -> np.ndarray:
        return self.to_names @ covariance @ self.to_names.T

    def information_in_names(self, information: np.ndarray) -> np.ndarray:
        inverse = np.linalg.inv(self.to_names)
        return inverse.T @ information @ inverse

    def _bound_by_breakaway(self) -> None:
        """static_i >= coulomb_i (a parameter file's rule) as bounds of the fit, not a check
        after it: a name that moves coulomb_i while static_i is held stays below it, one that
        moves static_i while coulomb_i is held stays above it."""
        moved = self.directions.sum(axis=1) > 0
        for i in (1, 2, 3):
            c, b = _Z.index(f"coulomb_{i}"), _Z.index(f"static_{i}")
            gap = self.z0[b] - self.z0[c]
            for j in range(len(self.names)):
                if self.directions[c, j] and not moved[b]:
                    self.upper[j] = min(self.upper[j], self.start[j] + gap)
                if self.directions[b, j] and not moved[c]:
                    self.lower[j] = max(self.lower[j], self.start[j] - gap)

    def project(self, theta: np.ndarray, step: np.ndarray) -> np.ndarray:
        """theta + step; where that would reach or cross a bound, nine tenths of the way to
        the bound instead (a value never lands on it)."""
        trial = theta + step
        bounded = np.isfinite(self.lower)
        low = np.where(bounded, self.lower, 0.0)
        crossing = bounded & (trial <= low)
        trial = np.where(crossing, low + (theta - low) / 10, trial)
        capped = np.isfinite(self.upper)
        high = np.where(capped, self.upper, 0.0)
        above = capped & (trial >= high)
        return np.where(above, high - (high - theta) / 10, trial)

    def z(self, theta: np.ndarray) -> np.ndarray:
        return self.z0 + self.directions @ (theta - self.start)

    def vector(self, theta: np.ndarray) -> tuple[np.ndarray, float]:
        """The parameter vector and K_m of ``theta``."""
        z, vector = self.z(theta), self.params.vector().copy()
        vector[[PARAM_NAMES.index(n) for n in _ENTRIES]] = z[:-1]
        return vector, float(z[-1])

    def subset(self, step: int) -> _Problem:
        """The same fit on every ``step``-th segment."""
        subset = copy.copy(self)
        subset.segments, subset._functions = self.segments.every(step), {}
        return subset

    def _chunks(self) -> list[slice]:
        n = len(self.segments)
        return [slice(i, min(i + CHUNK_SEGMENTS, n)) for i in range(0, n, CHUNK_SEGMENTS)]

    def _call(self, chunk: slice, states: np.ndarray, theta: np.ndarray,
              directions: np.ndarray | None = None) -> dict[str, np.ndarray]:  # fmt: skip
        """The compiled function on the segments of ``chunk`` (with the derivatives along
        ``directions``, (n_z, DIRECTIONS), if given): its outputs, arrays it reuses."""
        count, derivatives = chunk.stop - chunk.start, directions is not None
        key = (count, derivatives)
        if key not in self._functions:  # bound once: binding costs more than a call
            self._functions[key] = BufferedFunction(_mapped(count, derivatives), count)
        function, seg = self._functions[key], self.segments
        vector, motor = self.vector(theta)
        inputs = function.inputs
        inputs["x0"][...] = states[chunk]
        inputs["u"][...] = seg.u[chunk]
        inputs["h"][...] = seg.h[chunk].reshape(inputs["h"].shape)
        inputs["params"][...] = vector
        inputs["K_m"][...] = motor
        inputs["torque_limit"][...] = self.torque_limit
        if directions is not None:
            inputs["D"][...] = directions.T
        function()
        return function.outputs

    def simulated(self, states: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The simulated angles (n, L, 3), rad (the padding rows' as they come)."""
        out = np.empty(self.segments.measured.shape)
        for chunk in self._chunks():
            out[chunk] = self._call(chunk, states, theta)["angles"]
        return out

    def cost(self, states: np.ndarray, theta: np.ndarray) -> float:
        """The squared error over the logs' rows, rad^2: what a trial step costs."""
        residual = self.segments.measured - self.simulated(states, theta)
        return float(np.sum((residual * self.segments.weight[:, :, None]) ** 2))

    def normal(self, states: np.ndarray, theta: np.ndarray) -> _Normal:
        """The normal equations at (``states``, ``theta``), accumulated `CHUNK_SEGMENTS`
        segments at a time (memory bounded whatever the logs' length), the names
        `DIRECTIONS` at a time."""
        seg, k, rows = self.segments, len(self.names), SEGMENT_ROWS
        columns = 6 + DIRECTIONS
        blocks = [self.directions[:, i : i + DIRECTIONS] for i in range(0, max(k, 1), DIRECTIONS)]
        parts = []
        for chunk in self._chunks():
            count = chunk.stop - chunk.start
            weight = np.repeat(seg.weight[chunk], 3, axis=1)[:, :, None]
            d_theta = []
            for block in blocks:
                padded = np.zeros((len(_Z), DIRECTIONS))
                padded[:, : block.shape[1]] = block
                out = self._call(chunk, states, theta, padded)
                # (count, L, columns, 3) -> (count, 3 L, columns): row k's joints in turn
                d = out["derivatives"].reshape(count, rows, columns, 3).transpose(0, 1, 3, 2)
                d = d.reshape(count, 3 * rows, columns) * weight
                d_theta.append(d[:, :, 6 : 6 + block.shape[1]])
            residual = (seg.measured[chunk] - out["angles"]).reshape(count, -1) * weight[:, :, 0]
            parts.append(_Normal.of(residual, d[:, :, :6], np.concatenate(d_theta, axis=2)))
        return _Normal.joined(parts)


def _lower_bound(name: str) -> float:
    """A name's lower bound: 0 where a parameter file holds it >= 0 or > 0 (`FIELD_BOUNDS`;
    a joint's friction entry as its key; K_m > 0), else none."""
    return 0.0 if name == "K_m" or FIELD_BOUNDS[field_key(name)] is not None else -math.inf


@dataclass
class _Normal:
    """The normal equations' blocks over the segments and the parameters."""

    A: np.ndarray  # (n, 6, 6)
    B: np.ndarray  # (n, 6, k)
    C: np.ndarray  # (k, k)
    g_state: np.ndarray  # (n, 6)
    g_theta: np.ndarray  # (k,)
    cost: float

    @classmethod
    def joined(cls, parts: Sequence[_Normal]) -> _Normal:
        """The normal equations of the segments of all ``parts``."""
        return cls(
            np.concatenate([part.A for part in parts]),
            np.concatenate([part.B for part in parts]),
            np.sum([part.C for part in parts], axis=0),
            np.concatenate([part.g_state for part in parts]),
            np.sum([part.g_theta for part in parts], axis=0),
            math.fsum(part.cost for part in parts),
        )

    @classmethod
    def of(cls, residual, d_state, d_theta) -> _Normal:
        return cls(
            np.einsum("sri,srj->sij", d_state, d_state),
            np.einsum("sri,srj->sij", d_state, d_theta),
            np.einsum("sri,srj->ij", d_theta, d_theta),
            np.einsum("sri,sr->si", d_state, residual),
            np.einsum("sri,sr->i", d_theta, residual),
            float(np.sum(residual**2)),
        )

    def reduced(self, damping: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The parameters' normal matrix with the states eliminated, its right-hand side,
        and the damped states' inverse blocks."""
        A = self.A + damping * _diagonal(self.A) + 1e-30 * np.eye(6)
        try:
            inverse = np.linalg.inv(A)
        except np.linalg.LinAlgError:  # a segment's state unseen undamped: its least squares
            inverse = np.linalg.pinv(A)
        BtAinv = np.einsum("sij,sik->sjk", self.B, inverse)
        N = self.C + damping * np.diag(np.diag(self.C)) - np.einsum("sjk,skl->jl", BtAinv, self.B)
        rhs = self.g_theta - np.einsum("sjk,sk->j", BtAinv, self.g_state)
        return N, rhs, inverse


def _diagonal(blocks: np.ndarray) -> np.ndarray:
    """The diagonal part of each (6, 6) block."""
    return np.einsum("sii->si", blocks)[:, :, None] * np.eye(blocks.shape[-1])


#: (iteration, RMS residual rad, the part fitted: "" for every row, else which).
Progress = Callable[[int, float, str], None]


Fitted = tuple[np.ndarray, np.ndarray, "_Normal", int, bool]


def _fit(problem: _Problem, states: np.ndarray, theta: np.ndarray, free: bool,
         progress: Progress | None = None, convergence: float = CONVERGENCE,
         part: str = "") -> Fitted:  # fmt: skip
    """Levenberg-Marquardt on the segments' states (and the parameters if ``free``) until
    a step lowers the squared error by less than ``convergence`` of it: the states, the
    parameters, the normal equations there, iterations, converged. ``part`` names the
    segments fitted, for ``progress``."""
    rows = float(np.sum(problem.segments.weight)) * 3
    normal = problem.normal(states, theta)
    if not math.isfinite(normal.cost):
        raise IdentificationError(_non_finite_start(problem, states, theta))
    damping = 1e-3
    for iteration in range(1, MAX_ITERATIONS + 1):
        while True:
            N, rhs, inverse = normal.reduced(damping)
            step_theta = np.linalg.solve(N, rhs) if free and len(theta) else np.zeros(len(theta))
            trial_theta = problem.project(theta, step_theta)
            cut = trial_theta != theta + step_theta
            if cut.any() and not cut.all():  # the others' step given the bound's cut ones
                held, rest = trial_theta[cut] - theta[cut], ~cut
                step_theta[cut] = held
                step_theta[rest] = np.linalg.solve(
                    N[np.ix_(rest, rest)], rhs[rest] - N[np.ix_(rest, cut)] @ held
                )
                trial_theta = problem.project(theta, step_theta)
            # the states' step for the parameters' step as taken (a bound may have cut it)
            g = normal.g_state - np.einsum("sij,j->si", normal.B, trial_theta - theta)
            step_states = np.einsum("sij,sj->si", inverse, g)
            trial_cost = problem.cost(states + step_states, trial_theta)
            if math.isfinite(trial_cost) and trial_cost <= normal.cost:
                break
            damping *= 4.0
            if damping > 1e12:
                if math.isfinite(trial_cost):  # no step lowers it: at the minimum
                    return states, theta, normal, iteration, True
                raise IdentificationError(
                    "the fit diverged: every step leaves the plant's simulation non-finite; "
                    "start nearer (--params), or estimate fewer names"
                )
        decrease = normal.cost - trial_cost
        small = free and _below_standard_errors(normal, trial_theta - theta, rows)
        states, theta = states + step_states, trial_theta
        normal = problem.normal(states, theta)  # the derivatives only where a step landed
        damping = max(damping / 3.0, 1e-9)
        if progress is not None:
            progress(iteration, math.sqrt(normal.cost / rows), part)
        if decrease <= convergence * normal.cost or small:
            return states, theta, normal, iteration, True
    return states, theta, normal, MAX_ITERATIONS, False


#: A row interval this many times the log's median is a gap (or the times are uneven).
GAP_FACTOR = 1.5


def _non_finite_start(problem: _Problem, states: np.ndarray, theta: np.ndarray) -> str:
    """Why the plant's simulation is not finite from the starting guess: the first segment
    that fails, where it is, and the cause its times point to (times in ms, uneven times)
    before the units of the angles and inputs."""
    seg = problem.segments
    failing = ~np.isfinite(problem.simulated(states, theta)).all(axis=(1, 2))
    s = int(np.argmax(failing))
    log, first = seg.origin[s]
    rows = int(seg.weight[s].sum())
    steps = seg.h[:, :-1][seg.weight[:, 1:] > 0]  # every log's row intervals
    median, widest = float(np.median(steps)), float(seg.h[s, : rows - 1].max())
    where = f"log {log + 1}'s rows {first + 1} to {first + rows}"
    if median > 0.1:
        cause = (f"its rows are {median:.4g} s apart (the median): times in ms? t must be in s, "
                 "and the fit steps the plant from row to row")  # fmt: skip
    elif widest > GAP_FACTOR * median:
        cause = (
            f"its rows are up to {widest:.4g} s apart where the logs' median is {median:.4g} s: "
            "uneven times or a gap, which the fit steps across with the input held; split the "
            "log at it (a file each side), or resample it evenly"
        )
    else:
        cause = ("a segment left the workspace: check the log's columns and units (angles in "
                 "rad, inputs in V or N m) and the start's geometry")  # fmt: skip
    return f"the plant's simulation is not finite from the starting guess on {where}: {cause}"


def _below_standard_errors(normal: _Normal, step: np.ndarray, rows: float) -> bool:
    """Whether ``step`` moves every parameter by less than `STEP_CONVERGENCE` of its
    standard error (from ``normal``, undamped): further steps would change no estimate."""
    if not len(step):
        return False
    N, _, _ = normal.reduced()
    if not np.isfinite(N).all():
        return False
    with np.errstate(invalid="ignore", divide="ignore"):
        errors = np.sqrt(np.diag(np.linalg.pinv(N)) * normal.cost / rows)
    return bool(np.all(np.abs(step) < STEP_CONVERGENCE * errors))


def _initial_states(robot: Robot, segments: _Segments) -> np.ndarray:
    """Each segment's starting state from its first rows: p by the forward kinematics of
    the measured angles, p_dot from their slope over the first rows (a line fit), all
    segments in one batch."""
    rows = np.minimum(segments.weight.sum(axis=1).astype(int), 15)
    used = (np.arange(15)[None, :] < rows[:, None]).astype(float)  # (n, 15)
    t = np.concatenate([np.zeros((len(segments), 1)), np.cumsum(segments.h[:, :14], axis=1)], 1)
    angles = segments.measured[:, :15]
    t_mean = (t * used).sum(axis=1) / rows
    a_mean = (angles * used[:, :, None]).sum(axis=1) / rows[:, None]
    dt = (t - t_mean[:, None]) * used
    slope = np.einsum("sr,srj->sj", dt, angles - a_mean[:, None, :]) / (dt**2).sum(axis=1)[:, None]
    p = robot.fk(angles[:, 0])
    p_dot = np.linalg.solve(robot.jacobian(p), slope[:, :, None])[:, :, 0]
    return np.hstack([p, p_dot])


def identify(
    logs: Sequence[RunLog],
    params: Params,
    names: Sequence[str],
    K_m: float,
    torque_limit: float = math.inf,
    holdout: float = 0.0,
    progress: Progress | None = None,
) -> Identification:
    """Estimate ``names`` from ``logs`` (see the module's docstring).

    Parameters
    ----------
    logs : sequence of RunLog
        Each driven by voltages, or each by torques.
    params : Params
        The start: every parameter not estimated is held at its value.
    names : sequence of str
        Among `ESTIMABLE`.
    K_m : float, N m/V
        The motor constant (the start, if ``"K_m"`` is estimated).
    torque_limit : float, N m
        The driver's limit the logged run had (inf: none).
    holdout : float
        The fraction of each log's rows, at its end, kept out of the fit and scored after.
    progress : callable (iteration, RMS residual rad, part), optional
        Called after each iteration; ``part`` is "" where the iteration fitted every row,
        else which segments (a long log's fit starts on an evenly spread subset).

    Raises
    ------
    ParameterError
        Names that do not exist or that the model's structure cannot separate; too few
        rows; a bad holdout.
    IdentificationError
        The logs cannot separate the names at the start (the combination named), or the
        estimates make no robot.
    FitFailedError
        The fit did not converge, or at its end the logs cannot separate the names: its
        ``result`` is the point it reached, for diagnosis (no robot to run).
    """
    kinds = {log.input_kind for log in logs}
    if len(kinds) > 1:
        raise ParameterError("the logs mix voltages and torques: give logs of one kind")
    kind = kinds.pop()
    check_names(names, params, kind)
    check_holdout(holdout)
    _warn_if_repeated(logs)
    _warn_if_uneven(logs)
    fitted_logs, held_logs = [], []
    for log in logs:
        keep = len(log) - round(holdout * len(log))
        fitted_logs.append(log.rows(0, keep))
        if keep < len(log):
            held_logs.append(log.rows(keep, len(log)))
    segments = _cut(fitted_logs)
    needed = 6 * len(segments) + len(names)
    rows = 3 * int(segments.weight.sum()) if len(segments) else 0
    fitted_rows = int(segments.weight.sum()) if len(segments) else 0
    if fitted_rows < SEGMENT_ROWS or rows < ROWS_PER_UNKNOWN * needed:
        raise ParameterError(
            f"{fitted_rows} rows to fit (of {sum(len(log) for log in fitted_logs)}; a log's "
            f"last rows under {MIN_SEGMENT_ROWS} make no segment) are too few: each segment of "
            f"{SEGMENT_ROWS} rows fits its own state (6 unknowns) besides the {len(names)} "
            f"names, and a fit needs {ROWS_PER_UNKNOWN} angles an unknown; give at least "
            f"{max(SEGMENT_ROWS, -(-ROWS_PER_UNKNOWN * needed // 3))} rows"
        )
    if held_logs and not len(_cut(held_logs)):
        raise ParameterError(
            f"--holdout {holdout!r} keeps {sum(len(log) for log in held_logs)} rows out, too "
            f"few to score: a held-out part needs {MIN_SEGMENT_ROWS} rows or more"
        )
    robot = Robot(params)
    problem = _Problem(segments, params, K_m, torque_limit, names, kind)
    eta = problem.start.copy()  # the fit's coordinates (`_Problem.to_names`)
    # a long log's fit starts from the fit of an evenly spread subset of its segments
    every = len(segments) // COARSE_SEGMENTS if len(segments) > 2 * COARSE_SEGMENTS else 1
    coarse = None
    if every > 1:  # what the subset cannot see or fit, every row may: then from the start
        subset = problem.subset(every)
        part = f"the start: one segment in {every}, {len(subset.segments)} of {len(segments)}"
        try:
            subset_states, _, subset_normal, _, _ = _fit(
                subset, _initial_states(robot, subset.segments), eta, free=False,
                convergence=STATES_CONVERGENCE,
            )  # fmt: skip
            _check_information(subset, subset_normal, eta)
            coarse = _fit(subset, subset_states, eta, True, progress, part=part)[1]
        except IdentificationError:
            coarse = None
    if coarse is None:
        states, _, normal, _, _ = _fit(
            problem,
            _initial_states(robot, segments),
            eta,
            free=False,
            convergence=STATES_CONVERGENCE,
        )
        _check_information(problem, normal, eta)
    else:
        eta, states = coarse, _initial_states(robot, segments)
    states, eta, normal, iterations, converged = _fit(problem, states, eta, True, progress)
    theta = problem.named(eta)
    N_eta, _, _ = normal.reduced()
    N = problem.information_in_names(N_eta)
    dof = rows - needed
    variance = normal.cost / dof
    try:
        with np.errstate(invalid="raise", over="raise", divide="raise"):
            if not np.isfinite(N).all():
                raise FloatingPointError("not finite")
            rank, condition = _rank_and_condition(N)
            failure = (
                _inseparable(names, N, theta, "at the fit's end, ") if rank < len(names) else ""
            )
    except (np.linalg.LinAlgError, FloatingPointError):  # a state or a name so far out
        # that its sensitivities overflow (a negative diagonal, eigenvalues that do not
        # converge)
        rank, condition = 0, math.inf
        failure = (
            "the fit ended where the plant's sensitivities are not finite (a segment's state "
            "or a name far out): its estimates are no fit; start nearer (--params of closer "
            "values), or estimate fewer names"
        )
        N_eta = np.full(N_eta.shape, np.nan)
    if not (failure or converged):
        failure = (
            f"the fit did not converge in {iterations} iterations (RMS residual "
            f"{math.sqrt(normal.cost / rows):.4g} rad at its last point): its estimates are "
            "no fit; start nearer (--params of closer values), estimate fewer names, or "
            "give more logs"
        )
    with np.errstate(invalid="ignore", divide="ignore"):  # NaN where rank deficient: failed
        inverse = np.full(N.shape, np.nan) if rank < len(names) else np.linalg.inv(N_eta)
        covariance_eta = variance * inverse
        covariance = problem.covariance_in_names(covariance_eta)
        errors = np.sqrt(np.diag(covariance))
        correlations = covariance / np.outer(errors, errors)
    estimates = {
        name: Estimate(float(v), float(se), (float(v - Z95 * se), float(v + Z95 * se)),
                       float(start))
        for name, v, se, start in zip(names, theta, errors, problem.named(problem.start),
                                      strict=True)
    }  # fmt: skip
    if failure:
        vector, motor = problem.vector(eta)
        try:
            reached = Params.from_vector(vector, name=f"{params.name}-failed-fit")
        except ParameterError:  # no robot either: the message says enough
            raise FitFailedError(failure) from None
        raise FitFailedError(failure, Identification(
            estimates, reached, motor if kind == "voltage" else K_m,
            math.sqrt(normal.cost / rows), math.nan, rank, condition, correlations,
            iterations, converged, tuple(_fitted_logs(problem, states, eta, fitted_logs,
                                                      held=False)),
            measurement_floor(fitted_logs),
        ))  # fmt: skip
    _warn_if_confounded(names, correlations)
    floor, rms_fit = measurement_floor(fitted_logs), math.sqrt(normal.cost / rows)
    logs_out = _fitted_logs(problem, states, eta, fitted_logs, held=False)
    whiteness = residual_whiteness(logs_out)
    correlated = whiteness.p_value < WHITENESS_ALPHA and whiteness.largest > WHITENESS_RHO
    if correlated and rms_fit > WHITENESS_FLOOR * floor:
        warnings.warn(
            "the residuals are not white (a joint's autocorrelation up to "
            f"{whiteness.largest:.3f} over {WHITENESS_LAGS} rows, the joints' mean at lag 1 "
            f"{whiteness.autocorrelation[0]:+.3f}; Ljung-Box Q = {whiteness.q:.4g} over "
            f"{WHITENESS_LAGS} lags of each joint, p = "
            f"{whiteness.p_value:.2g}): the model misses something the logs hold (a wrong held "
            "value or geometry, an unmodelled effect), and the intervals, which assume white "
            "errors, are too narrow",
            IdentificationWarning,
            2,
        )
    if rms_fit > FLOOR_WARNING * floor:
        warnings.warn(
            f"the RMS residual {rms_fit:.4g} rad is {rms_fit / floor:.3g}x the logs' "
            f"measurement floor {floor:.4g} rad (their encoders and noise, from the data): the "
            "model misses something the logs hold (a wrong held value or geometry, an "
            "unmodelled effect), and the intervals, which assume the model right, are too "
            "narrow",
            IdentificationWarning,
            2,
        )
    errors_eta = np.sqrt(np.diag(covariance_eta))
    bounds = zip(problem.labels, eta, problem.lower, problem.upper, errors_eta, strict=True)
    for label, value, low, high, error in bounds:
        for bound, near in ((low, value - low < error), (high, high - value < error)):
            if math.isfinite(bound) and near:
                warnings.warn(
                    f"{label} = {value:.4g} is within a standard error ({error:.2g}) of its "
                    f"bound {bound:.4g}{_BREAKAWAY if bound == high else ''}, so its interval "
                    "reaches past it: the logs tell little about it, or want a value beyond it "
                    "(the model lacking something, a wrong held value); excite it more, hold "
                    "it at a value, or estimate what it stands in for",
                    IdentificationWarning,
                    2,
                )
    vector, motor = problem.vector(eta)
    try:
        identified = Params.from_vector(vector, name=f"{params.name}-identified")
    except ParameterError as exc:
        hint = (
            "estimate the static torque with the Coulomb one of the same joints (static with "
            "coulomb, static_2 with coulomb_2: the fit then keeps them in order), or hold both"
            if "friction.static" in str(exc)
            else "start nearer (--params of closer values), or estimate fewer names"
        )
        raise IdentificationError(f"the estimates make no robot: {exc}; {hint}") from None
    rms_holdout = math.nan
    if held_logs:
        held = _Problem(_cut(held_logs), identified, motor, torque_limit, [], kind)
        held_states, _, held_normal, _, _ = _fit(
            held, _initial_states(Robot(identified), held.segments), np.zeros(0), free=False
        )
        rms_holdout = math.sqrt(held_normal.cost / (3 * held.segments.weight.sum()))
        rms_fit = math.sqrt(normal.cost / rows)
        if rms_holdout > HOLDOUT_WARNING * rms_fit:
            warnings.warn(
                f"the held-out rows fit {rms_holdout / rms_fit:.2f}x worse than the fitted "
                f"ones ({rms_holdout:.4g} against {rms_fit:.4g} rad): the model misses "
                "something the logs show (a friction entry held at a wrong value, such as "
                "static or stribeck_velocity?), and the intervals, which assume the model "
                "is right, are too narrow; estimate or correct it",
                IdentificationWarning,
                2,
            )
        logs_out += _fitted_logs(held, held_states, np.zeros(0), held_logs, held=True)
    return Identification(
        estimates, identified, motor if kind == "voltage" else K_m,
        math.sqrt(normal.cost / rows), rms_holdout, rank, condition, correlations,
        iterations, converged, tuple(logs_out), floor, whiteness,
    )  # fmt: skip


@dataclass(frozen=True)
class Information:
    """The Fisher information of names on a run, at known states and parameters.

    Attributes
    ----------
    fisher : ndarray, shape (k, k)
        In the names' units, for angles measured with standard deviation ``sigma`` (rad).
    rank : int
    condition : float
        Of its correlation form (unit-free): what ``identify`` reports.
    log_det : float
        log det of it in relative units (each name scaled by its value, or 1 where 0).
    """

    fisher: np.ndarray
    rank: int
    condition: float
    log_det: float


def run_information(
    log: RunLog,
    states: np.ndarray,
    params: Params,
    names: Sequence[str],
    K_m: float,
    sigma: float,
    torque_limit: float = math.inf,
) -> Information:
    """The Fisher information of ``names`` on ``log`` (its angles measured with noise of
    standard deviation ``sigma``, rad) where the robot is ``params`` and ``states`` (rows,
    6: p and p_dot at each of the log's rows, m, m/s) are known: a simulated run's, for
    designing an experiment before it is made."""
    check_names(names, params, log.input_kind)
    segments = _cut([log])
    problem = _Problem(segments, params, K_m, torque_limit, names, log.input_kind)
    starts = np.array([states[first] for _, first in segments.origin])
    N = problem.information_in_names(problem.normal(starts, problem.start).reduced()[0])
    fisher = N / sigma**2
    rank, condition = _rank_and_condition(N)
    start = problem.named(problem.start)
    scale = np.where(start != 0, np.abs(start), 1.0)
    sign, log_det = np.linalg.slogdet(fisher * np.outer(scale, scale))
    return Information(fisher, rank, condition, float(log_det) if sign > 0 else -math.inf)


def _fitted_logs(problem: _Problem, states: np.ndarray, theta: np.ndarray,
                 logs: Sequence[RunLog], held: bool) -> list[FittedLog]:  # fmt: skip
    """Each log's segments' rows, measured and simulated, back to back."""
    simulated = problem.simulated(states, theta)
    out = []
    for index, log in enumerate(logs):
        parts = [(first, s) for s, (i, first) in enumerate(problem.segments.origin) if i == index]
        t, measured, fitted = [], [], []
        for first, s in parts:
            rows = int(problem.segments.weight[s].sum())
            t.append(log.t[first : first + rows])
            measured.append(problem.segments.measured[s, :rows])
            fitted.append(simulated[s, :rows])
        if parts:
            out.append(FittedLog(log.source, np.concatenate(t), np.concatenate(measured),
                                 np.concatenate(fitted), held))  # fmt: skip
    return out


def _rank_and_condition(N: np.ndarray) -> tuple[int, float]:
    """The rank and condition number of ``N``'s correlation form."""
    scale = np.sqrt(np.diag(N))
    if len(N) == 0 or (scale == 0).any():
        return int(np.count_nonzero(scale)), math.inf
    eigenvalues = np.linalg.eigvalsh(N / np.outer(scale, scale))
    rank = int(np.count_nonzero(eigenvalues > RANK_TOLERANCE * eigenvalues.max()))
    condition = eigenvalues.max() / eigenvalues.min() if eigenvalues.min() > 0 else math.inf
    return rank, float(condition)


def _check_information(problem: _Problem, normal: _Normal, theta: np.ndarray) -> None:
    """Refuse names the logs cannot see, or cannot separate, naming the combination."""
    names = problem.labels
    N, _, _ = normal.reduced()
    scale = np.sqrt(np.clip(np.diag(N), 0.0, None))
    unseen = [
        name for name, s in zip(names, scale, strict=True) if s <= 1e-12 * max(scale.max(), 1e-300)
    ]
    if unseen:
        raise IdentificationError(
            f"{', '.join(unseen)}: no effect on the angles of these logs at the start values "
            "(a friction law's velocity where its torque is 0, a static torque equal to the "
            "Coulomb one...): estimate it with the entries that make it matter"
        )
    rank, _ = _rank_and_condition(N)
    if rank < len(names):
        raise IdentificationError(_inseparable(names, N, theta))


def _inseparable(names: Sequence[str], N: np.ndarray, theta: np.ndarray, when: str = "") -> str:
    """What the logs cannot separate (``N`` rank deficient at ``theta``): the names its
    weakest direction moves and in what proportions of their values, and the advice."""
    scale = np.sqrt(np.clip(np.diag(N), 1e-300, None))
    rank, _ = _rank_and_condition(N)
    _, vectors = np.linalg.eigh(N / np.outer(scale, scale))
    direction = vectors[:, 0] / scale  # in the names' units
    relative = direction / np.where(theta != 0, np.abs(theta), 1.0)
    relative /= np.abs(relative).max()
    moved = [(name, r) for name, r in zip(names, relative, strict=True) if abs(r) > 1e-3]
    together = ", ".join(f"{r:+.3g} {name}" for name, r in moved)
    return (
        f"{when}these logs cannot separate {', '.join(n for n, _ in moved)}: changing them "
        f"together in the proportions ({together}) of their values leaves the angles unchanged "
        f"(Fisher information rank {rank} of {len(names)}); hold one of them at its value, or "
        "excite the robot more"
    )


#: Why a fit's upper bound is there: a held static torque caps the Coulomb one.
_BREAKAWAY = " (the held static torque: breakaway is at least sliding)"


def measurement_floor(logs: Sequence[RunLog]) -> float:
    """The RMS of the measurement's own error in ``logs`` (rad), from the data: the angles'
    second differences, whose variance is 6 sigma^2 for white errors (the encoder's
    quantisation and the noise) where the motion's own second difference, theta_ddot
    dt^2, is far below them (1e-5 rad at 1 kHz); a coarse log's estimate is high."""
    second = [np.diff(log.theta, 2, axis=0).ravel() for log in logs if len(log) > 2]
    if not second:
        return math.nan
    return float(np.sqrt(np.mean(np.square(np.concatenate(second))) / 6.0))


#: The lags of the residuals' whiteness test, and the p-value below which it warns if an
#: autocorrelation is also above `WHITENESS_RHO`: on a long log the test finds the
#: encoders' own rounding correlated (0.02 at some lags: a deterministic function of the
#: motion without noise to dither it), where a model error leaves 0.2 and more.
WHITENESS_LAGS, WHITENESS_ALPHA, WHITENESS_RHO = 10, 1e-3, 0.1
#: Below this fraction of the logs' measurement floor the residual is rounding, not a
#: model's miss, and its correlation says nothing: a noise-free log fitted by its own model
#: leaves 1e-15 rad, correlated 0.88 at lag 1 (a right model on a measured log leaves about
#: the floor; a wrong one more).
WHITENESS_FLOOR = 0.01


@dataclass(frozen=True)
class Whiteness:
    """The fitted residuals' whiteness: their autocorrelation at lags 1 .. `WHITENESS_LAGS`
    rows (the three joints' mean; `largest` any joint's), the Ljung-Box statistic summed
    over the joints and its p-value (chi-squared with 3 `WHITENESS_LAGS` degrees of
    freedom). A right model leaves
    the encoders' and the noise's errors, white (|autocorrelation| about 0.01 on the paper
    run's log, 0.02 with encoders and no noise); a wrong one a slowly varying error, 0.2 to
    0.99 at lag 1."""

    autocorrelation: tuple[float, ...]
    q: float
    p_value: float
    #: The largest |autocorrelation| of any joint at any lag (one joint's error is not
    #: diluted by the others' white ones).
    largest: float

    def record(self) -> dict[str, object]:
        return {"autocorrelation": list(self.autocorrelation), "largest": self.largest,
                "ljung_box_q": self.q, "p_value": self.p_value, "lags": WHITENESS_LAGS}  # fmt: skip


def residual_whiteness(logs: Sequence[FittedLog]) -> Whiteness:
    """The Ljung-Box test of the residuals (measured - fitted) of ``logs``, each joint's
    over every row back to back (a segment's start joins the previous one's end)."""
    from scipy.stats import chi2

    residual = np.concatenate([log.measured - log.fitted for log in logs])
    residual = residual - residual.mean(axis=0)
    n = len(residual)
    lags = np.arange(1, WHITENESS_LAGS + 1)
    power = np.sum(residual**2, axis=0)
    rho = np.array([np.sum(residual[k:] * residual[:-k], axis=0) / power for k in lags])
    q = float(n * (n + 2) * np.sum(rho**2 / (n - lags)[:, None]))
    p_value = float(chi2.sf(q, 3 * WHITENESS_LAGS))
    return Whiteness(tuple(float(r) for r in rho.mean(axis=1)), q, p_value,
                     float(np.abs(rho).max()))  # fmt: skip


def _warn_if_uneven(logs: Sequence[RunLog]) -> None:
    """Warn of rows further apart than `GAP_FACTOR` times a log's median interval: the fit
    holds each row's input until the next row, which is right for a controller that ran
    at those times and wrong across rows a logger dropped."""
    for index, log in enumerate(logs):
        steps = np.diff(log.t)
        if not len(steps):
            continue
        median = float(np.median(steps))
        wide = np.flatnonzero(steps > GAP_FACTOR * median)
        if len(wide):
            row = int(wide[0]) + 1
            warnings.warn(
                f"log {index + 1} ({log.source}): {len(wide)} row interval(s) over "
                f"{GAP_FACTOR:g}x its median {median:.4g} s, the first {steps[row - 1]:.4g} s "
                f"before row {row + 1} (t = {log.t[row]:.6g} s): the fit holds each row's input "
                "until the next; where the logger dropped rows that input is wrong, so split "
                "the log at the gaps (a file each side)",
                IdentificationWarning,
                3,
            )


def _warn_if_repeated(logs: Sequence[RunLog]) -> None:
    """Warn of a log given twice: its rows counted twice shrink every standard error by
    sqrt(2) with no new information."""
    for j, later in enumerate(logs):
        for i, earlier in enumerate(logs[:j]):
            if len(earlier) == len(later) and all(
                np.array_equal(getattr(earlier, name), getattr(later, name))
                for name in ("t", "inputs", "theta")
            ):
                warnings.warn(
                    f"logs {i + 1} ({earlier.source}) and {j + 1} ({later.source}) are the same "
                    "run: counted twice, they shrink every standard error by sqrt(2) without "
                    "telling anything new; give each run once",
                    IdentificationWarning,
                    3,
                )


def _warn_if_confounded(names: Sequence[str], correlations: np.ndarray) -> None:
    for i, j in zip(*(index.tolist() for index in np.triu_indices(len(names), 1)), strict=True):
        if abs(correlations[i, j]) > NEAR_CORRELATION:
            warnings.warn(
                f"{names[i]} and {names[j]} are correlated {correlations[i, j]:+.6f} on these "
                "logs: their estimates trade off against each other; hold one at its value, "
                "or excite the robot more",
                IdentificationWarning,
                3,
            )
