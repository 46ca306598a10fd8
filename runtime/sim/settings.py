"""The settings of one run, every default a run has, and the rule of every numeric setting.

A run is a robot (`..model.robot.Robot`) and a `RunSettings`: the trajectory,
the `Controller` (PID gains, continuous or discrete, voltage limit,
feedforward), the `Motor` (ideal tau = K_m V or an armature), the RK4 step,
the duration and the initial error. The command line, sweeps, tuning and the
Python API take their defaults from the constants below, and describe runs
with `.run_spec.RunSpec`, which resolves to these.

Every numeric setting is a `Setting` of `SETTINGS`, by its name: its unit and
its rule, checked the same way for one value (`Setting.check`, which the
classes below call) and for a column of a batch (`Setting.valid`). The ones a
batch may vary row by row are `ROW_SETTINGS`; `setting_values` reads them
from a run and `with_settings` makes the run of one row.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from ..choices import ControllerMode, Feedforward, parse_choice
from ..errors import ParameterError
from ..loop.structure import MAX_DELAY_SAMPLES, LoopStructure
from .trajectory import Scaled, Trajectory, checked_motion, value_key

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
#: The motor driver's torque or current limit by default: none.
NO_DRIVER_LIMIT = math.inf
#: A plain backward difference for the discrete derivative (filter time constant 0 s).
NO_DERIVATIVE_FILTER = 0.0
#: The discrete controller reads the angle as it is by default: no encoder (None), no
#: noise (rad), no delay (controller periods: the voltage of a sample is applied at once).
NO_ENCODER = None
NO_NOISE = 0.0
NO_DELAY = 0
#: The measurement noise's seed by default (`.noise`).
DEFAULT_SEED = 0
#: A seed is a whole number below this (it keys NumPy's Philox and a sweep's int64 column).
SEED_LIMIT = 2**63
#: The paper's LQR weights (`.single_link.lqr_pid`): Q = diag(PAPER_Q) on
#: (int e, e, e_dot), R = PAPER_R on the voltage.
PAPER_Q = (1.0, 1.0, 1.0)
PAPER_R = 0.01
#: Viscous damping of the input link in the single-link model, N m s/rad: the paper gives none.
DEFAULT_DAMPING = 0.0
#: The platform starts on its trajectory's first point.
NO_OFFSET = (0.0, 0.0, 0.0)


class Rule(StrEnum):
    """What a numeric setting must be (the value is the message's words)."""

    POSITIVE = "a positive finite number"
    NONNEGATIVE = "a finite number >= 0"
    FINITE = "a finite number"
    LIMIT = "positive (inf: no limit)"
    COUNTS = "a whole number >= 2"
    DELAY = f"a whole number from 0 to {MAX_DELAY_SAMPLES}"

    def valid(self, values: Any) -> np.ndarray:
        """Which of ``values`` (array_like of float) meet the rule."""
        v = np.asarray(values, dtype=float)
        with np.errstate(invalid="ignore"):
            whole = np.isfinite(v) & (v == np.floor(v))
            if self is Rule.COUNTS:
                return whole & (v >= 2)
            if self is Rule.DELAY:
                return whole & (v >= 0) & (v <= MAX_DELAY_SAMPLES)
            if self is Rule.POSITIVE:
                return np.isfinite(v) & (v > 0)
            if self is Rule.NONNEGATIVE:
                return np.isfinite(v) & (v >= 0)
            if self is Rule.FINITE:
                return np.isfinite(v)
            return v > 0  # LIMIT: inf allowed, NaN not


def shown(value: Any) -> str:
    """A value as a message quotes it: ``inf``, not ``np.float64(inf)``; ``300``, not
    ``300.0`` (every digit of the others)."""
    if isinstance(value, np.generic):
        value = value.item()
    text = repr(value)
    return text[:-2] if isinstance(value, float) and text.endswith(".0") else text


@dataclass(frozen=True)
class Setting:
    """One numeric setting: its name, unit and rule.

    Attributes
    ----------
    name : str
        As every entry point spells it (snake case).
    unit : str
    rule : Rule
    """

    name: str
    unit: str
    rule: Rule

    def message(self, value: Any) -> str:
        """What is wrong with ``value``."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.name} = {shown(value)}{unit} must be {self.rule.value}"

    def check(self, value: Any) -> float:
        """``value`` as a float, or a `ParameterError` naming it and the rule."""
        number = isinstance(value, int | float | np.integer | np.floating)
        if isinstance(value, bool | np.bool_) or not number or not self.rule.valid(value):
            raise ParameterError(self.message(value))
        return float(value)

    def valid(self, column: np.ndarray) -> np.ndarray:
        """Which rows of ``column`` meet the rule (the same rule as `check`)."""
        return self.rule.valid(column)


def _settings(*entries: tuple[str, str, Rule]) -> dict[str, Setting]:
    return {name: Setting(name, unit, rule) for name, unit, rule in entries}


#: Every numeric setting of a run, by name.
SETTINGS: dict[str, Setting] = _settings(
    ("K_i", "V/(rad s)", Rule.NONNEGATIVE),
    ("K_p", "V/rad", Rule.NONNEGATIVE),
    ("K_d", "V s/rad", Rule.NONNEGATIVE),
    ("voltage_limit", "V", Rule.LIMIT),
    ("K_m", "N m/V", Rule.POSITIVE),
    ("rate", "Hz", Rule.POSITIVE),
    ("derivative_filter", "s", Rule.NONNEGATIVE),
    ("encoder_counts", "counts/rev", Rule.COUNTS),
    ("noise_std", "rad", Rule.NONNEGATIVE),
    ("delay_samples", "periods", Rule.DELAY),
    ("armature_R", "ohm", Rule.POSITIVE),
    ("armature_L", "H", Rule.POSITIVE),
    ("armature_K_t", "N m/A", Rule.POSITIVE),
    ("armature_K_b", "V s/rad", Rule.POSITIVE),
    ("torque_limit", "N m", Rule.LIMIT),
    ("current_limit", "A", Rule.LIMIT),
    ("offset_x", "m", Rule.FINITE),
    ("offset_y", "m", Rule.FINITE),
    ("offset_z", "m", Rule.FINITE),
    ("trajectory_scale", "-", Rule.POSITIVE),
    ("dt", "s", Rule.POSITIVE),
    ("duration", "s", Rule.POSITIVE),
    # the LQR design of the gains (`.single_link.lqr_pid`)
    ("Q1", "-", Rule.NONNEGATIVE),
    ("Q2", "-", Rule.NONNEGATIVE),
    ("Q3", "-", Rule.NONNEGATIVE),
    ("R", "(weight)", Rule.POSITIVE),
    ("c_d", "N m s/rad", Rule.NONNEGATIVE),
)
#: The settings a batch may vary row by row (the step and the duration fix a run's rows).
ROW_SETTINGS = (
    "K_i", "K_p", "K_d", "voltage_limit", "K_m", "rate", "derivative_filter", "encoder_counts",
    "noise_std", "delay_samples", "armature_R", "armature_L", "armature_K_t", "armature_K_b",
    "torque_limit", "current_limit", "offset_x", "offset_y", "offset_z", "trajectory_scale",
)  # fmt: skip
#: The discrete controller's sensing and timing (`Controller`): the settings of a real
#: controller's measurement, none of which the continuous PID has.
SENSING_NAMES = ("encoder_counts", "noise_std", "delay_samples")
#: The independent-joint PID's gains and the armature's constants, in their orders.
GAIN_NAMES = ("K_i", "K_p", "K_d")
ARMATURE_NAMES = ("armature_R", "armature_L", "armature_K_t", "armature_K_b")
OFFSET_NAMES = ("offset_x", "offset_y", "offset_z")
#: The unit of each PID gain (the controller's output is a voltage).
GAIN_UNITS = {name: SETTINGS[name].unit for name in GAIN_NAMES}


def require_positive(name: str, value: Any, unit: str) -> float:
    """``value`` as a float, or a `ParameterError` naming it unless finite and > 0."""
    return Setting(name, unit, Rule.POSITIVE).check(value)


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


@dataclass(frozen=True)
class PIDGains:
    """Independent-joint PID gains, V/(rad s), V/rad, V s/rad."""

    K_i: float
    K_p: float
    K_d: float

    def __post_init__(self) -> None:
        for name in GAIN_NAMES:
            object.__setattr__(self, name, SETTINGS[name].check(getattr(self, name)))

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
                text = matrix.tolist() if matrix.size > 1 else value  # one line, not an array repr
                raise ParameterError(f"{name} = {text!r} must be a 3 x 3 matrix of finite numbers")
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
        for name, setting in zip(("R", "L", "K_t", "K_b"), ARMATURE_NAMES, strict=True):
            object.__setattr__(self, name, SETTINGS[setting].check(getattr(self, name)))

    def values(self) -> dict[str, float]:
        """The constants by their setting names (``armature_R``, ...)."""
        return dict(zip(ARMATURE_NAMES, (self.R, self.L, self.K_t, self.K_b), strict=True))


@dataclass(frozen=True)
class Motor:
    """tau = K_m V (the paper's ideal motor) or an armature model, and its driver's limit.

    Parameters
    ----------
    K_m : float, N m/V
    armature : Armature, optional
    torque_limit : float, N m
        The ideal motor's driver saturates the torque at +-torque_limit (inf: none).
    current_limit : float, A
        The armature's driver holds the current within +-current_limit (inf: none).
    The voltage limit (`Controller.voltage_limit`) applies as well.
    """

    K_m: float = PAPER_MOTOR_CONSTANT
    armature: Armature | None = None
    torque_limit: float = NO_DRIVER_LIMIT
    current_limit: float = NO_DRIVER_LIMIT

    def __post_init__(self) -> None:
        object.__setattr__(self, "K_m", SETTINGS["K_m"].check(self.K_m))
        require_type("armature", self.armature, (Armature, type(None)), "an Armature or None")
        for name in ("torque_limit", "current_limit"):
            object.__setattr__(self, name, SETTINGS[name].check(getattr(self, name)))
        if self.armature is None and self.current_limit < math.inf:
            raise ParameterError(
                f"current_limit = {shown(self.current_limit)} A limits an armature's current, "
                "but the motor is the ideal tau = K_m V: give it an armature (R L KT KB), or "
                "limit its torque (torque_limit)"
            )
        if self.armature is not None and self.torque_limit < math.inf:
            raise ParameterError(
                f"torque_limit = {shown(self.torque_limit)} N m is the ideal motor's driver "
                "limit; an armature's driver limits its current: current_limit (A)"
            )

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
    derivative_filter : float, s, optional
        Discrete mode only: time constant T_f of the derivative filter
        (default `NO_DERIVATIVE_FILTER`: a plain backward difference); the
        continuous PID differentiates exactly and leaves it None.
    voltage_limit : float, V
        Saturation of the motor voltage (inf: none); the integrator stops
        while saturated (anti-windup).
    feedforward : Feedforward or {"none", "gravity", "computed-torque"}
        Voltage added from the generated inverse dynamics of the reference.
    encoder_counts : int, optional
        Discrete mode only: the controller reads each angle from an encoder of this
        many counts per revolution, round(theta1 N / (2 pi)) 2 pi / N (None: the angle
        as it is).
    noise_std : float, rad
        Discrete mode only: Gaussian noise on each measured angle (before the encoder
        rounds it), one independent draw per joint and sample (`.noise`; the run's seed
        picks them).
    delay_samples : int
        Discrete mode only: whole controller periods between a measurement and the
        voltage it produces reaching the motor (0: at once, the zero-order hold), at most
        `MAX_DELAY_SAMPLES`.

    The discrete PID differentiates the measured angles (a filtered backward difference
    of the measured error): a real controller has no tachometer.
    """

    gains: PIDGains | CoupledGains
    mode: ControllerMode = DEFAULT_MODE
    rate: float | None = None
    derivative_filter: float | None = None
    voltage_limit: float = NO_VOLTAGE_LIMIT
    feedforward: Feedforward = DEFAULT_FEEDFORWARD
    encoder_counts: int | None = NO_ENCODER
    noise_std: float = NO_NOISE
    delay_samples: int = NO_DELAY

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        set_("mode", parse_choice(ControllerMode, "mode", self.mode))
        set_("feedforward", parse_choice(Feedforward, "feedforward", self.feedforward))
        if not isinstance(self.gains, PIDGains | CoupledGains):
            hint = " (an LQRTuning: pass its .gains)" if hasattr(self.gains, "gains") else ""
            raise ParameterError(
                f"gains = {type(self.gains).__name__}{hint}: a Controller takes PIDGains(K_i, "
                "K_p, K_d) or CoupledGains(G_i, G_p, G_d)"
            )
        if self.mode is ControllerMode.DISCRETE:
            if self.rate is None:
                raise ParameterError(
                    "a discrete controller needs its rate in Hz (rate = ..., e.g. 1000)"
                )
            set_("rate", SETTINGS["rate"].check(self.rate))
            filter_time = NO_DERIVATIVE_FILTER if self.derivative_filter is None else None
            set_("derivative_filter", SETTINGS["derivative_filter"].check(
                self.derivative_filter if filter_time is None else filter_time
            ))  # fmt: skip
            if self.encoder_counts is not None:
                set_("encoder_counts", int(SETTINGS["encoder_counts"].check(self.encoder_counts)))
            set_("noise_std", SETTINGS["noise_std"].check(self.noise_std))
            set_("delay_samples", int(SETTINGS["delay_samples"].check(self.delay_samples)))
        else:
            for name, unset in zip(SENSING_NAMES, (NO_ENCODER, NO_NOISE, NO_DELAY), strict=True):
                value = getattr(self, name)
                if value != unset:
                    unit = f" {SETTINGS[name].unit}" if SETTINGS[name].unit else ""
                    raise ParameterError(
                        f"{name} = {shown(value)}{unit} is for mode = discrete (the continuous PID "
                        "reads the exact angle at once): set mode = discrete and a rate, or "
                        "leave it out"
                    )
            if self.rate is not None:
                raise ParameterError(
                    f"rate = {shown(self.rate)} Hz is for mode = discrete; the continuous PID "
                    "has no rate: set mode = discrete, or leave the rate out"
                )
            if self.derivative_filter is not None:
                raise ParameterError(
                    f"derivative_filter = {shown(self.derivative_filter)} s is for mode = "
                    "discrete (the continuous PID differentiates exactly): set mode = discrete "
                    "and a rate, or leave it out"
                )
        set_("voltage_limit", SETTINGS["voltage_limit"].check(self.voltage_limit))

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
        Desired platform motion; the robot starts at rest on its first point
        (moved by ``initial_offset``).
    controller : Controller
    motor : Motor, optional
        Default: the paper's tau = K_m V, K_m = `PAPER_MOTOR_CONSTANT`.
    dt : float, s
        RK4 step (default `DEFAULT_DT`).
    duration : float, s, optional
        Default: the trajectory's (afterwards its last point is held at rest).
    initial_offset : tuple of 3 float, m
        The platform's position error at t = 0 (default none).
    allow_unstable_step : bool
        Run a fixed step beyond RK4's stability limit for the loop anyway
        (`.step_check`; by default such a step is refused, with the limit).
    seed : int
        Picks the measurement noise's draws (`.noise`), 0 <= seed < 2**63 (default
        `DEFAULT_SEED`); the same seed, the same noise, bit for bit.

    Variants are `dataclasses.replace` of one (steps and period are
    recomputed), or `with_settings` by setting name.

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
    initial_offset: tuple[float, float, float] = NO_OFFSET
    allow_unstable_step: bool = False
    seed: int = DEFAULT_SEED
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
        object.__setattr__(self, "dt", SETTINGS["dt"].check(self.dt))
        duration = self.trajectory.duration if self.duration is None else self.duration
        SETTINGS["duration"].check(duration)
        if value_key(self.trajectory) is None:  # a user's own class: its contract, now
            checked_motion(self.trajectory, np.linspace(0.0, float(duration), 4))
        steps = round(duration / self.dt)
        if steps < 1:
            raise ParameterError(
                f"duration = {duration} s is shorter than one step dt = {self.dt} s"
            )
        offset = self.initial_offset
        if isinstance(offset, str) or not hasattr(offset, "__len__") or len(offset) != 3:
            raise ParameterError(f"initial_offset = {offset!r} must be 3 numbers, m")
        entries = [SETTINGS[name].check(v) for name, v in zip(OFFSET_NAMES, offset, strict=True)]
        object.__setattr__(self, "initial_offset", tuple(entries))
        require_type("allow_unstable_step", self.allow_unstable_step, bool, "True or False")
        object.__setattr__(self, "seed", checked_seed(self.seed))
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "period_steps", self._period_steps())

    def _period_steps(self) -> int:
        if self.controller.mode is ControllerMode.CONTINUOUS:
            return 1
        rate = self.controller.rate
        assert rate is not None  # Controller checked it
        steps, message = period_steps(rate, self.dt)
        if message:
            raise ParameterError(message)
        return steps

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
            "mode": str(controller.mode),
            "rate_Hz": controller.rate,
            "gains": controller.gains.record(),
            "voltage_limit_V": controller.voltage_limit,
            "derivative_filter_s": controller.derivative_filter,
            "feedforward": str(controller.feedforward),
            "K_m": motor.K_m,
            "armature": None if motor.armature is None else vars(motor.armature),
            "torque_limit_Nm": motor.torque_limit,
            "current_limit_A": motor.current_limit,
            "encoder_counts": controller.encoder_counts,
            "noise_std_rad": controller.noise_std,
            "delay_samples": controller.delay_samples,
            "seed": self.seed,
            "initial_offset_m": list(self.initial_offset),
            "allow_unstable_step": self.allow_unstable_step,
        }


