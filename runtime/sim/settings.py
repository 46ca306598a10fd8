"""The settings of one run, and every default a run has, each declared once here.

A run is a robot (`..model.robot.Robot`) and a `RunSettings`: the trajectory,
the `Controller` (PID gains, continuous or discrete, voltage limit,
feedforward), the `Motor` (ideal tau = K_m V or an armature), the RK4 step and
the duration. The command line, sweeps, tuning and the Python API take their
defaults from the constants below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..choices import ControllerMode, Feedforward, parse_choice
from ..errors import ParameterError
from ..loop.structure import LoopStructure
from .trajectory import Trajectory

#: RK4 step of a run, s (the paper's controller runs at 1 kHz), and the output
#: grid a chosen step keeps near.
DEFAULT_DT = 1e-3
#: Asks for the step to be chosen (`.step_choice.choose_step`): ``--dt auto``.
AUTO_STEP = "auto"
#: The paper's motor constant K_m, N m / V (derive/CONVENTIONS.md section 5).
PAPER_MOTOR_CONSTANT = 0.99
#: The paper's continuous PID, without feedforward.
DEFAULT_MODE = ControllerMode.CONTINUOUS
DEFAULT_FEEDFORWARD = Feedforward.NONE
#: A discrete controller's period may differ from a whole number of steps by this, relative.
RATE_TOLERANCE = 1e-9
#: No saturation of the motor voltage.
NO_VOLTAGE_LIMIT = math.inf
#: A plain backward difference for the discrete derivative (filter time constant 0 s).
NO_DERIVATIVE_FILTER = 0.0
#: The paper's LQR weights (`.single_link.lqr_pid`): Q = diag(PAPER_Q) on
#: (int e, e, e_dot), R = PAPER_R on the voltage.
PAPER_Q = (1.0, 1.0, 1.0)
PAPER_R = 0.01
#: Viscous damping of the input link in the single-link model, N m s/rad: the paper gives none.
DEFAULT_DAMPING = 0.0


def require_positive(name: str, value: Any, unit: str) -> float:
    """``value`` as a float, or a `ParameterError` naming it unless finite and > 0."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise ParameterError(f"{name} = {value!r} {unit} must be a positive finite number")
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(f"{name} = {value!r} {unit} must be a positive finite number")
    return float(value)


def require_nonnegative(name: str, value: Any, unit: str) -> float:
    """``value`` as a float, or a `ParameterError` naming it unless finite and >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise ParameterError(f"{name} = {value!r} {unit} must be a finite number >= 0")
    if not (math.isfinite(value) and value >= 0):
        raise ParameterError(f"{name} = {value!r} {unit} must be a finite number >= 0")
    return float(value)


def require_type(name: str, value: Any, expected: type | tuple[type, ...], valid: str) -> None:
    """A `ParameterError` naming ``value``'s type and what is ``valid`` unless it is ``expected``.

    Checked where an object is handed in, so that a wrong one fails there with its
    name rather than later, deep inside, with an AttributeError.
    """
    if not isinstance(value, expected):
        raise ParameterError(f"{name} = {type(value).__name__} {_short(value)}: {valid}")


def _short(value: Any) -> str:
    text = repr(value)
    return f"({text})" if len(text) <= 40 else f"({text[:37]}...)"


#: The unit of each PID gain (the controller's output is a voltage).
GAIN_UNITS = {"K_i": "V/(rad s)", "K_p": "V/rad", "K_d": "V s/rad"}


@dataclass(frozen=True)
class PIDGains:
    """Independent-joint PID gains, V/(rad s), V/rad, V s/rad."""

    K_i: float
    K_p: float
    K_d: float

    def __post_init__(self) -> None:
        for name, unit in GAIN_UNITS.items():
            require_nonnegative(name, getattr(self, name), unit)

    def as_array(self) -> np.ndarray:
        """(K_i, K_p, K_d), shape (3,)."""
        return np.array([self.K_i, self.K_p, self.K_d])

    def record(self) -> dict[str, float]:
        """The gains as plain JSON values."""
        return {"K_i": self.K_i, "K_p": self.K_p, "K_d": self.K_d}


Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class CoupledGains:
    """A multivariable PID: V = G_i int(e) + G_p e + G_d e_dot, each G a 3 x 3 matrix.

    Row j gives motor j's voltage from every limb's error, so a limb's motor
    answers the others' errors too (`.coupled_lqr.coupled_lqr` designs them
    on the linearised full model). Units as `GAIN_UNITS`, per entry. Stored
    as tuples so that settings stay hashable; `matrices` gives arrays.
    """

    G_i: Matrix3
    G_p: Matrix3
    G_d: Matrix3

    def __post_init__(self) -> None:
        for name in ("G_i", "G_p", "G_d"):
            value = getattr(self, name)
            try:
                matrix = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                matrix = np.full(1, np.nan)
            if matrix.shape != (3, 3) or not np.isfinite(matrix).all():
                shown = matrix.tolist() if matrix.size > 1 else value  # one line, not an array repr
                raise ParameterError(f"{name} = {shown!r} must be a 3 x 3 matrix of finite numbers")
            object.__setattr__(self, name, tuple(tuple(float(v) for v in row) for row in matrix))

    @classmethod
    def of(cls, gains: PIDGains | CoupledGains) -> CoupledGains:
        """``gains`` as a coupled law: an independent-joint PID has no cross terms."""
        if isinstance(gains, CoupledGains):
            return gains
        eye = np.eye(3)
        return cls(gains.K_i * eye, gains.K_p * eye, gains.K_d * eye)  # type: ignore[arg-type]

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G_i, G_p, G_d), each shape (3, 3)."""
        return tuple(np.array(getattr(self, name)) for name in ("G_i", "G_p", "G_d"))  # type: ignore[return-value]

    def record(self) -> dict[str, object]:
        """The gain matrices as plain JSON values (nested lists, rows = motors)."""
        return {name: [list(row) for row in getattr(self, name)] for name in ("G_i", "G_p", "G_d")}


