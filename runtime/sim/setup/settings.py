"""A run's settings: the `RunSettings` of one run, and every run setting by its flat name.

A run is a robot (`...model.robot.Robot`) and a `RunSettings`: the trajectory, the
`...loop.settings.Controller` (gains, sampling, voltage limit, feedforward), the
`...loop.settings.Motor`, the RK4 step, the duration, the initial error and the noise's
seed. Each setting is declared once, as a field of the object that holds it
(`...loop.settings.setting`); the run's own are declared here, and so are the two a run
does not hold: the trajectory's scale (a row's scales the run's trajectory) and the LQR
design's weights (they make the gains).

`SETTINGS` is every numeric setting by its flat name (its unit and rule, checked the
same way for one value and for a column of a batch); the ones a batch may vary row by
row are `ROW_SETTINGS`; `setting_values` reads them from a run and `with_settings`
makes the run of one row; `absent_reason` says why a run does not have one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...loop.settings import (
    CONTROLLER_HOLDERS,
    GAIN_NAMES,
    LOOP_SETTINGS,
    Controller,
    CoupledGains,
    Declared,
    Motor,
    PIDGains,
    Presence,
    Rule,
    Sampling,
    Setting,
    check_declared,
    declared,
    option,
    replaced,
    setting,
    shown,
)
from ...loop.structure import LoopStructure
from .trajectory import Scaled, Trajectory, checked_motion, value_key

#: RK4 step of a run, s (the paper's controller runs at 1 kHz), and the output
#: grid a chosen step keeps near.
DEFAULT_DT = 1e-3
#: Asks for the step to be chosen (`..analysis.step_choice.choose_step`): ``--dt auto``.
AUTO_STEP = "auto"
#: A discrete controller's period may differ from a whole number of steps by this, relative.
RATE_TOLERANCE = 1e-9
#: A seed is a whole number below this (it keys NumPy's Philox and a sweep's int64 column).
SEED_LIMIT = 2**63
#: The paper's LQR weights (`..design.single_link.lqr_pid`): Q = diag(PAPER_Q) on
#: (int e, e, e_dot), R = PAPER_R on the voltage, and the single-link model's viscous
#: damping of the input link, N m s/rad (the paper gives none).
PAPER_Q = (1.0, 1.0, 1.0)
PAPER_R = 0.01
DEFAULT_DAMPING = 0.0

#: The trajectory's scale: a row setting no object holds (a row's value scales the run's
#: trajectory, `.trajectory.Scaled`; a run's own is 1).
TRAJECTORY_SCALE = Declared(
    "trajectory_scale", (Setting("trajectory_scale", "-", Rule.POSITIVE),), 1.0,
    "scale of the trajectory's excursion from its start", "S",
)  # fmt: skip
#: The inputs of the PID's LQR design besides the robot (`..design.single_link.lqr_pid`): its
#: weights and the single-link model's damping (a sweep's design factors, not row settings).
LQR_WEIGHTS = (
    Declared(
        "Q", tuple(Setting(f"Q{k}", "-", Rule.NONNEGATIVE, row=False) for k in (1, 2, 3)),
        PAPER_Q, "LQR state weights of (int e, e, e_dot)", ("Q1", "Q2", "Q3"),
        "1 1 1 (the paper's)",
    ),
    Declared("R", (Setting("R", "(weight)", Rule.POSITIVE, row=False),), PAPER_R,
             "LQR input weight", None, "0.01 (the paper's)"),
    Declared("c_d", (Setting("c_d", "N m s/rad", Rule.NONNEGATIVE, row=False),),
             DEFAULT_DAMPING, "the single-link model's viscous damping, N m s/rad", None, "0"),
)  # fmt: skip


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
class RunSettings:
    """Everything of a run but the robot: trajectory, controller, motor, step, duration.

    Parameters
    ----------
    trajectory : Trajectory
        Desired platform motion; the robot starts at rest on its first point
        (moved by ``initial_offset``).
    controller : Controller
    motor : Motor, optional
        Default: the paper's tau = K_m V, K_m = `...loop.settings.PAPER_MOTOR_CONSTANT`.
    dt : float, s
        RK4 step (default `DEFAULT_DT`).
    duration : float, s, optional
        Default: the trajectory's (afterwards its last point is held at rest).
    initial_offset : tuple of 3 float, m
        The platform's position error at t = 0 (default none).
    allow_unstable_step : bool
        Run a fixed step beyond RK4's stability limit for the loop anyway
        (`..analysis.step_check`; by default such a step is refused, with the limit).
    seed : int
        Picks the measurement noise's draws (`..execution.noise`), 0 <= seed < 2**63 (default 0);
        the same seed, the same noise, bit for bit.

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
    dt: float = setting(
        DEFAULT_DT, "s", Rule.POSITIVE,
        "RK4 step, s, or auto: the largest stable step that meets the accuracy tolerance",
        metavar="S|auto", row=False, label="step dt",
    )  # fmt: skip
    duration: float | None = setting(
        None, "s", Rule.POSITIVE, "the run's length, s", metavar="S", words="the trajectory's",
        row=False, constant=False,
    )  # fmt: skip
    initial_offset: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "m", Rule.FINITE, "the platform's position error at t = 0, m",
        names=("offset_x", "offset_y", "offset_z"), metavar=("X", "Y", "Z"), constant=False,
    )  # fmt: skip
    allow_unstable_step: bool = option(
        False, "run a fixed step beyond RK4's stability limit anyway (refused otherwise)"
    )
    seed: int = option(
        0, "the measurement noise's seed: the same seed, the same noise", metavar="SEED",
        label="noise seed",
    )  # fmt: skip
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
        check_declared(self)
        duration = self.trajectory.duration if self.duration is None else self.duration
        SETTINGS["duration"].check(duration)
        if value_key(self.trajectory) is None:  # a user's own class: its contract, now
            checked_motion(self.trajectory, np.linspace(0.0, float(duration), 4))
        steps = round(duration / self.dt)
        if steps < 1:
            raise ParameterError(
                f"duration = {duration} s is shorter than one step dt = {self.dt} s"
            )
        require_type("allow_unstable_step", self.allow_unstable_step, bool, "True or False")
        object.__setattr__(self, "seed", checked_seed(self.seed))
        object.__setattr__(self, "steps", steps)
        object.__setattr__(self, "period_steps", self._period_steps())

    def _period_steps(self) -> int:
        sampling = self.controller.sampling
        if sampling is None:
            return 1
        steps, message = period_steps(sampling.rate, self.dt)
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
        if self.controller.sampling is None:
            return None
        return 1.0 / (self.period_steps * self.dt)

    def record(self) -> dict[str, object]:
        """The settings as plain JSON values (``metrics.json``'s ``settings``), SI units: every
        setting the run has, keyed by its name and its unit (``voltage_limit_V``)."""
        controller, motor = self.controller, self.motor
        record: dict[str, object] = {
            "trajectory": self.trajectory.name,
            "mode": str(controller.mode),
            "gains": controller.gains.record(),
            "armature": None if motor.armature is None else vars(motor.armature),
            "duration_s": self.steps * self.dt,
        }
        for holder, kind in ((self, RunSettings), (controller, Controller),
                             (controller.sampling, Sampling), (motor, Motor)):  # fmt: skip
            for declaration in declared(kind):  # a continuous run's sampling: None
                if declaration.field == "duration":
                    continue  # as run, above
                value = None if holder is None else getattr(holder, declaration.field)
                record.update([_record_entry(declaration, value)])
        record.update(feedforward=str(controller.feedforward), seed=self.seed,
                      allow_unstable_step=self.allow_unstable_step)  # fmt: skip
        return record