def checked_seed(seed: Any) -> int:
    """``seed`` as an int, or a `ParameterError` unless a whole number in [0, `SEED_LIMIT`)."""
    whole = isinstance(seed, int | np.integer) and not isinstance(seed, bool | np.bool_)
    if not whole or not 0 <= seed < SEED_LIMIT:
        raise ParameterError(f"seed = {shown(seed)} must be a whole number from 0 to 2**63 - 1")
    return int(seed)


def period_steps(rate: float, dt: float) -> tuple[int, str]:
    """Steps per period of a discrete controller at ``rate`` (Hz) on step ``dt`` (s), and
    what is wrong (empty when the period is a whole number of steps, within `RATE_TOLERANCE`)."""
    ratio = 1.0 / (rate * dt)
    steps = round(ratio)
    if steps >= 1 and abs(ratio - steps) <= RATE_TOLERANCE * ratio:
        return steps, ""
    suggested = 1 / (dt * max(steps, 1))  # printed so that it passes this check
    return max(steps, 1), (
        f"rate = {shown(rate)} Hz: its period 1/rate = {1 / rate:.6g} s must be a whole number "
        f"of steps dt = {shown(dt)} s (e.g. rate = {suggested:.12g} Hz)"
    )


def setting_values(settings: RunSettings) -> dict[str, float]:
    """The run's `ROW_SETTINGS` by name (those it has: no gains for a coupled law, no rate,
    filter or sensing for the continuous PID, no encoder_counts without an encoder, no
    armature constants for the ideal motor); ``trajectory_scale`` is 1, the scale of the
    run's own trajectory."""
    controller, motor = settings.controller, settings.motor
    values: dict[str, float] = {"voltage_limit": controller.voltage_limit, "K_m": motor.K_m}
    if isinstance(controller.gains, PIDGains):
        values.update(zip(GAIN_NAMES, controller.gains.as_array().tolist(), strict=True))
    if controller.mode is ControllerMode.DISCRETE:
        assert controller.rate is not None and controller.derivative_filter is not None
        values["rate"], values["derivative_filter"] = controller.rate, controller.derivative_filter
        if controller.encoder_counts is not None:
            values["encoder_counts"] = controller.encoder_counts
        values["noise_std"], values["delay_samples"] = (
            controller.noise_std,
            controller.delay_samples,
        )
    if motor.armature is not None:
        values.update(motor.armature.values())
        values["current_limit"] = motor.current_limit
    else:
        values["torque_limit"] = motor.torque_limit
    values.update(zip(OFFSET_NAMES, settings.initial_offset, strict=True))
    values["trajectory_scale"] = 1.0
    return values