@dataclass(frozen=True)
class Armature:
    """DC motor armature: resistance (ohm), inductance (H), K_t (N m/A), K_b (V s/rad)."""

    R: float
    L: float
    K_t: float
    K_b: float

    def __post_init__(self) -> None:
        for name, unit in (("R", "ohm"), ("L", "H"), ("K_t", "N m/A"), ("K_b", "V s/rad")):
            require_positive(f"armature {name}", getattr(self, name), unit)


@dataclass(frozen=True)
class Motor:
    """tau = K_m V (the paper's ideal motor) or an armature model."""

    K_m: float = PAPER_MOTOR_CONSTANT
    armature: Armature | None = None

    def __post_init__(self) -> None:
        require_positive("K_m", self.K_m, "N m/V")
        require_type("armature", self.armature, (Armature, type(None)), "an Armature or None")

    def static_voltage(self, tau: np.ndarray, theta1_dot: np.ndarray) -> np.ndarray:
        """Voltage that gives torque ``tau`` at speed ``theta1_dot`` in steady state, V."""
        if self.armature is None:
            return tau / self.K_m
        a = self.armature
        return a.R * tau / a.K_t + a.K_b * theta1_dot


def require_pid(gains: PIDGains | CoupledGains, what: str) -> PIDGains:
    """``gains`` if they are an independent-joint PID's, else a `ParameterError` saying
    that ``what`` (which varies or searches K_i, K_p, K_d) has no coupled form."""
    if isinstance(gains, PIDGains):
        return gains
    raise ParameterError(
        f"{what} works on the independent-joint PID's gains K_i, K_p, K_d; these are "
        "CoupledGains: run them with simulate (or a batch without per-variant gains)"
    )


@dataclass(frozen=True)
class Controller:
    """PID on theta1: independent per joint (the paper's), or coupled across the joints.

    Parameters
    ----------
    gains : PIDGains or CoupledGains
    mode : ControllerMode or {"continuous", "discrete"}
    rate : float, Hz
        Discrete mode only: the sample rate; 1/rate must be a whole number of
        simulation steps.
    derivative_filter : float, s
        Discrete mode: time constant T_f of the derivative filter (0: plain
        backward difference).
    voltage_limit : float, V
        Saturation of the motor voltage (inf: none); the integrator stops
        while saturated (anti-windup).
    feedforward : Feedforward or {"none", "gravity", "computed-torque"}
        Voltage added from the generated inverse dynamics of the reference.
    """

    gains: PIDGains | CoupledGains
    mode: ControllerMode = DEFAULT_MODE
    rate: float | None = None
    derivative_filter: float = NO_DERIVATIVE_FILTER
    voltage_limit: float = NO_VOLTAGE_LIMIT
    feedforward: Feedforward = DEFAULT_FEEDFORWARD

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", parse_choice(ControllerMode, "mode", self.mode))
        object.__setattr__(
            self, "feedforward", parse_choice(Feedforward, "feedforward", self.feedforward)
        )
        if not isinstance(self.gains, PIDGains | CoupledGains):
            hint = " (an LQRTuning: pass its .gains)" if hasattr(self.gains, "gains") else ""
            raise ParameterError(
                f"gains = {type(self.gains).__name__}{hint}: a Controller takes PIDGains(K_i, "
                "K_p, K_d) or CoupledGains(G_i, G_p, G_d)"
            )
        if self.mode is ControllerMode.DISCRETE:
            if self.rate is None:
                raise ParameterError("a discrete controller needs its rate in Hz (rate=...)")
            require_positive("rate", self.rate, "Hz")
        elif self.rate is not None:
            raise ParameterError(
                f"rate = {self.rate!r} Hz is for mode = 'discrete'; the continuous PID has no "
                "rate: set mode='discrete' or leave the rate out"
            )
        require_nonnegative("derivative_filter", self.derivative_filter, "s")
        if (
            self.mode is ControllerMode.CONTINUOUS
            and self.derivative_filter != NO_DERIVATIVE_FILTER
        ):
            raise ParameterError(
                f"derivative_filter = {self.derivative_filter!r} s is for mode = 'discrete' "
                "(the continuous PID differentiates exactly): set mode='discrete' or leave it out"
            )
        if not (self.voltage_limit > 0) or math.isnan(self.voltage_limit):
            raise ParameterError(f"voltage_limit = {self.voltage_limit!r} V must be positive")

    @property
    def coupled(self) -> bool:
        """True for `CoupledGains` (a loop structure of its own)."""
        return isinstance(self.gains, CoupledGains)


