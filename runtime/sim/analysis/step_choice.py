"""``--dt auto`` (`AUTO_STEP`): the largest RK4 step that is stable with margin and accurate enough.

Stability. RK4 is stable for an eigenvalue lambda of the linearised closed
loop when |R(h lambda)| <= 1, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (on the
negative real axis up to h |lambda| = 2.785). The loop is linearised along
the trajectory (`.linearisation.loop_eigenvalues`), every eigenvalue's
largest stable step is found on its ray (`.linearisation.rk4_limit`), and
`STABILITY_MARGIN` of the smallest is kept. A discrete controller holds its
voltage over a step, so there the plant's own eigenvalues count (the gains
set to zero) and the step divides the controller's period.

Accuracy. Step doubling over a window of the trajectory (`WINDOW` s around
its largest reference acceleration, the robot starting on the reference
there, moving with it): the joint angles of a run at h and at h/2 differ by about
15/16 of the error of the run at h; h shrinks until that estimate is below
the tolerance (`DEFAULT_STEP_TOLERANCE`, rad).

Output grid. The step is the largest multiple (or divisor) of the requested
grid (`DEFAULT_DT` unless given) below the limit when one is within 5 % of
it, else a multiple of a tenth of the grid: `StepChoice.grid_note` says which.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from ...errors import MarylandError, ParameterError
from ...model.robot import Robot
from ..execution.executor import execute
from ..execution.inputs import prepare_run, reference_inputs
from ..setup.settings import DEFAULT_DT, RunSettings
from ..setup.trajectory import Trajectory, value_key
from .linearisation import loop_eigenvalues, rk4_limit

#: Fraction of the RK4 stability limit used.
STABILITY_MARGIN = 0.75
#: Largest estimated joint-angle error of the step over the accuracy window, rad
#: (0.2 arcsec: far below an encoder count; on the paper run the estimate was
#: within 5 % of the whole run's error against the adaptive reference).
DEFAULT_STEP_TOLERANCE = 1e-6
#: Length of the accuracy window, s.
WINDOW = 2.0
#: Largest step considered, s (slow loops would otherwise get steps near the duration).
MAX_STEP = 0.02


@dataclass(frozen=True)
class StepChoice:
    """The step chosen for a run, and why.

    Attributes
    ----------
    settings : RunSettings
        The run's settings with the chosen ``dt``.
    dt : float, s
    stability_limit : float, s
        Largest stable RK4 step of the linearised loop (no margin).
    fastest_eigenvalue : complex, 1/s
        The eigenvalue that sets it.
    error_estimate : float, rad
        Step-doubling estimate of the chosen step's joint-angle error over the window.
    window : tuple of 2 float, s
        Where the accuracy was estimated.
    grid : float, s
        The requested output grid.
    """

    settings: RunSettings
    dt: float
    stability_limit: float
    fastest_eigenvalue: complex
    error_estimate: float
    window: tuple[float, float]
    grid: float

    @property
    def grid_note(self) -> str:
        """How the results' times relate to the requested grid."""
        ratio = self.dt / self.grid
        if abs(ratio - round(ratio)) < 1e-9:
            k = round(ratio)
            if k == 1:
                return "on the requested grid"
            suffix = {1: "st", 2: "nd", 3: "rd"}.get(
                k % 10 if k % 100 not in (11, 12, 13) else 0, "th"
            )
            return f"every {k}{suffix} point of the requested grid"
        inverse = self.grid / self.dt
        if abs(inverse - round(inverse)) < 1e-9:
            return f"{round(inverse)} results per point of the requested grid"
        return f"every {self.dt * 1e3:g} ms: not on the requested {self.grid * 1e3:g} ms grid"

    def summary(self) -> str:
        """One line for people."""
        lam = self.fastest_eigenvalue
        return (
            f"dt auto: {self.dt * 1e3:.4g} ms (RK4 stable below "
            f"{self.stability_limit * 1e3:.4g} ms, fastest closed-loop eigenvalue "
            f"{lam.real:.4g}{lam.imag:+.4g}j 1/s; step-doubling "
            f"error {self.error_estimate:.2g} rad over t = {self.window[0]:.3g}.."
            f"{self.window[1]:.3g} s); results {self.grid_note}"
        )


def _quantise(limit: float, grid: float) -> float:
    """The step below ``limit`` that keeps the output nearest the grid (module docstring)."""
    if limit >= grid:
        on_grid = math.floor(limit / grid + 1e-9) * grid  # every k-th grid point
    else:
        on_grid = grid / math.ceil(grid / limit - 1e-9)  # k steps per grid point
    tenths = math.floor(limit / (grid / 10) + 1e-9)
    off_grid = round(tenths * grid / 10, 15)
    return on_grid if on_grid >= 0.95 * limit or on_grid >= off_grid else off_grid