def with_settings(settings: RunSettings, values: Mapping[str, float]) -> RunSettings:
    """``settings`` with some `ROW_SETTINGS` changed by name (each checked as a single run
    checks it; ``trajectory_scale`` scales the settings' trajectory)."""
    unknown = sorted(set(values) - set(ROW_SETTINGS))
    if unknown:
        valid = ", ".join(ROW_SETTINGS)
        raise ParameterError(f"{unknown} are not settings a run varies; valid: {valid}")
    now = {**setting_values(settings), **values}
    controller, motor = settings.controller, settings.motor
    gains = controller.gains
    if any(name in values for name in GAIN_NAMES):
        require_pid(gains, "varying the gains")
        gains = PIDGains(*(now[name] for name in GAIN_NAMES))
    if controller.mode is not ControllerMode.DISCRETE:
        for name in ("rate", "derivative_filter", *SENSING_NAMES):
            if name in values:
                raise ParameterError(
                    f"{name} varies the discrete controller's, but the run's is continuous: "
                    "set mode = discrete"
                )
    if motor.armature is None and any(name in values for name in ARMATURE_NAMES):
        raise ParameterError(
            "the armature's constants vary an armature motor, but the run's motor is the ideal "
            "tau = K_m V: give the run an armature"
        )
    given = values.get("encoder_counts")
    counts = controller.encoder_counts
    if given is not None:
        counts = int(SETTINGS["encoder_counts"].check(given))
    controller = dataclasses.replace(
        controller, gains=gains, voltage_limit=now["voltage_limit"], rate=now.get("rate"),
        derivative_filter=now.get("derivative_filter"), encoder_counts=counts,
        noise_std=now.get("noise_std", NO_NOISE),
        delay_samples=int(SETTINGS["delay_samples"].check(now.get("delay_samples", NO_DELAY))),
    )  # fmt: skip
    armature = None if motor.armature is None else Armature(*(now[n] for n in ARMATURE_NAMES))
    scale = SETTINGS["trajectory_scale"].check(now["trajectory_scale"])
    trajectory = settings.trajectory if scale == 1.0 else Scaled(settings.trajectory, scale)
    x, y, z = (now[name] for name in OFFSET_NAMES)
    limits = {name: now[name] for name in ("torque_limit", "current_limit") if name in now}
    return dataclasses.replace(
        settings, trajectory=trajectory, controller=controller,
        motor=Motor(now["K_m"], armature, **limits), initial_offset=(x, y, z),
    )  # fmt: skip