def record_defaults() -> dict[str, object]:
    """The declared defaults of `RunSettings.record`'s settings, by its keys (a setting
    that must be given has none)."""
    defaults: dict[str, object] = {}
    for kind in (RunSettings, Controller, Sampling, Motor):
        for declaration in declared(kind):
            if declaration.default is not dataclasses.MISSING:
                defaults.update([_record_entry(declaration, declaration.default)])
    return defaults


def _record_entry(declaration: Declared, value: Any) -> tuple[str, object]:
    """A declared setting's key and JSON value in `RunSettings.record`."""
    key = declaration.field + _unit_suffix(declaration.settings[0].unit)
    return key, list(value) if isinstance(value, tuple) else value


def _unit_suffix(unit: str) -> str:
    """A record key's unit: ``_V``, ``_Nm``, ``_s``; none where the unit is not one of SI's
    plain ones (``K_m`` in N m/V, counts, periods)."""
    plain = {"s": "s", "Hz": "Hz", "V": "V", "N m": "Nm", "A": "A", "rad": "rad", "m": "m"}
    return f"_{plain[unit]}" if unit in plain else ""


def holders(settings: RunSettings) -> Iterator[Any]:
    """The objects that hold ``settings``' declared settings, the run's own first: the run,
    its PID gains (not a coupled law's), its controller and its sampling (a discrete
    one's), its motor and its armature (an armature's)."""
    controller, motor = settings.controller, settings.motor
    candidates = (settings, controller.gains, controller, controller.sampling, motor,
                  motor.armature)  # fmt: skip
    for holder in candidates:
        if holder is not None and type(holder) in (RunSettings, *CONTROLLER_HOLDERS, Sampling):
            yield holder


def held(settings: RunSettings) -> Iterator[tuple[Declared, Any]]:
    """Each setting field ``settings`` has, with its value (a run without an armature has no
    current limit, one with an armature no torque limit)."""
    traits = run_traits(settings)
    for holder in holders(settings):
        for declaration in declared(type(holder)):
            if declaration.settings[0].present.holds(*traits):
                yield declaration, getattr(holder, declaration.field)


