"""Time-optimal timing of a geometric path under the drive's limits (``maryland plan``).

Along a path p(s) (arc length s, `..sim.setup.paths.BlendedPath`) the platform moves
with p_dot = p' s_dot and p_ddot = p' s_ddot + p'' s_dot^2. Every motor's torque
demand is then, with x = s_dot^2 and u = s_ddot,

    tau_j = k_j(s) u + c_j(s) x + g_j(s) + f_j(w_j(s) s_dot),

k = ID(p, 0, p') - g, c = ID(p, p', p'') - g and g = ID(p, 0, 0) from the generated
inverse dynamics of the frictionless robot (the velocity products are quadratic in
p_dot), f the joints' friction (derive/CONVENTIONS.md section 4) at theta1_dot =
J p' s_dot, w = J p'. The constraints, each motor at each point of the path:

- the voltage ``a tau_j + K_b w_j s_dot`` within +-V (1 - margin): a = 1/K_m for the
  ideal motor (no back-EMF), R/K_t for the armature, whose voltage is the
  quasi-static one (`..loop.settings.Motor.static_voltage`): the inductance's time
  constant L/R (about a millisecond) is far below a motion's, so its L di/dt is left
  to the feedback's margin;
- the driver's torque limit (ideal motor) or current limit (armature: |tau_j| <=
  K_t I) on tau_j;
- the platform's speed |p_dot| <= v_max (x <= v_max^2) and acceleration
  |p_dot_dot|^2 = u^2 + |p''|^2 x^2 <= a_max^2.

Each is lo <= alpha u + beta(s, x) <= hi, affine in u, nonlinear in x through the
friction and the back-EMF (sqrt(x)): TOPP-RA's linear programs do not take them.
The method is TOPP-RA's reachability all the same (Pham and Pham 2018): on a grid s_0
.. s_N with u constant on each interval (x_{i+1} = x_i + 2 ds_i u_i), the controllable
sets K_i = [0, X_i] from the end backwards (X_i the largest x at s_i from which a u
within the constraints at s_i lands in K_{i+1}: a bisection, as the constraints are
nonlinear in x), then the greedy forward pass (the largest such u). It needs no
switching points, so the maximum velocity curve's tangent and singular points (a
k_j that crosses zero) are no special case, and it is exactly feasible at every grid
point. It assumes each K_i an interval from 0 (the velocity terms grow with x: true of
these constraints away from x = 0); the samples between grid points, where the
first-order grid can overshoot a limit by a fraction of a percent, are checked
afterwards through the full inverse dynamics and the grid's bounds tightened
(`Plan.guard`) until every sample keeps the limits.

The passes are CasADi functions (the constraints written once, in SX: the bounds
on u, the maximum velocity curve's bisection, a backward and a forward step),
mapped over chunks of the grid with ``mapaccum`` and compiled into the build cache
(`..model.compiled.compile_cached`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..errors import InputError, ParameterError
from ..loop.settings import Motor
from ..model.compiled import compile_cached
from ..model.params import Friction, Params
from ..model.robot import Robot
from ..sim.setup.paths import BlendedPath, TimedPath
from ..sim.setup.trajectory import Sequence as TrajectorySequence

#: What the planner's model may leave out (its samples' voltages keep everything).
IGNORABLE = ("back-emf", "friction")
#: Grid points of a plan unless told otherwise, and the fewest it takes.
DEFAULT_POINTS, MIN_POINTS = 1000, 10
#: The samples' rate unless told otherwise, Hz.
DEFAULT_SAMPLE_RATE = 1000.0
#: The speed no plan reaches, m/s: nothing limited a profile that gets there.
SPEED_CAP = 20.0
#: Bisection halvings (of [0, SPEED_CAP^2]: 400 / 2^26 = 6e-6 m^2/s^2), then one secant
#: step where the bound is the braking one (smooth in x).
HALVINGS = 26
#: The grid's step on an arc at most, rad of its turn; the halvings of the step towards
#: each rest.
ARC_STEP, REST_HALVINGS = 0.02, 14
#: The fraction of the voltage, driver and acceleration limits the grid leaves unused, so
#: that the full model's rounding-level excess between grid points (1e-7) costs no
#: tightening pass.
GRID_SLACK = 1e-6
#: Grid intervals per compiled call (the passes' chunks).
CHUNK = 128
#: How close to its bound a constraint counts as active (fraction of the bound).
ACTIVE_TOLERANCE = 1e-3
#: Fixed-point iterations of the backward step's braking boundary before a bisection.
BRAKING_ITERATIONS = 4
#: The backward step's narrow bisection: within this fraction of K_{i+1}'s edge, halved
#: this often (a relative 2e-2 / 2^18 = 8e-8).
NARROW, NARROW_HALVINGS = 1e-2, 18
#: Fixed-point iterations of the forward step's u on the interval's end bounds.
END_ITERATIONS = 1
#: Tightenings of the grid's bounds allowed before a plan is given up.
MAX_REFINEMENTS = 8

#: Per grid point: k, c, g, w (3 each, by motor), |p''| (1/m), and the fraction of the
#: voltage, driver and acceleration bounds its interval may use (1 unless tightened).
_COEFFICIENTS = 14
#: The drive's constants: friction (viscous, coulomb, breakaway, and the reciprocals of
#: the Stribeck and the smoothing velocities: 3 each), V per N m, K_b (V s/rad), the
#: voltage's and the torque's bounds, a_max, x_max.
_DRIVE = 21


@dataclass(frozen=True)
class PlanLimits:
    """The limits a plan keeps beside the motor's driver (`Motor.torque_limit`,
    `Motor.current_limit`).

    Parameters
    ----------
    voltage : float, V
        The supply: each motor within +-voltage (inf: none).
    speed, acceleration : float, m/s, m/s^2
        The platform's (inf: none).
    margin : float in [0, 1)
        The fraction of the voltage held back for the feedback (0: the time-optimal
        timing at the supply).
    """

    voltage: float = math.inf
    speed: float = math.inf
    acceleration: float = math.inf
    margin: float = 0.0

    def __post_init__(self) -> None:
        units = {"voltage": "V", "speed": "m/s", "acceleration": "m/s^2"}
        for name, unit in units.items():
            value = getattr(self, name)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and value > 0 and not math.isnan(value)):
                raise ParameterError(f"{name} limit = {value!r} {unit} must be > 0 (inf: none)")
        margin = self.margin
        if isinstance(margin, bool) or not (isinstance(margin, int | float) and 0 <= margin < 1):
            raise ParameterError(
                f"margin = {self.margin!r}: the fraction of the voltage held back is in [0, 1)"
            )

    @property
    def usable_voltage(self) -> float:
        """What the feedforward may use, V: the supply less the margin."""
        return self.voltage * (1 - self.margin)


# -- the constraints, once, in SX -------------------------------------------------


def _min(a: ca.SX, b: ca.SX | float) -> ca.SX:
    """min(a, b) as a selection: CasADi prints fmin as C99's fmin, a library call (its NaN
    rule keeps the compiler from an instruction), and the bisection takes dozens a step."""
    return ca.if_else(a <= b, a, b)


def _max(a: ca.SX, b: ca.SX | float) -> ca.SX:
    """max(a, b) as a selection (`_min`)."""
    return ca.if_else(a >= b, a, b)


def _friction(drive: ca.SX, j: int, w: ca.SX) -> ca.SX:
    """Joint j's friction torque at rate w (rad/s), N m: CONVENTIONS.md section 4."""
    viscous, coulomb, breakaway, per_stribeck, per_smoothing = (drive[3 * m + j]
                                                                for m in range(5))  # fmt: skip
    hump = (breakaway - coulomb) * ca.exp(-((w * per_stribeck) ** 2))
    decay = ca.exp(-2 * ca.fabs(w * per_smoothing))  # tanh through exp: a third of its cost
    sign = ca.sign(w) * (1 - decay) / (1 + decay)
    return viscous * w + sign * (coulomb + hump)