@dataclass(frozen=True)
class _Shifted:
    """``trajectory`` from ``start`` on (its time origin moved), for the accuracy window."""

    trajectory: Trajectory
    start: float
    length: float

    @property
    def duration(self) -> float:
        return self.length

    @property
    def name(self) -> str:
        return f"{self.trajectory.name} from {self.start:g} s"

    def cache_key(self) -> Hashable | None:
        inner = value_key(self.trajectory)
        return None if inner is None else ("shifted", inner, self.start, self.length)

    def evaluate(self, t: np.ndarray):
        return self.trajectory.evaluate(np.asarray(t, dtype=float) + self.start)


def _window(trajectory: Trajectory) -> tuple[float, float]:
    """`WINDOW` seconds around the largest reference acceleration, inside the trajectory."""
    t = np.linspace(0.0, trajectory.duration, 1001)
    acceleration = np.linalg.norm(trajectory.evaluate(t)[2], axis=1)
    length = min(WINDOW, trajectory.duration)
    start = float(
        np.clip(t[np.argmax(acceleration)] - length / 2, 0.0, trajectory.duration - length)
    )
    return start, start + length


def _joint_error(
    robot: Robot, settings: RunSettings, dt: float, window: tuple[float, float]
) -> float:
    """Step-doubling estimate (rad) of the joint-angle error of step ``dt`` over ``window``."""
    start, end = window
    shifted = _Shifted(settings.trajectory, start, end - start)
    velocity = shifted.evaluate(np.zeros(1))[1][0]
    angles = []
    for h in (dt, dt / 2):
        period = dataclasses.replace(settings, trajectory=shifted, dt=h, duration=end - start)
        batch = prepare_run(reference_inputs(robot, period), robot.params, period, velocity)
        output = execute(batch, lanes=1)
        if output.failures[0] is not None:
            return math.inf
        angles.append(output.traces[0].outputs["theta1"])
    theta, theta_fine = angles[0], angles[1][::2]
    rows = min(theta.shape[0], theta_fine.shape[0])  # the times both runs have
    return float(np.abs(theta[:rows] - theta_fine[:rows]).max()) * 16 / 15


def choose_step(
    robot: Robot,
    settings: RunSettings,
    tolerance: float = DEFAULT_STEP_TOLERANCE,
    grid: float = DEFAULT_DT,
) -> StepChoice:
    """The step for ``settings`` on ``robot`` (its own ``dt`` is ignored).

    Parameters
    ----------
    tolerance : float, rad
        Largest step-doubling estimate of the joint-angle error accepted.
    grid : float, s
        The output grid asked for: the step is chosen to keep near it.

    Raises
    ------
    ParameterError
        Bad tolerance or grid, or no step down to 1e-6 s meets the tolerance.
    """
    for name, value, unit in (("tolerance", tolerance, "rad"), ("grid", grid, "s")):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ParameterError(f"dt auto: {name} = {value!r} {unit} must be positive")
    limit, fastest = rk4_limit(loop_eigenvalues(robot, settings))
    dt = _quantise(min(STABILITY_MARGIN * limit, MAX_STEP), grid)
    sampling = settings.controller.sampling
    if sampling is not None:
        period = 1.0 / sampling.rate
        dt = period / math.ceil(period / dt - 1e-9)
    window = _window(settings.trajectory)
    error = _joint_error(robot, settings, dt, window)
    while error > tolerance:
        # RK4's error goes as h^4: aim just below the tolerance, and always shrink.
        shrink = 0.97 * (tolerance / error) ** 0.25 if math.isfinite(error) else 0.5
        candidate = _quantise(dt * min(shrink, 0.97), grid)
        if sampling is not None:
            candidate = period / math.ceil(period / candidate - 1e-9)
        if candidate < 1e-6:
            raise ParameterError(
                f"dt auto: no RK4 step down to 1e-6 s meets the tolerance {tolerance:g} rad "
                f"(estimate {error:.3g} rad at {dt:.3g} s): give dt yourself"
            )
        dt = candidate
        error = _joint_error(robot, settings, dt, window)
    try:
        chosen = dataclasses.replace(settings, dt=dt)
    except MarylandError as exc:  # e.g. a duration shorter than the step
        raise ParameterError(f"dt auto: the step {dt:g} s does not fit this run: {exc}") from exc
    return StepChoice(chosen, dt, limit, fastest, error, window, grid)
