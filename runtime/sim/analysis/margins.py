"""Stability margins of the closed loop, loop by loop, at a pose and along a trajectory.

At a pose the loop is linearised with the platform held still by the holding torque
(the frozen pose of the divergence diagnosis, `.linearisation`), the motor (K_m, or
the armature) in the plant: X_dot = A X + B V with the controller's voltages V = K X
(continuous: the paper's PID, the derivative on the measured rate), or X_(k+1) = A X_k
+ B V_k (discrete: the sampled loop, with its zero-order hold, rate, delay line and
derivative filter). Loop i is broken at joint i's voltage input, the other two
closed:

    L_i(s) = -K_i (s I - A - B S_i K)^-1 B_i

with K_i the i-th row of K, B_i the i-th column of B and S_i the identity without its
i-th entry; the discrete loop at z = exp(j w T) for w up to the Nyquist frequency
pi / T. From L_i along the imaginary axis (or the unit circle):

- the balanced (skew 0) disk margin alpha = 1 / max_w |S - 1/2|, S = 1 / (1 + L_i), 0
  if the loop as it is is unstable; it guarantees the gains [(1 - alpha/2) / (1 +
  alpha/2), (1 + alpha/2) / (1 - alpha/2)] and the phases +-2 atan(alpha/2) at once;
- the classical gain margins, -1 / L_i at every phase crossover (L_i real and
  negative): above 1 where raising the gain destabilises the loop, below 1 where
  lowering it does (a raised link's gravity makes this plant open-loop unstable);
- the phase margin, the least of arg(-L_i) over the gain crossovers (|L_i| = 1), and
  its crossover frequency;
- the delay margin, the least over the crossovers of the phase margin (taken in [0,
  2 pi)) over the crossover frequency: the extra delay in this loop alone that brings
  the loop to the edge, s (for the sampled loop exact at whole periods, which are pure
  phase there; in between, an estimate).

The common delay margin is the least delay that, in all three loops at once (what a
controller's ``delay_samples`` adds), brings the loop to the edge: the eigenvalues of
L(j w) broken at all three inputs, where one has modulus 1.

And the simultaneous disk margin (every loop's gain and phase changed at once, each
its own): 1 / mu(S - I/2) with S = (I + L)^-1 of the loop broken at all three inputs
and mu over diagonal complex perturbations, bounded above by D-scaling (the largest
singular value of D (S - I/2) D^-1 for a positive diagonal D per frequency, balanced,
then minimised at the largest), on the grid and on a finer one around its peak: a lower
bound of the true margin up to the grid's resolution of the peak (for three scalar
blocks the D-scaled bound is mu itself), exact where the loops do not interact, and
never above a single loop's.

Crossings are found on a dense logarithmic grid of frequencies and refined by Brent's
method, the disk margin's peak by a bounded search around the grid's largest value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError
from ...model.robot import Robot
from ..setup.settings import RunSettings
from .linearisation import continuous_loop, sampled_loop

#: The continuous loop's frequency grid, rad/s: log-spaced, far past the motor's own
#: and the armature's electrical pole (R / L ~ 1e3 1/s).
CONTINUOUS_BAND = (1e-3, 1e6)
#: Points of the grids (the continuous band; the discrete one from its lowest frequency
#: to Nyquist).
GRID_POINTS = 4000
#: The discrete grid starts here, in units of the Nyquist frequency.
DISCRETE_LOWEST = 1e-6
#: A gain margin above this is none to speak of (L = 0 but for round-off).
LARGEST_GAIN_MARGIN = 1e9
#: The sampled loop's phase crossings are searched up to this short of Nyquist, as a
#: fraction of it (`loop_margins`): Im L at z = -1 is 0 but for round-off, of either sign.
NYQUIST_GAP = 1e-6
#: Points of the finer grid around the simultaneous margin's peak, and how many of the mu
#: bound's largest values on a grid are minimised over D.
MU_FINE, MU_REFINED = 41, 8
#: Poses along a trajectory the margins are taken at unless told otherwise.
DEFAULT_POINTS = 20


@dataclass(frozen=True)
class LoopMargins:
    """The margins of one loop (the others closed): see the module's docstring.

    Without a gain crossover (the loop's gain never 1) ``phase_margin_deg`` and
    ``delay_margin_s`` are inf (no phase lag or delay destabilises it) and
    ``crossover_rad_s`` NaN; ``disk_gain_range``'s upper end is inf for alpha >= 2.
    """

    disk_margin: float
    disk_gain_range: tuple[float, float]
    disk_phase_margin_deg: float
    gain_margins: tuple[float, ...]
    phase_margin_deg: float
    crossover_rad_s: float
    delay_margin_s: float

    def record(self) -> dict[str, object]:
        """The margins as margins.json writes them (`Margins.record`)."""
        return {
            "disk_margin": self.disk_margin,
            "disk_gain_range": list(self.disk_gain_range),
            "disk_phase_margin_deg": self.disk_phase_margin_deg,
            "gain_margins": list(self.gain_margins),
            "phase_margin_deg": self.phase_margin_deg,
            "crossover_rad_s": self.crossover_rad_s,
            "delay_margin_s": self.delay_margin_s,
        }


@dataclass(frozen=True)
class PoseMargins:
    """The margins at one pose: ``t`` (s) on the trajectory (0 for a lone pose), ``p``
    (m), whether the loop is stable there as it is (if not, the disk and delay margins are
    0, and the gain and phase margins say how far a change would go to restore it), the
    three loops, the simultaneous disk margin and the common delay margin (a delay in
    every loop at once, `common_delay_margin`)."""

    t: float
    p: tuple[float, float, float]
    stable: bool
    loops: tuple[LoopMargins, ...]
    simultaneous_disk_margin: float
    common_delay_margin_s: float

    def record(self) -> dict[str, object]:
        return {
            "t": self.t,
            "p": list(self.p),
            "stable": self.stable,
            "loops": [loop.record() for loop in self.loops],
            "simultaneous_disk_margin": self.simultaneous_disk_margin,
            "common_delay_margin_s": self.common_delay_margin_s,
        }


@dataclass(frozen=True)
class Margins:
    """The margins at each pose, in time order."""

    poses: tuple[PoseMargins, ...]

    def minimum(self) -> dict[str, object]:
        """The loop with the least disk margin over every pose: its margins, ``t``, ``p``
        and ``loop`` (1, 2, 3)."""
        pose, loop = min(
            ((pose, k) for pose in self.poses for k in range(len(pose.loops))),
            key=lambda pair: pair[0].loops[pair[1]].disk_margin,
        )
        return {**pose.loops[loop].record(), "t": pose.t, "p": list(pose.p), "loop": loop + 1}

    def record(self) -> dict[str, object]:
        """margins.json: ``{"poses": [...], "minimum": {...}}``."""
        return {"poses": [pose.record() for pose in self.poses], "minimum": self.minimum()}


class _Loop:
    """One pose's linear loop: X' = A X + B V, V = K X, in continuous time (``period``
    None) or sampled at ``period`` (s)."""

    def __init__(self, A: np.ndarray, B: np.ndarray, K: np.ndarray, period: float | None):
        self.A, self.B, self.K, self.period = A, B, K, period
        self._resolvents: dict[int | None, _Resolvent] = {}
        closed = np.linalg.eigvals(A + B @ K)
        self.stable = bool(
            (np.abs(closed) < 1.0).all() if period is not None else (closed.real < 0.0).all()
        )

    def grid(self) -> np.ndarray:
        """The frequencies (rad/s) the margins are searched on."""
        if self.period is None:
            low, high = CONTINUOUS_BAND
        else:
            high = math.pi / self.period
            low = DISCRETE_LOWEST * high
        return np.geomspace(low, high, GRID_POINTS)

    def _points(self, w: np.ndarray) -> np.ndarray:
        """s = j w, or z = exp(j w T)."""
        return 1j * w if self.period is None else np.exp(1j * w * self.period)

    def broken(self, loop: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, b, k) of the loop broken at input ``loop``, the others closed."""
        others = np.eye(3)
        others[loop, loop] = 0.0
        return self.A + self.B @ others @ self.K, self.B[:, loop], self.K[loop]

    def _resolvent(self, loop: int | None) -> _Resolvent:
        """L broken at input ``loop`` (the others closed), or at every input (None)."""
        if loop not in self._resolvents:
            if loop is None:
                self._resolvents[loop] = _Resolvent(self.A, -self.K, self.B)
            else:
                A, b, k = self.broken(loop)
                self._resolvents[loop] = _Resolvent(A, -k[None, :], b[:, None])
        return self._resolvents[loop]

    def response(self, loop: int, w: np.ndarray) -> np.ndarray:
        """L_loop at frequencies ``w`` (rad/s), complex, shape of ``w``."""
        w = np.asarray(w, dtype=float)
        return self._resolvent(loop)(self._points(w.ravel()))[:, 0, 0].reshape(w.shape)

    def all_broken(self, w: np.ndarray) -> np.ndarray:
        """L broken at every input, -K (s I - A)^-1 B, shape (len(w), 3, 3)."""
        return self._resolvent(None)(self._points(np.asarray(w, dtype=float)))

    def return_difference(self, w: np.ndarray) -> np.ndarray:
        """S - I/2 with S = (I + L)^-1, L broken at every input, shape (len(w), 3, 3)."""
        return np.linalg.inv(np.eye(3) + self.all_broken(w)) - 0.5 * np.eye(3)


#: Above this condition number of A's eigenvectors the resolvent is solved point by point.
EIGENVECTOR_CONDITION_LIMIT = 1e8


class _Resolvent:
    """s -> left (s I - A)^-1 right at each point of s (m,): shape (m, rows of left, columns
    of right).

    Through A = V diag(lambda) V^-1, as left V diag(1 / (s - lambda)) V^-1 right: a product
    per point instead of a solve (a thirtieth of the time on the 18-state sampled loop's
    grid); where V is too ill-conditioned for that to hold to ~1e-8 (a nearly defective A)
    by a solve per point. One route for every point, so that a root finder between two
    grid points sees the function the grid saw.
    """

    def __init__(self, A: np.ndarray, left: np.ndarray, right: np.ndarray):
        self.A, self.left, self.right = A, left, right
        values, vectors = np.linalg.eig(A)
        self.modal = np.linalg.cond(vectors) < EIGENVECTOR_CONDITION_LIMIT
        if self.modal:
            self.values = values
            self.outer, self.inner = left @ vectors, np.linalg.solve(vectors, right)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        if self.modal:
            return np.einsum("in,mn,nj->mij", self.outer, 1.0 / (s[:, None] - self.values),
                             self.inner)  # fmt: skip
        eye = np.eye(self.A.shape[0])
        return self.left @ np.linalg.solve(s[:, None, None] * eye - self.A, self.right)


def common_delay_margin(loop: _Loop) -> float:
    """The least delay (s) that, added to all three loops at once (as the controller's
    ``delay_samples`` adds it), brings the loop to the edge: where an eigenvalue lambda
    of L(j w) (all loops broken) has |lambda| = 1, (arg(-lambda) mod 2 pi) / w; inf if
    none does, 0 for an unstable loop."""
    from scipy.optimize import brentq

    if not loop.stable:
        return 0.0
    grid = loop.grid()

    def sizes(w: np.ndarray) -> np.ndarray:  # sorted |lambda|: continuous in w
        return np.sort(np.abs(np.linalg.eigvals(loop.all_broken(w))), axis=1)

    table = sizes(grid) - 1.0
    least = math.inf
    for k, j in zip(*np.nonzero(np.sign(table[:-1]) != np.sign(table[1:])), strict=True):
        w = brentq(lambda f, j=j: sizes(np.array([f]))[0, j] - 1.0, grid[k], grid[k + 1],
                   xtol=1e-12 * grid[k])  # fmt: skip
        values = np.linalg.eigvals(loop.all_broken(np.array([w]))[0])
        value = values[np.argmin(np.abs(np.abs(values) - 1.0))]
        least = min(least, float(np.angle(-value)) % (2 * math.pi) / w)
    return least


def loop_margins(loop: _Loop, index: int) -> LoopMargins:
    """The margins of loop ``index`` of ``loop`` (see the module's docstring)."""
    from scipy.optimize import brentq, minimize_scalar

    grid = loop.grid()
    L = loop.response(index, grid)

    def at(w: float) -> complex:
        return complex(loop.response(index, np.array([w]))[0])

    # The phase crossovers (Im L = 0, Re L < 0). The sampled loop's L is real at z = -1
    # (Nyquist, the grid's last point), so Im L there is round-off of either sign: searched
    # up to that point, a crossover at Nyquist would be found or not as the round-off fell,
    # and then counted again by the z = -1 rule below. The search ends `NYQUIST_GAP` short
    # of Nyquist instead, where Im L (~1e-5 of |L| in these loops, round-off ~1e-14 of it) has
    # its true sign, so that a crossing inside the last interval is still found; z = -1
    # itself is the rule's alone. (The continuous loop's grid has no such end.)
    search, values = grid, L
    if loop.period is not None:
        search = np.append(grid[:-1], grid[-1] * (1.0 - NYQUIST_GAP))
        values = np.append(L[:-1], at(search[-1]))
    gain_margins = []
    for k in np.flatnonzero(np.sign(values.imag[:-1]) != np.sign(values.imag[1:])):
        if values.real[k] >= 0.0 and values.real[k + 1] >= 0.0:
            continue
        w = brentq(lambda f: at(f).imag, search[k], search[k + 1], xtol=1e-12 * search[k])
        if -at(w).real * LARGEST_GAIN_MARGIN > 1.0:  # not round-off about L = 0
            gain_margins.append(-1.0 / at(w).real)
    # Nyquist: z = -1, where L is real; unless it is round-off about a zero there
    if loop.period is not None and -L.real[-1] * LARGEST_GAIN_MARGIN > 1.0:
        gain_margins.append(float(-1.0 / L.real[-1]))
    crossings = []
    level = np.log(np.abs(L))
    for k in np.flatnonzero(np.sign(level[:-1]) != np.sign(level[1:])):
        w = brentq(lambda f: math.log(abs(at(f))), grid[k], grid[k + 1], xtol=1e-12 * grid[k])
        phase = math.degrees(np.angle(-at(w)))
        crossings.append((phase, w, math.radians(phase) % (2 * math.pi) / w))
    phase_margin, crossover, delay_margin = math.inf, math.nan, math.inf
    if crossings:
        phase_margin, crossover, _ = min(crossings)
        delay_margin = min(c[2] for c in crossings)

    distance = np.abs(1.0 / (1.0 + L) - 0.5)
    top = int(np.argmax(distance))
    low, high = grid[max(top - 1, 0)], grid[min(top + 1, len(grid) - 1)]
    peak = minimize_scalar(
        lambda u: -abs(1.0 / (1.0 + at(math.exp(u))) - 0.5),
        bounds=(math.log(low), math.log(high)), method="bounded", options={"xatol": 1e-10},
    )  # fmt: skip
    largest = max(float(distance[top]), -float(peak.fun), 0.5)  # 1/2 at w -> 0 and infinity
    alpha = 1.0 / largest if loop.stable else 0.0
    if not loop.stable:
        delay_margin = 0.0
    half = alpha / 2.0
    upper = (1.0 + half) / (1.0 - half) if half < 1.0 else math.inf
    lower = (1.0 - half) / (1.0 + half) if half < 1.0 else 0.0
    return LoopMargins(
        disk_margin=alpha,
        disk_gain_range=(lower, upper),
        disk_phase_margin_deg=math.degrees(2.0 * math.atan(half)),
        gain_margins=tuple(sorted(gain_margins)),
        phase_margin_deg=phase_margin,
        crossover_rad_s=crossover,
        delay_margin_s=delay_margin,
    )


def _scaled_norm(M: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The largest singular value of D M D^-1, D = diag(exp(d)); M (n, 3, 3), d (n, 3)."""
    scale = np.exp(d)
    return np.linalg.norm(scale[:, :, None] * M / scale[:, None, :], ord=2, axis=(1, 2))


def mu_upper_bound(M: np.ndarray) -> np.ndarray:
    """An upper bound of mu of each M (n, 3, 3) over diagonal complex perturbations:
    min over positive diagonal D of the largest singular value of D M D^-1, from
    Osborne's balancing of |M| (a D that evens the rows' and columns' sizes), then
    minimised over D (Nelder-Mead on log D) at the `MU_REFINED` largest. Exact for a
    diagonal M."""
    from scipy.optimize import minimize

    size = np.abs(M)
    d = np.zeros(M.shape[:2])
    for _ in range(20):  # Osborne: d_i <- d_i + (log column_i - log row_i) / 2
        scaled = np.exp(d)[:, :, None] * size / np.exp(d)[:, None, :]
        rows = scaled.sum(axis=2) - np.einsum("nii->ni", scaled)
        columns = scaled.sum(axis=1) - np.einsum("nii->ni", scaled)
        d = d + 0.5 * (np.log(columns + 1e-300) - np.log(rows + 1e-300))
        d -= d[:, :1]
    bound = np.minimum(_scaled_norm(M, d), np.linalg.norm(M, ord=2, axis=(1, 2)))
    for k in np.argsort(bound)[-MU_REFINED:]:
        result = minimize(
            lambda free, k=k: float(_scaled_norm(M[k : k + 1], np.r_[0.0, free][None])[0]),
            d[k, 1:], method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-12},
        )  # fmt: skip
        bound[k] = min(bound[k], float(result.fun))
    return bound


def simultaneous_disk_margin(loop: _Loop, loop_margins: Sequence[float]) -> float:
    """The simultaneous (all-loop) balanced disk margin, 1 / max_w of `mu_upper_bound` of
    S - I/2, on the whole grid and on a finer one around its peak; at most the least of
    ``loop_margins`` (one loop's perturbation is one of all loops'); 0 for an unstable
    loop."""
    if not loop.stable:
        return 0.0
    grid = loop.grid()
    bound = mu_upper_bound(loop.return_difference(grid))
    top = int(np.argmax(bound))
    fine = np.geomspace(grid[max(top - 1, 0)], grid[min(top + 1, len(grid) - 1)], MU_FINE)
    peak = max(float(bound[top]), float(mu_upper_bound(loop.return_difference(fine)).max()))
    return min(1.0 / max(peak, 0.5), *loop_margins)  # (S - I/2 -> +-I/2 at the band's ends)


def linear_loops(robot: Robot, settings: RunSettings, p: np.ndarray) -> list[_Loop]:
    """The linear loop of ``settings``' controller at each pose of ``p`` (n, 3)."""
    if settings.controller.sampling is not None:
        A, B, K = sampled_loop(robot, settings, p)
        period = settings.period_steps * settings.dt
        return [_Loop(a, b, k, period) for a, b, k in zip(A, B, K, strict=True)]
    A, B, K = continuous_loop(robot, settings, p)
    return [_Loop(a, b, k, None) for a, b, k in zip(A, B, K, strict=True)]


def trajectory_poses(settings: RunSettings, points: int) -> tuple[np.ndarray, np.ndarray]:
    """``points`` times (s), evenly spaced over the run's duration, and the trajectory's
    poses then, (points, 3) m.

    Raises
    ------
    ParameterError
        ``points`` not a whole number >= 1.
    """
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ParameterError(f"points = {points!r}: the poses along the trajectory, >= 1")
    times = np.linspace(0.0, settings.steps * settings.dt, points)
    return times, settings.trajectory.evaluate(times)[0]


def margins(
    robot: Robot, settings: RunSettings, p: np.ndarray | None = None, points: int = DEFAULT_POINTS
) -> Margins:
    """The margins of ``settings``' loop on ``robot`` at pose ``p`` (3,), m, or else at
    ``points`` poses evenly spaced in time along ``settings.trajectory``.

    Raises
    ------
    UnreachableError, InputError
        A pose outside the workspace or singular (`Robot.linearize`'s checks).
    ParameterError
        ``points`` not a whole number >= 1.
    """
    if p is not None:
        poses, times = np.asarray(p, dtype=float).reshape(1, 3), np.zeros(1)
    else:
        times, poses = trajectory_poses(settings, points)
    for pose in poses:
        robot.linearize(pose)  # the workspace and singularity checks, one line each
    report = []
    for t, pose, loop in zip(times, poses, linear_loops(robot, settings, poses), strict=True):
        loops = tuple(loop_margins(loop, i) for i in range(3))
        x, y, z = (float(v) for v in pose)
        simultaneous = simultaneous_disk_margin(loop, [m.disk_margin for m in loops])
        report.append(PoseMargins(float(t), (x, y, z), loop.stable, loops, simultaneous,
                                  common_delay_margin(loop)))  # fmt: skip
    return Margins(tuple(report))