@dataclass(frozen=True)
class RunSettings:
    """Everything of a run but the robot: trajectory, controller, motor, step, duration.

    Parameters
    ----------
    trajectory : Trajectory
        Desired platform motion; the robot starts at rest on its first point.
    controller : Controller
    motor : Motor, optional
        Default: the paper's tau = K_m V, K_m = `PAPER_MOTOR_CONSTANT`.
    dt : float, s
        RK4 step (default `DEFAULT_DT`).
    duration : float, s, optional
        Default: the trajectory's (afterwards its last point is held at rest).

    Variants are `dataclasses.replace` of one (steps and period are recomputed).

    Attributes
    ----------
    steps : int
        RK4 steps of the run, round(duration / dt).
    period_steps : int
        Steps per controller period (1 for the continuous controller).
    """

    trajectory: Trajectory
    controller: Controller
    motor: Motor = field(default_factory=Motor)
    dt: float = DEFAULT_DT
    duration: float | None = None
    steps: int = field(init=False)
    period_steps: int = field(init=False)

    def __post_init__(self) -> None:
        require_type(
            "trajectory",
            self.trajectory,
            Trajectory,
            "a Trajectory (paper_trajectory(), load_trajectory(path), line(...), ...)",
        )
        hint = (
            " (wrap the gains: Controller(gains))" if isinstance(self.controller, PIDGains) else ""
        )
        require_type("controller", self.controller, Controller, f"a Controller{hint}")
        require_type("motor", self.motor, Motor, "a Motor (Motor() is the paper's)")
        if isinstance(self.dt, bool) or not (
            isinstance(self.dt, int | float) and math.isfinite(self.dt) and self.dt > 0
        ):
            raise ParameterError(f"dt = {self.dt!r} s must be a positive finite number")
        duration = self.trajectory.duration if self.duration is None else self.duration
        if not (math.isfinite(duration) and duration > 0):
            raise ParameterError(f"duration = {duration!r} s must be positive")
        steps = round(duration / self.dt)
        if steps < 1:
            raise ParameterError(
                f"duration = {duration} s is shorter than one step dt = {self.dt} s"
            )
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "period_steps", self._period_steps())

    def _period_steps(self) -> int:
        if self.controller.mode is ControllerMode.CONTINUOUS:
            return 1
        rate, dt = self.controller.rate, self.dt
        assert rate is not None  # Controller checked it
        ratio = 1.0 / (rate * dt)
        period_steps = round(ratio)
        if period_steps < 1 or abs(ratio - period_steps) > RATE_TOLERANCE * ratio:
            suggested = 1 / (dt * max(period_steps, 1))  # printed so that it passes this check
            raise ParameterError(
                f"rate = {rate} Hz: its period 1/rate = {1 / rate:.6g} s must be a whole number "
                f"of steps dt = {dt} s (e.g. rate = {suggested:.12g} Hz)"
            )
        return period_steps

    @property
    def structure(self) -> LoopStructure:
        """The loop structure this run needs (which generated run runs it)."""
        controller = self.controller
        return LoopStructure(controller.mode, self.motor.armature is not None, controller.coupled)

    @property
    def controller_rate(self) -> float | None:
        """The discrete controller's exact rate, 1 / (period_steps dt), Hz (None: continuous)."""
        if self.controller.mode is ControllerMode.CONTINUOUS:
            return None
        return 1.0 / (self.period_steps * self.dt)

    def record(self) -> dict[str, object]:
        """The settings as plain JSON values (``metrics.json``'s ``settings``), SI units."""
        controller, motor = self.controller, self.motor
        return {
            "trajectory": self.trajectory.name,
            "dt_s": self.dt,
            "duration_s": self.steps * self.dt,
            "mode": controller.mode,
            "rate_Hz": controller.rate,
            "gains": controller.gains.record(),
            "voltage_limit_V": controller.voltage_limit,
            "derivative_filter_s": controller.derivative_filter,
            "feedforward": controller.feedforward,
            "K_m": motor.K_m,
            "armature": None if motor.armature is None else vars(motor.armature),
        }