def run_traits(settings: RunSettings) -> tuple[bool, bool, bool]:
    """(discrete, independent-joint PID, armature) of ``settings``: what `Presence` asks."""
    controller = settings.controller
    return (
        controller.sampling is not None,
        isinstance(controller.gains, PIDGains),
        settings.motor.armature is not None,
    )


#: Every numeric setting of a run by its flat name: the controller's and the motor's
#: (`...loop.settings.LOOP_SETTINGS`), the run's own, the trajectory's scale and the LQR
#: design's weights.
SETTINGS: dict[str, Setting] = {
    **LOOP_SETTINGS,
    **{s.name: s for d in declared(RunSettings) for s in d.settings},
    **{s.name: s for d in (TRAJECTORY_SCALE, *LQR_WEIGHTS) for s in d.settings},
}
#: The settings a batch may vary row by row (the step and the duration fix a run's rows).
ROW_SETTINGS = tuple(name for name, s in SETTINGS.items() if s.row)
#: The initial offset's entries, in order.
OFFSET_NAMES = tuple(s.name for d in declared(RunSettings) if d.field == "initial_offset"
                     for s in d.settings)  # fmt: skip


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
    """The run's `ROW_SETTINGS` by name (those it has: no gains for a coupled law, no
    sampling for the continuous PID, no encoder_counts without an encoder, no armature
    constants for the ideal motor); ``trajectory_scale`` is 1, the scale of the run's own
    trajectory."""
    values: dict[str, float] = {}
    for declaration, value in held(settings):
        entries = value if declaration.vector else (value,)
        for entry, number in zip(declaration.settings, entries, strict=True):
            if entry.row and number is not None:
                values[entry.name] = number
    values["trajectory_scale"] = 1.0
    return values


def absent_reason(name: str, settings: RunSettings, what: str = "the run") -> str:
    """Why ``settings`` (``what``: "the run", "the template") has no setting ``name`` of
    `SETTINGS` to vary: a sampling setting beside a continuous controller, an armature's
    beside the ideal motor, gains beside a coupled law ("" if it has it)."""
    entry = SETTINGS.get(name)
    discrete, pid, armature = run_traits(settings)
    if entry is None or entry.present.holds(discrete, pid, armature):
        return ""
    if entry.present is Presence.DISCRETE:
        return (
            f"{name} varies a discrete controller's, but {what}'s is continuous: give it "
            "mode = discrete and a rate"
        )
    if entry.present is Presence.PID:
        return (
            f"varying {name} works on the independent-joint PID's gains K_i, K_p, K_d; "
            f"{what}'s are CoupledGains: run them with simulate (or a batch without "
            "per-variant gains)"
        )
    if entry.present is Presence.ARMATURE:
        return (
            f"{name} varies an armature motor's, but {what}'s motor is the ideal tau = K_m V: "
            "give it an armature"
        )
    return f"{name} varies the ideal motor's driver, but {what}'s motor is an armature"


def check_varied(names: Iterable[str], template: RunSettings) -> None:
    """Refuse a varied setting that the template has no such setting for (whatever its
    values): a rate beside a continuous controller, armature constants beside the ideal
    motor, gains beside a coupled law."""
    for name in names:
        if name in GAIN_NAMES:
            require_pid(template.controller.gains, "a batch with per-variant gains")
        reason = absent_reason(name, template, "the template")
        if reason:
            raise ParameterError(reason)


def with_settings(settings: RunSettings, values: Mapping[str, float]) -> RunSettings:
    """``settings`` with some `ROW_SETTINGS` changed by name (each checked as a single run
    checks it; ``trajectory_scale`` scales the settings' trajectory)."""
    unknown = sorted(set(values) - set(ROW_SETTINGS))
    if unknown:
        valid = ", ".join(ROW_SETTINGS)
        raise ParameterError(f"{unknown} are not settings a run varies; valid: {valid}")
    for name in values:
        reason = absent_reason(name, settings)
        if reason:
            raise ParameterError(reason)
    changed = dict(values)
    controller, motor = settings.controller, settings.motor
    sampling = controller.sampling and replaced(controller.sampling, changed)
    gains = controller.gains
    if isinstance(gains, PIDGains):
        gains = replaced(gains, changed)
    armature = motor.armature and replaced(motor.armature, changed)
    motor = replaced(dataclasses.replace(motor, armature=armature), changed)
    controller = replaced(dataclasses.replace(controller, gains=gains, sampling=sampling), changed)
    scale = SETTINGS["trajectory_scale"].check(changed.get("trajectory_scale", 1.0))
    trajectory = settings.trajectory if scale == 1.0 else Scaled(settings.trajectory, scale)
    return replaced(
        dataclasses.replace(settings, trajectory=trajectory, controller=controller, motor=motor),
        changed,
    )