def _rows(coefficients: ca.SX, drive: ca.SX, x: ca.SX) -> list[tuple[ca.SX, ca.SX, ca.SX]]:
    """Each motor's voltage and torque rows at (s, x): (alpha, beta, bound) with
    -bound <= alpha u + beta <= bound; by motor: voltage_j, then torque_j."""
    volt_per_torque, back_emf, voltage_bound, torque_bound = (drive[15 + m] for m in range(4))
    voltage_bound, torque_bound = voltage_bound * coefficients[13], torque_bound * coefficients[13]
    speed = ca.sqrt(x)
    rows = []
    for j in range(3):
        k, c, g, w = (coefficients[3 * m + j] for m in range(4))
        rest = c * x + g + _friction(drive, j, w * speed)
        rows.append((volt_per_torque * k, volt_per_torque * rest + back_emf * w * speed,
                     voltage_bound))  # fmt: skip
        rows.append((k, rest, torque_bound))
    return rows


def _bounds(coefficients: ca.SX, drive: ca.SX, x: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(A, B, ok): the u within every constraint at (s, x) is [A, B]; ok 1 where there is
    one (and x within the speed limit and the acceleration's curvature bound)."""
    acceleration, x_max = drive[19] * coefficients[13], drive[20]
    curvature = coefficients[12]
    tangential = acceleration**2 - (curvature * x) ** 2
    reach = ca.sqrt(_max(tangential, 0))
    lower, upper, ok = -reach, reach, ca.logic_and(tangential >= 0, x <= x_max)
    for alpha, beta, bound in _rows(coefficients, drive, x):
        moving = alpha != 0
        per = 1 / ca.if_else(moving, alpha, 1)  # one division for the row's two bounds
        one, other = (-bound - beta) * per, (bound - beta) * per
        lower = ca.if_else(moving, _max(lower, _min(one, other)), lower)
        upper = ca.if_else(moving, _min(upper, _max(one, other)), upper)
        ok = ca.logic_and(ok, ca.logic_or(moving, ca.fabs(beta) <= bound))
    return lower, upper, ca.logic_and(ok, lower <= upper)


def _uses(coefficients: ca.SX, drive: ca.SX, x: ca.SX, u: ca.SX) -> list[ca.SX]:
    """Each constraint's use of its bound at (s, x, u) (1: at it): the voltage and driver
    rows by motor, the acceleration, the speed."""
    uses = [
        ca.fabs(alpha * u + beta) / bound for alpha, beta, bound in _rows(coefficients, drive, x)
    ]
    uses.append(ca.sqrt(u**2 + (coefficients[12] * x) ** 2) / (drive[19] * coefficients[13]))
    uses.append(x / drive[20])
    return uses


def _bisect(feasible: Any, top: ca.SX, boundary: Any = None, low: Any = 0,
            halvings: int = HALVINGS) -> ca.SX:  # fmt: skip
    """The largest x in [0, top] with feasible(x), assuming the feasible x an interval
    from 0 (top itself when feasible; -1 when 0 is not), by ``halvings`` of [low, top]
    (``low`` feasible). ``boundary(x)``, where given, is a smooth function whose zero
    bounds the interval where it does (<= 0 inside): a secant step between the last
    bracket's ends lands on it."""
    low, high = ca.SX(low), top
    for _ in range(halvings):
        middle = 0.5 * (low + high)
        good = feasible(middle)
        low, high = ca.if_else(good, middle, low), ca.if_else(good, high, middle)
    if boundary is not None:
        inside, outside = boundary(low), boundary(high)
        crosses = ca.logic_and(inside <= 0, outside > 0)
        secant = low - inside * (high - low) / ca.if_else(crosses, outside - inside, 1)
        low = ca.if_else(ca.logic_and(crosses, feasible(secant)), secant, low)
    return ca.if_else(feasible(top), top, ca.if_else(feasible(ca.SX(0)), low, -1))


def load_passes() -> None:
    """Build the passes' graphs and compile them (a machine's first use) or load them from
    the build cache: what a process's first plan spends before planning."""
    _passes()


@functools.cache
def _passes() -> dict[str, ca.Function]:
    """The compiled chunked passes (`CHUNK` grid points a call): the velocity limit
    curve; the backward step (K_i from K_{i+1}); the forward step (x_{i+1} and each
    constraint's use of its bound at (s_i, x_i, u_i): voltage and driver rows by motor,
    the acceleration, the speed)."""
    coefficients, drive = ca.SX.sym("coefficients", _COEFFICIENTS), ca.SX.sym("drive", _DRIVE)
    ends = ca.SX.sym("ends", _COEFFICIENTS)
    x, ds, cap, onward, end_cap = (ca.SX.sym(name)
                                   for name in ("x", "ds", "cap", "onward", "end_cap"))  # fmt: skip
    # K_{i+1}'s edge, within the interval's own end's velocity limit (where two pieces meet
    # or the interval is tightened, the next point's is not its end's)
    reach = _min(onward, end_cap)
    # braking onto that edge lands at reach: the end's bound there holds as well
    end_lower = _bounds(ends, drive, reach)[0]

    def ok(at: ca.SX) -> ca.SX:
        return _bounds(coefficients, drive, at)[2]

    limit_curve = _function("maryland_plan_mvc", [coefficients, drive, cap],
                              [_bisect(ok, cap)])  # fmt: skip

    def controllable(at: ca.SX) -> ca.SX:
        lower, upper, good = _bounds(coefficients, drive, at)
        lower = _max(lower, end_lower)
        # a landing on K_{i+1}'s edge to the secant's accuracy counts (the forward pass
        # then brakes at the bound, landing past the edge by as little)
        edge = reach + 1e-9 * (1 + reach)
        lands = ca.logic_and(at + 2 * ds * lower <= edge, at + 2 * ds * upper >= 0)
        return ca.logic_and(good, lands)

    def braking(at: ca.SX) -> ca.SX:
        return at + 2 * ds * _max(_bounds(coefficients, drive, at)[0], end_lower) - reach

    # The backward step, cheapest first (a Switch evaluates only the case taken):
    # 2, the braking boundary by fixed-point iteration from K_{i+1}'s edge (x + 2 ds A(x)
    # = reach: a contraction by 2 ds |A'|), where it lands on a feasible root; 1, where
    # the velocity limit curve binds near K_{i+1}'s edge (its neighbour's), a bisection of
    # [K_{i+1}, cap] within NARROW of it; 0, a bisection of [0, cap].
    step_inputs = [onward, coefficients, ends, ds, cap, end_cap, drive]
    guess = reach
    for _ in range(BRAKING_ITERATIONS):
        braked = _max(_bounds(coefficients, drive, guess)[0], end_lower)
        guess = _max(reach - 2 * ds * braked, 0)
    root = ca.fabs(braking(guess)) <= 1e-12 * (1 + reach)
    found = ca.logic_and(ca.logic_and(root, guess <= cap), controllable(guess))
    near_low, near_high = reach * (1 - NARROW), _min(reach * (1 + NARROW), cap)
    near = ca.logic_and(controllable(near_low), ca.logic_not(controllable(near_high)))
    case = ca.if_else(found, 2, ca.if_else(near, 1, 0))
    screen = _function("maryland_plan_screen", step_inputs, [guess, case])
    symbols = [ca.MX.sym(str(v), v.sparsity()) for v in step_inputs]
    wide = _function("maryland_plan_wide", [ca.SX.sym("x"), *step_inputs],
                     [_bisect(controllable, cap, braking)])  # fmt: skip
    narrow = _function("maryland_plan_narrow", [ca.SX.sym("x"), *step_inputs],
                       [_bisect(controllable, _min(reach * (1 + NARROW), cap), braking,
                                reach * (1 - NARROW), NARROW_HALVINGS)])  # fmt: skip
    taken = ca.MX.sym("x")
    take = ca.Function("maryland_plan_take", [taken, *symbols], [taken])
    point, chosen = screen(*symbols)
    choose = ca.Function.conditional("maryland_plan_choose", [wide, narrow], take)
    backward = ca.Function("maryland_plan_backward", symbols,
                           [choose(chosen, point, *symbols)])  # fmt: skip
    # the largest u within the start's bounds that lands in K_{i+1} and, speeding up, keeps
    # the end's bounds at the landing too (a fixed point: the landing moves with u by
    # 2 ds u only), so that the interval's end does not overshoot what its start keeps
    lower, upper, _ = _bounds(coefficients, drive, x)
    most = _min(upper, (reach - x) / (2 * ds))
    u = most
    for _ in range(END_ITERATIONS):
        u = _min(most, _bounds(ends, drive, x + 2 * ds * u)[1])
    u = _max(lower, _min(u, _bounds(ends, drive, x + 2 * ds * u)[1]))
    landed = _max(x + 2 * ds * u, 0)
    uses = ca.vertcat(*(_max(start, end) for start, end in zip(
        _uses(coefficients, drive, x, u), _uses(ends, drive, landed, u), strict=True
    )))  # fmt: skip
    forward = _function("maryland_plan_forward", [x, coefficients, ends, ds, onward, end_cap,
                                                  drive],
                        [landed, uses])  # fmt: skip
    built = {
        "mvc": limit_curve.map(CHUNK),
        "backward": backward.mapaccum("maryland_plan_backward_chunk", CHUNK),
        "forward": forward.mapaccum("maryland_plan_forward_chunk", CHUNK),
    }
    return {name: compile_cached(function) for name, function in built.items()}


def _function(name: str, inputs: list[ca.SX], outputs: list[ca.SX]) -> ca.Function:
    """An SX function with its outputs' common subexpressions shared (``ca.cse``): the
    bisection's candidates repeat each row's point-only terms (1 / alpha, ...)."""
    merged = ca.cse(ca.vertcat(*outputs))  # all together: the outputs share terms too
    return ca.Function(
        name, inputs, ca.vertsplit(merged, np.cumsum([0] + [o.numel() for o in outputs]).tolist())
    )


def _chunks(total: int) -> range:
    return range(0, total, CHUNK)


def _padded(columns: np.ndarray, start: int) -> np.ndarray:
    """Columns ``start`` .. ``start + CHUNK`` of ``columns`` (rows x n), the last repeated."""
    part = columns[:, start : start + CHUNK]
    if part.shape[1] < CHUNK:
        part = np.hstack([part, np.repeat(part[:, -1:], CHUNK - part.shape[1], axis=1)])
    return part


# -- the plan ---------------------------------------------------------------------


@dataclass(frozen=True)
class Plan:
    """A time-optimal timing of a path (see the module's docstring).

    Attributes
    ----------
    timed_path : TimedPath
        The path with its timing (a trajectory segment): its ``path``, grid ``s`` (N,) m,
        profile ``s_dot`` (N,) m/s and ``s_ddot`` (N - 1,) m/s^2 on each interval, which
        the plan's properties of those names give.
    limits : PlanLimits
    motor : Motor
    ignored : tuple of str
        What the planner's model left out (`IGNORABLE`).
    active : tuple of str, length N - 1
        The constraint that binds on each interval, at its start or its end (``voltage_2``,
        ``torque_1`` or ``current_1``, ``acceleration``, ``speed``; ``none`` where none is
        within `ACTIVE_TOLERANCE` of its bound: the interval where the profile switches
        from speeding up to braking between two grid points).
    guard : float
        The most any interval's voltage, driver and acceleration bounds were tightened (a
        fraction) so that the full model keeps the limits between grid points (0: none had
        to be).
    passes : int
        The backward and forward passes run: one, and one more for each tightening.
    samples : dict of str to ndarray
        At ``sample_rate``: ``t`` (s, (M,)), ``p``, ``p_dot``, ``p_ddot`` (m, m/s, m/s^2,
        (M, 3)), ``theta1_dot`` (rad/s), ``tau`` (N m), ``voltage`` (V; each motor's
        feedforward voltage by the full model: friction and back-EMF whatever the plan
        ignored), ``current`` (A; armature only), each (M, 3).
    sample_rate : float, Hz
    """

    timed_path: TimedPath
    limits: PlanLimits
    motor: Motor
    ignored: tuple[str, ...]
    active: tuple[str, ...]
    guard: float
    passes: int
    samples: dict[str, np.ndarray] = field(repr=False)
    sample_rate: float
    coefficients: np.ndarray = field(repr=False)  # (N, 14): `_COEFFICIENTS` at the grid
    drive: np.ndarray = field(repr=False)  # (21,): `_DRIVE`

    @functools.cached_property
    def s_dot_limit(self) -> np.ndarray:
        """The maximum velocity curve, (N,) m/s: the fastest the constraints (as the grid
        keeps them, tightenings included) allow at each grid point, to a bisection's
        6e-6 m^2/s^2 in s_dot^2 (computed when first asked: the plan needs only the
        controllable sets)."""
        return np.sqrt(_limit_curve(self.coefficients, self.drive))

    @property
    def path(self) -> BlendedPath:
        return self.timed_path.path

    @property
    def s(self) -> np.ndarray:
        return self.timed_path.s

    @property
    def s_dot(self) -> np.ndarray:
        return self.timed_path.s_dot

    @property
    def s_ddot(self) -> np.ndarray:
        return self.timed_path.s_ddot

    @property
    def duration(self) -> float:
        """s."""
        return self.timed_path.duration

    @property
    def trajectory(self) -> TrajectorySequence:
        """The planned motion as a trajectory `..sim.simulate.simulate` runs."""
        return TrajectorySequence([self.timed_path], name="plan")

    def peak(self, name: str) -> float:
        """The largest |value| of sample ``name`` over time and motors."""
        return float(np.abs(self.samples[name]).max())

    def record(self) -> dict[str, Any]:
        """plan.json's content."""
        a = self.motor.armature
        drive = {"K_m": self.motor.K_m} if a is None else a.values()
        return {
            "duration_s": self.duration,
            "path": {"waypoints": self.path.waypoints.tolist(),
                     "blend_radius_m": self.path.blend_radius, "length_m": self.path.length},
            "limits": {"voltage_V": self.limits.voltage, "margin": self.limits.margin,
                       "usable_voltage_V": self.limits.usable_voltage,
                       "torque_Nm": self.motor.torque_limit,
                       "current_A": self.motor.current_limit,
                       "speed_m_s": self.limits.speed,
                       "acceleration_m_s2": self.limits.acceleration},
            "drive": drive,
            "ignored": list(self.ignored),
            "guard": self.guard,
            "passes": self.passes,
            "peak_voltage_V": self.peak("voltage"),
            "grid": {"s": self.s.tolist(), "s_dot": self.s_dot.tolist(),
                     "s_dot_limit": self.s_dot_limit.tolist(),
                     "s_ddot": self.s_ddot.tolist(), "active": list(self.active),
                     "intervals": "s_ddot and active are on each interval, from its first point"},
            "samples": {"rate_Hz": self.sample_rate,
                        **{name: value.tolist() for name, value in self.samples.items()}},
        }  # fmt: skip


def check_points(points: int) -> None:
    """Refuse a grid of fewer than `MIN_POINTS` points."""
    if isinstance(points, bool) or not (isinstance(points, int) and points >= MIN_POINTS):
        raise ParameterError(
            f"points = {points!r}: a plan's grid needs a whole number >= {MIN_POINTS}"
        )


def _grid(path: BlendedPath, points: int) -> np.ndarray:
    """``points`` even points over the path, with its pieces' joins and its stops as grid
    points of their own (an even point within a quarter step of one gives way to it); on
    an arc at most `ARC_STEP` of its turn apart (the torque's curvature between grid
    points); towards each rest (the ends, the stops) halving steps `REST_HALVINGS` times
    (friction's smooth sign and Stribeck hump change within the slowest millimetre)."""
    check_points(points)
    even = np.linspace(0.0, path.length, points)
    step = even[1] - even[0]
    fixed = np.r_[path.breaks, path.stops]
    if fixed.size:
        near = np.abs(even[:, None] - fixed[None, :]).min(axis=1) < 0.25 * step
        even = even[~near | (even == 0) | (even == path.length)]
    extra = [fixed]
    for piece in path.pieces:
        if piece.radius > 0 and piece.radius * ARC_STEP < step:
            count = math.ceil(piece.length / (piece.radius * ARC_STEP))
            extra.append(piece.start + np.linspace(0.0, piece.length, count + 1)[1:-1])
    offsets = step * 0.5 ** np.arange(1, REST_HALVINGS + 1)
    for rest in np.r_[0.0, path.stops, path.length]:
        extra.append(np.r_[rest - offsets, rest + offsets])
    grid = np.unique(np.concatenate([even, *extra]))
    return grid[(grid >= 0.0) & (grid <= path.length)]


def _coefficients(robot: Robot, path: BlendedPath, s: np.ndarray) -> np.ndarray:
    """(N, 13): k, c, g, w by motor and |p''| at each grid point (module docstring)."""
    p, d1, d2 = path.evaluate(s)
    reach = robot.reachable(p)
    if not reach.all():
        k = int(np.argmin(reach))
        raise InputError(
            f"the path leaves the workspace at s = {s[k]:.6g} m, p = "
            f"({', '.join(f'{v:.6g}' for v in p[k])}) m: no pose of the robot reaches it"
        )
    rigid = Robot(robot.params.replace(friction=Friction()), robot.backend)
    zero = np.zeros_like(p)
    try:
        g = rigid.inverse_dynamics(p, zero, zero)[0]
        k = rigid.inverse_dynamics(p, zero, d1)[0] - g
        c = rigid.inverse_dynamics(p, d1, d2)[0] - g
        w = np.einsum("nij,nj->ni", robot.jacobian(p), d1)
    except InputError as exc:
        raise InputError(f"the path meets a singular configuration: {exc}") from None
    return np.column_stack([k, c, g, w, np.linalg.norm(d2, axis=1)])


def _grid_coefficients(robot: Robot, path: BlendedPath, s: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The grid's coefficients (N, 14: `_COEFFICIENTS`, none tightened) and its intervals'
    at their ends (N - 1, 14: the next point's, but a hair inside where two pieces meet)."""
    coefficients = np.column_stack([_coefficients(robot, path, s), np.ones(len(s))])
    ends = coefficients[1:].copy()
    joins = np.flatnonzero(np.isin(s[1:], np.r_[path.breaks, path.stops]))
    if joins.size:
        inside = s[1:][joins] - 1e-9 * np.diff(s)[joins]
        ends[joins, :13] = _coefficients(robot, path, inside)
    return coefficients, ends


def driver_torque(motor: Motor) -> float:
    """The torque the motor's driver allows, N m: the ideal motor's torque limit, or the
    armature's current limit times K_t (inf: none)."""
    if motor.armature is None:
        return motor.torque_limit
    return motor.armature.K_t * motor.current_limit


def applicable_ignores(params: Params, motor: Motor) -> tuple[str, ...]:
    """What of `IGNORABLE` this robot and drive have to leave out."""
    have = {"back-emf": motor.armature is not None, "friction": not params.friction.is_zero}
    return tuple(name for name in IGNORABLE if have[name])


def _drive(params: Params, motor: Motor, limits: PlanLimits, ignored: Sequence[str]) -> np.ndarray:
    """The drive's constants (`_DRIVE`), leaving out what is ``ignored``."""
    f = Friction() if "friction" in ignored else params.friction
    volt_per_torque = float(motor.static_voltage(np.ones(1), np.zeros(1))[0])
    back_emf = float(motor.static_voltage(np.zeros(1), np.ones(1))[0])
    if "back-emf" in ignored:
        back_emf = 0.0
    torque = driver_torque(motor)
    x_max = min(limits.speed, SPEED_CAP) ** 2
    return np.array([
        *f.viscous, *f.coulomb, *f.breakaway,
        *(1 / np.array(f.stribeck_velocity)), *(1 / np.array(f.smoothing_velocity)),
        volt_per_torque, back_emf, *(np.array([limits.usable_voltage, torque,
                                               limits.acceleration]) * (1 - GRID_SLACK)),
        x_max,
    ])  # fmt: skip


def _check_holding(motor: Motor, limits: PlanLimits, path: BlendedPath, s: np.ndarray,
                   gravity: np.ndarray) -> None:  # fmt: skip
    """Refuse a path where the motors cannot hold the platform still (against the bounds
    the grid keeps, `GRID_SLACK` in), naming the most any point of it needs."""
    needed = np.abs(motor.static_voltage(gravity, np.zeros_like(gravity)))
    checks = ((needed, limits.usable_voltage, "V", "V"),
              (np.abs(gravity), driver_torque(motor), "tau", "N m"))  # fmt: skip
    for values, bound, what, unit in checks:
        kept = bound * (1 - GRID_SLACK)
        if (values > kept).any():
            k, j = np.unravel_index(int(np.argmax(values)), values.shape)
            p = path.evaluate(s[k : k + 1])[0][0]
            held = " (the voltage limit less the margin)" if what == "V" else ""
            raise ParameterError(
                f"the motors cannot hold the platform on the path: at s = {s[k]:.6g} m, p = "
                f"({', '.join(f'{v:.4g}' for v in p)}) m, motor {j + 1} needs {what} = "
                f"{values[k, j]:.5g} {unit} > {kept:.5g} {unit}{held}"
            )


def _profile(coefficients: np.ndarray, ends: np.ndarray, drive: np.ndarray, s: np.ndarray,
             stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(x (N,), uses (N - 1, 8)): the reachability passes over the grid (the
    module's docstring), and each constraint's use of its bound on each interval;
    ``ends`` (N - 1, 14) are the intervals' coefficients at their ends (their own
    piece's where two meet)."""
    passes = _passes()
    n = len(s)
    ds = np.diff(s)
    columns = coefficients.T  # (14, N)
    drive_columns = np.repeat(drive[:, None], CHUNK, axis=1)
    top = np.full(n, drive[20])
    rests = [0, n - 1, *np.searchsorted(s, stops)]
    top[rests] = 0.0  # rest at both ends and at each stop
    # backward: K_i = [0, reach_i] from K_{i+1}, over the intervals N-2 .. 0 in chunks
    reach = np.empty(n)
    reach[n - 1] = 0.0
    closing = ends.copy()
    closing[:, 13] = coefficients[:-1, 13]  # an interval's tightening, at both its ends
    end_cap = _end_caps(coefficients, closing, drive)
    order = np.arange(n - 2, -1, -1)
    rows = np.vstack([columns[:, order], closing.T[:, order], ds[order][None, :],
                      top[order][None, :], end_cap[order][None, :]])  # fmt: skip
    last = 0.0
    k = _COEFFICIENTS
    for start in _chunks(n - 1):
        part = _padded(rows, start)
        out = np.asarray(passes["backward"](
            last, part[:k], part[k : 2 * k], part[-3:-2], part[-2:-1], part[-1:], drive_columns
        )).ravel()  # fmt: skip
        count = min(CHUNK, n - 1 - start)
        reach[order[start : start + count]] = out[:count]
        last = float(out[count - 1])
    if (reach < 0).any():
        k = int(np.flatnonzero(reach < 0).max())
        raise ParameterError(
            f"no motion within the limits passes s = {s[k]:.6g} m of the path: the platform "
            "cannot be kept on it there"
        )
    # forward: the largest u landing in K_{i+1}
    x = np.empty(n)
    uses = np.empty((n - 1, 8))
    x[0] = 0.0
    rows = np.vstack([columns[:, :-1], closing.T, ds[None, :], reach[1:][None, :],
                      end_cap[None, :]])  # fmt: skip
    for start in _chunks(n - 1):
        part = _padded(rows, start)
        landed, used = passes["forward"](
            x[start], part[:k], part[k : 2 * k], part[-3:-2], part[-2:-1], part[-1:],
            drive_columns,
        )  # fmt: skip
        count = min(CHUNK, n - 1 - start)
        x[start + 1 : start + 1 + count] = np.asarray(landed).ravel()[:count]
        uses[start : start + count] = np.asarray(used).T[:count]
    x[rests] = 0.0  # where the braking landed past its edge by the secant's accuracy
    return x, uses


def _end_caps(coefficients: np.ndarray, closing: np.ndarray, drive: np.ndarray) -> np.ndarray:
    """Each interval's velocity limit at its end, x (N - 1,): the maximum velocity curve of
    ``closing`` where it is not the next point's (where two pieces meet, or the interval
    is tightened); elsewhere no cap (the next point's K keeps its own)."""
    caps = np.full(len(closing), np.inf)
    own = np.flatnonzero((closing != coefficients[1:]).any(axis=1))
    if own.size:
        caps[own] = _limit_curve(closing[own], drive)
    return caps


def _limit_curve(coefficients: np.ndarray, drive: np.ndarray) -> np.ndarray:
    """The maximum velocity curve, x = s_dot^2, at points of ``coefficients`` (n, 14)."""
    passes, n = _passes(), len(coefficients)
    columns = coefficients.T
    drive_columns = np.repeat(drive[:, None], CHUNK, axis=1)
    cap = np.full((1, n), drive[20])
    x = np.empty(n)
    for start in _chunks(n):
        out = passes["mvc"](_padded(columns, start), drive_columns, _padded(cap, start))
        x[start : start + CHUNK] = np.asarray(out).ravel()[: min(CHUNK, n - start)]
    return np.maximum(x, 0.0)


def _active(uses: np.ndarray, armature: bool) -> tuple[str, ...]:
    """The binding constraint on each interval (`Plan.active`) from the rows' ``uses``."""
    names = [f"{kind}_{j + 1}" for j in range(3)
             for kind in ("voltage", "current" if armature else "torque")]  # fmt: skip
    names += ["acceleration", "speed"]
    uses = np.nan_to_num(uses, nan=0.0)
    best = uses.argmax(axis=1)
    return tuple(names[b] if uses[k, b] >= 1 - ACTIVE_TOLERANCE else "none"
                 for k, b in enumerate(best))  # fmt: skip


def _full_model(robot: Robot, motor: Motor, p: np.ndarray, p_dot: np.ndarray,
                p_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """tau (N m), theta1_dot (rad/s) and the static voltage (V) of a motion, each (n, 3):
    the generated inverse dynamics with friction, J p_dot, `Motor.static_voltage`."""
    tau = robot.inverse_dynamics(p, p_dot, p_ddot)[0]
    theta1_dot = np.einsum("nij,nj->ni", robot.jacobian(p), p_dot)
    return tau, theta1_dot, motor.static_voltage(tau, theta1_dot)


def _samples(robot: Robot, motor: Motor, timed: TimedPath, rate: float) -> dict[str, np.ndarray]:
    """The motion at ``rate`` and each motor's feedforward by the full model."""
    count = math.floor(timed.duration * rate + 1e-9) + 1
    t = np.arange(count) / rate
    if t[-1] < timed.duration:
        t = np.r_[t, timed.duration]
    p, p_dot, p_ddot = timed.evaluate(t)
    tau, theta1_dot, voltage = _full_model(robot, motor, p, p_dot, p_ddot)
    samples = {"t": t, "p": p, "p_dot": p_dot, "p_ddot": p_ddot, "theta1_dot": theta1_dot,
               "tau": tau, "voltage": voltage}  # fmt: skip
    if motor.armature is not None:
        samples["current"] = tau / motor.armature.K_t
    return samples


def _use(tau: np.ndarray, voltage: np.ndarray, p_ddot: np.ndarray, motor: Motor,
         limits: PlanLimits) -> np.ndarray:  # fmt: skip
    """Each row's largest use of the voltage (less the margin), the driver's limit and the
    platform's acceleration limit: 1 at a limit. ``tau``, ``voltage``, ``p_ddot`` (n, 3)."""
    driver = driver_torque(motor)
    use = np.maximum(np.abs(voltage) / limits.usable_voltage, np.abs(tau) / driver).max(axis=1)
    return np.maximum(use, np.linalg.norm(p_ddot, axis=1) / limits.acceleration)


def _interval_use(robot: Robot, motor: Motor, limits: PlanLimits, timed: TimedPath,
                  samples: dict[str, np.ndarray]) -> np.ndarray:  # fmt: skip
    """Each interval's largest use of the limits by the full model, (N - 1,): at its two
    ends (the end by its own s_ddot: the grid holds only the start) and at the samples
    within it."""
    s, v, a = timed.s, timed.s_dot, timed.s_ddot
    use = np.zeros(len(a))
    # the end a hair inside: the interval's own piece where two meet
    for at, speed in ((s[:-1], v[:-1]), (s[1:] - 1e-9 * np.diff(s), v[1:])):
        p, d1, d2 = timed.path.evaluate(at)
        p_dot, p_ddot = d1 * speed[:, None], d1 * a[:, None] + d2 * (speed**2)[:, None]
        tau, _, voltage = _full_model(robot, motor, p, p_dot, p_ddot)
        use = np.maximum(use, _use(tau, voltage, p_ddot, motor, limits))
    at = np.clip(np.searchsorted(timed.times, samples["t"], side="right") - 1, 0, len(use) - 1)
    sampled = _use(samples["tau"], samples["voltage"], samples["p_ddot"], motor, limits)
    np.maximum.at(use, at, sampled)
    return use


def plan(
    robot: Robot,
    path: BlendedPath,
    limits: PlanLimits,
    motor: Motor | None = None,
    points: int = DEFAULT_POINTS,
    sample_rate: float = DEFAULT_SAMPLE_RATE,
    ignore: Sequence[str] = (),
) -> Plan:
    """The time-optimal timing of ``path`` within ``limits`` and ``motor``'s (module
    docstring), rest to rest.

    Parameters
    ----------
    robot : Robot
        With masses; its friction counts unless ignored.
    path : BlendedPath
    limits : PlanLimits
    motor : Motor, optional
        The drive (default the paper's ideal motor): K_m or the armature, and the
        driver's torque or current limit.
    points : int
        Grid points (the pieces' joins and the stops are added).
    sample_rate : float, Hz
        Of `Plan.samples` (the controller's rate).
    ignore : sequence of {"back-emf", "friction"}
        What the planner's model leaves out (to see what it costs: the samples'
        voltages keep it).

    Raises
    ------
    ParameterError
        Nothing limits the motion, the motors cannot hold the platform on the path, a
        bad setting.
    InputError
        The path leaves the workspace or meets a singular configuration.
    """
    motor = motor or Motor()
    bad = [name for name in ignore if name not in IGNORABLE]
    if bad:
        raise ParameterError(f"ignore {bad[0]!r}: valid: {', '.join(IGNORABLE)}")
    for name in ignore:
        if name not in applicable_ignores(robot.params, motor):
            raise ParameterError(
                "ignore back-emf: the ideal motor tau = K_m V has no back-EMF; give it an "
                "armature (R L KT KB)" if name == "back-emf" else
                "ignore friction: the robot has no joint friction to leave out"
            )  # fmt: skip
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ParameterError(f"sample_rate = {sample_rate!r} Hz must be > 0 and finite")
    robot._require_dynamics()
    if SPEED_CAP < limits.speed < math.inf:
        raise ParameterError(
            f"speed limit = {limits.speed!r} m/s: the planner's speeds stop at {SPEED_CAP:g} "
            "m/s (give at most that, or leave it out)"
        )
    bounds = (limits.voltage, driver_torque(motor), limits.speed, limits.acceleration)
    if all(math.isinf(bound) for bound in bounds):
        raise ParameterError(
            "nothing limits the motion's speed: give a voltage limit, a driver limit "
            "(torque or current), or the platform's speed or acceleration limit"
        )
    s = _grid(path, points)
    coefficients, ends = _grid_coefficients(robot, path, s)
    _check_holding(motor, limits, path, s, coefficients[:, 6:9])
    ignored = tuple(name for name in IGNORABLE if name in ignore)
    drive = _drive(robot.params, motor, limits, ignored)
    for refinement in range(MAX_REFINEMENTS):
        x, uses = _profile(coefficients, ends, drive, s, path.stops)
        if (x >= SPEED_CAP**2 * (1 - 1e-9)).any():
            raise ParameterError(
                f"nothing limits the motion's speed below {SPEED_CAP:g} m/s: give a voltage, "
                "driver or speed limit"
            )
        if ((x[1:] == 0) & (x[:-1] == 0)).any():
            k = int(np.argmax((x[1:] == 0) & (x[:-1] == 0)))
            raise ParameterError(
                f"the limits hold the platform at rest from s = {s[k]:.6g} m of the path: it "
                "cannot move on (at a limit there: raise it, or lower the margin)"
            )
        timed = TimedPath(path, s, np.sqrt(x))
        samples = _samples(robot, motor, timed, sample_rate)
        if ignored:  # its limits are the planner's model's: the samples show what it missed
            break
        use = _interval_use(robot, motor, limits, timed, samples)
        over = use > 1 + 1e-9
        if not over.any():
            break
        # the overshoot and a little, more each time (an interval whose end its start's
        # bound moves only in part)
        coefficients[:-1][over, 13] *= (1 - 1e-6) / use[over] ** (1 + refinement)
    else:
        raise ParameterError(
            f"the plan exceeds a limit by {use.max() - 1:.2%} between its grid points after "
            f"{MAX_REFINEMENTS} tightenings: give more points"
        )
    active = _active(uses, motor.armature is not None)
    guard = float(1 - coefficients[:, 13].min())
    return Plan(timed, limits, motor, ignored, active, guard, refinement + 1, samples,
                sample_rate, coefficients, drive)  # fmt: skip


# -- the Adept cycle --------------------------------------------------------------

#: The Adept cycle, m: up, across, down and back (the industry's pick-and-place figure).
ADEPT_UP, ADEPT_ACROSS = 0.025, 0.305
#: Its corners' blend radius as a fraction of the (scaled) rise.
ADEPT_BLEND = 0.5
#: How far every point of the scaled cycle stays inside the workspace, m
#: (`.workspace.usable`).
ADEPT_MARGIN = 0.01


@dataclass(frozen=True)
class Cycle:
    """The Adept cycle scaled into a robot's workspace.

    Attributes
    ----------
    path : BlendedPath
        Up ``ADEPT_UP`` against gravity, ``ADEPT_ACROSS`` along x, down, and back the
        same way (a stop at the far end), each scaled by ``scale``; corners rounded.
    scale : float
        Of the cycle's lengths (1: the standard's 25 mm and 305 mm).
    """

    path: BlendedPath
    scale: float


def _cycle_path(centre: np.ndarray, up: np.ndarray, scale: float) -> BlendedPath:
    half = 0.5 * ADEPT_ACROSS * scale * np.array([1.0, 0.0, 0.0])
    rise = ADEPT_UP * scale * up
    pick, place = centre - half, centre + half
    points = [pick, pick + rise, place + rise, place, place + rise, pick + rise, pick]
    return BlendedPath(np.array(points), ADEPT_BLEND * ADEPT_UP * scale)


def adept_cycle(robot: Robot, heights: int = 21, halvings: int = 16) -> Cycle:
    """The largest Adept cycle (scale at most 1) whose every point is usable (reachable
    `ADEPT_MARGIN` away, J well conditioned: `.workspace.usable`), centred on the z axis
    at the best of ``heights`` heights over the workspace's box.

    Raises
    ------
    ParameterError
        No scaled cycle fits (the robot's workspace is too small or thin).
    """
    from .workspace import default_bounds, usable

    gravity = np.asarray(robot.params.gravity, dtype=float)
    up = (
        -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.array([0, 0, 1.0])
    )
    low, high = default_bounds(robot)[2]

    def fits(centre: np.ndarray, scale: float) -> bool:
        path = _cycle_path(centre, up, scale)
        points = path.evaluate(np.linspace(0.0, path.length, 200))[0]
        return bool(usable(robot, points, ADEPT_MARGIN).all())

    best: Cycle | None = None
    for z in np.linspace(low, high, heights):
        centre = np.array([0.0, 0.0, z])
        if not fits(centre, 1e-3):
            continue
        if fits(centre, 1.0):
            return Cycle(_cycle_path(centre, up, 1.0), 1.0)
        small, large = 1e-3, 1.0
        for _ in range(halvings):
            middle = 0.5 * (small + large)
            small, large = (middle, large) if fits(centre, middle) else (small, middle)
        if best is None or small > best.scale:
            best = Cycle(_cycle_path(centre, up, small), small)
    if best is None:
        raise ParameterError(
            f"no Adept cycle fits {robot.params.name}'s workspace {ADEPT_MARGIN:g} m from its "
            "edge, however small"
        )
    return best


# -- the closed-loop check --------------------------------------------------------


@dataclass(frozen=True)
class PlanCheck:
    """The planned motion run in the closed loop (``maryland plan --check``).

    Attributes
    ----------
    max_position_error_m, rms_position_error_m : float
        |p_ref - p| over the run, its largest and its RMS.
    peak_voltage_V : float
        The largest |voltage| the controller applied (feedforward and feedback).
    saturated_fraction : float
        Of the run's steps with a motor at the supply's or the driver's limit.
    """

    max_position_error_m: float
    rms_position_error_m: float
    peak_voltage_V: float
    saturated_fraction: float

    def record(self) -> dict[str, float]:
        """plan.json's ``check``."""
        return dict(vars(self))


def check_plan(plan: Plan, spec: Any) -> PlanCheck:
    """Run ``plan``'s motion with the run ``spec`` (a `..sim.run_spec.RunSpec`: its robot,
    controller and motor; its trajectory replaced by the plan's) and measure how it
    tracks."""
    from ..sim.simulate import simulate

    run = dataclasses.replace(spec, trajectory=plan.trajectory).resolve()
    result = simulate(run.robot, run.settings)
    error = np.linalg.norm(result.position_error, axis=1)
    voltage = np.abs(result.voltage)
    limit = run.settings.controller.voltage_limit
    at_limit = (voltage >= limit * (1 - 1e-9)) | (
        np.abs(result.tau) >= driver_torque(run.settings.motor) * (1 - 1e-9)
    )
    return PlanCheck(
        float(error.max()), float(np.sqrt(np.mean(error**2))), float(voltage.max()),
        float(np.mean(at_limit.any(axis=1))),
    )  # fmt: skip
