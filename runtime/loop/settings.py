"""The controller's and the motor's settings, each declared once, where it is held.

A setting is a field of the object that holds it, declared with `setting` the way
`.metrics.Metrics` declares its metrics: its flat name (one name in the command line,
TOML, Python, sweeps and the environments), unit, rule, default, whether a batch row
may vary it, whether the loop step reads it as a constant of its name, the value the
ideal step assumes, its report label and its help. Everything else is read from the
declarations (`declared`):

- the checks (`check_declared`: one rule, one message, for a value and a column);
- the loop's constants (`.structure.LoopStructure.constants`) and the ideal step's
  specialisation (`.structure.needs_general`);
- the flat names a run has and the values of a run by them (``..sim.setup.settings``),
  ``RunSpec``'s fields and the command line's options (``..sim.run_spec``);
- the C export's PID settings, the report's settings table, the environments' options.

The objects: `PIDGains` or `CoupledGains`, `Sampling` (a discrete controller's rate,
derivative filter and sensing: a continuous controller has none), `Controller`,
`Armature` and `Motor`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import MISSING, dataclass, field
from enum import StrEnum
from functools import cache
from typing import Any

import numpy as np

from ..choices import ControllerMode, Feedforward, parse_choice
from ..errors import ParameterError

#: The paper's motor constant K_m, N m / V (derive/CONVENTIONS.md section 5).
PAPER_MOTOR_CONSTANT = 0.99
#: The longest delay the discrete step carries, controller periods: its state holds the
#: voltages computed but not yet applied.
MAX_DELAY_SAMPLES = 4


class Rule(StrEnum):
    """What a numeric setting must be (the value is the message's words)."""

    POSITIVE = "a positive finite number"
    NONNEGATIVE = "a finite number >= 0"
    FINITE = "a finite number"
    LIMIT = "positive (inf: no limit)"
    COUNTS = "a whole number >= 2"
    DELAY = f"a whole number from 0 to {MAX_DELAY_SAMPLES}"
    UNIT_INTERVAL = "a finite number from 0 to 1"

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
            if self is Rule.UNIT_INTERVAL:
                return np.isfinite(v) & (v >= 0) & (v <= 1)
            return v > 0  # LIMIT: inf allowed, NaN not

    def c_check(self, value: str) -> str:
        """The rule as a C99 condition on the expression ``value`` (``isfinite`` of math.h)."""
        finite = f"isfinite({value})"
        return {
            Rule.POSITIVE: f"{finite} && {value} > 0.0",
            Rule.NONNEGATIVE: f"{finite} && {value} >= 0.0",
            Rule.FINITE: finite,
            Rule.LIMIT: f"{value} > 0.0",
            Rule.UNIT_INTERVAL: f"{value} >= 0.0 && {value} <= 1.0",
        }[self]


def shown(value: Any) -> str:
    """A value as a message quotes it: ``inf``, not ``np.float64(inf)``; ``300``, not
    ``300.0`` (every digit of the others)."""
    if isinstance(value, np.generic):
        value = value.item()
    text = repr(value)
    return text[:-2] if isinstance(value, float) and text.endswith(".0") else text


class Presence(StrEnum):
    """Which runs have a setting (and, for a loop constant, which loop steps read it)."""

    ALWAYS = "always"
    DISCRETE = "discrete"  # a sampled controller's (`Sampling`)
    PID = "pid"  # the independent-joint PID's gains
    IDEAL_MOTOR = "ideal motor"  # tau = K_m V
    ARMATURE = "armature"  # the armature motor's

    def holds(self, discrete: bool, pid: bool, armature: bool) -> bool:
        """Whether a run (or a loop structure) of these traits has it."""
        return {
            Presence.ALWAYS: True,
            Presence.DISCRETE: discrete,
            Presence.PID: pid,
            Presence.IDEAL_MOTOR: not armature,
            Presence.ARMATURE: armature,
        }[self]


@dataclass(frozen=True)
class Setting:
    """One numeric setting, by its flat name: its unit and rule, and what it is to a run.

    Attributes
    ----------
    name : str
        As every entry point spells it (snake case).
    unit : str
    rule : Rule
    row : bool
        A batch (a sweep's row) may vary it.
    present : Presence
        Which runs have it.
    constant : Presence or None
        Which loop steps read it as a constant of its name (None: none does).
    ideal : float or None
        The value the ideal step assumes (`.structure.LoopStructure.ideal`): another
        makes a run need the general step. None: the ideal step reads it too.
    absent : float or None
        The loop constant of a value of None ("not there": an encoder's 0).
    optional : bool
        None is a value: "not there" (no encoder) or "the default elsewhere" (a duration).
    whole : bool
        A whole number (an int in the objects).
    label : str
        Its row of the report's settings table ("": none).
    why : str
        Why the rule is what it is, where the rule's words do not say it (the message's).
    """

    name: str
    unit: str
    rule: Rule
    row: bool = True
    present: Presence = Presence.ALWAYS
    constant: Presence | None = None
    ideal: float | None = None
    absent: float | None = None
    optional: bool = False
    whole: bool = False
    label: str = ""
    why: str = ""

    def message(self, value: Any) -> str:
        """What is wrong with ``value``."""
        unit = f" {self.unit}" if self.unit and self.unit != "-" else ""
        because = f" ({self.why})" if self.why else ""
        return f"{self.name} = {shown(value)}{unit} must be {self.rule.value}{because}"

    def check(self, value: Any) -> float:
        """``value`` as a float, or a `ParameterError` naming it and the rule."""
        number = isinstance(value, int | float | np.integer | np.floating)
        if isinstance(value, bool | np.bool_) or not number or not self.rule.valid(value):
            raise ParameterError(self.message(value))
        return float(value)

    def checked(self, value: Any) -> Any:
        """``value`` as the object holds it: checked, an int if `whole`, None kept where
        None means "not there" (`absent`)."""
        if value is None and self.optional:
            return None
        number = self.check(value)
        return int(number) if self.whole else number

    def valid(self, column: np.ndarray) -> np.ndarray:
        """Which rows of ``column`` meet the rule (the same rule as `check`)."""
        return self.rule.valid(column)


@dataclass(frozen=True)
class Declared:
    """A field that holds settings: one (a number) or several (a tuple of numbers).

    Attributes
    ----------
    field : str
        The field's name in its object (for one setting, the setting's name).
    settings : tuple of Setting
        What it holds, in its order.
    default : object
        The field's default (`dataclasses.MISSING`: none, it must be given).
    help : str
        The command line's help (units in it).
    metavar : str or tuple of str or None
        The command line's metavar; a tuple names a vector's entries (``--setpoint-weights
        B C``).
    words : str or None
        How the default reads in the help where its value does not say it.
    discrete_because : str
        A sampling setting's reason to be refused beside a continuous controller.
    """

    field: str
    settings: tuple[Setting, ...]
    default: Any
    help: str
    metavar: str | tuple[str, ...] | None = None
    words: str | None = None
    discrete_because: str = ""

    @property
    def vector(self) -> bool:
        return isinstance(self.metavar, tuple)


def setting(
    default: Any,
    unit: str,
    rule: Rule,
    help: str,
    *,
    names: tuple[str, ...] = (),
    metavar: str | tuple[str, ...] | None = None,
    words: str | None = None,
    label: str | tuple[str, ...] = "",
    row: bool = True,
    present: Presence = Presence.ALWAYS,
    constant: Presence | bool | None = True,
    ideal: float | None = None,
    absent: float | None = None,
    whole: bool = False,
    discrete_because: str = "",
    why: str = "",
) -> Any:
    """A dataclass field declared as a setting (see `Setting` and `Declared`): one setting
    named as the field, or, with ``names``, a tuple of settings of those names sharing the
    unit and the rule (``metavar`` then names the entries). ``constant`` True: the loop
    reads it wherever the run has it (``present``); False: never. ``why``: the reason for
    the rule a bad value's message gives."""
    reads = present if constant is True else (None if constant is False else constant)
    labels = label if isinstance(label, tuple) else (label,) * max(1, len(names))
    entries = tuple(
        Setting(
            name, unit, rule, row, present, reads, ideal, absent, default is None, whole, text, why
        )
        for name, text in zip(names or ("",), labels, strict=True)
    )
    meta = {"help": help, "metavar": metavar, "words": words, "discrete_because": discrete_because,
            "settings": entries}  # fmt: skip
    options: dict[str, Any] = {"metadata": {"setting": meta}}
    if default is not MISSING:
        options["default"] = default
    return field(**options)


def declared(cls: type) -> tuple[Declared, ...]:
    """The setting fields of dataclass ``cls``, in field order."""
    return _declared(cls)


@cache  # (read on every run: a class's fields do not change)
def _declared(cls: Any) -> tuple[Declared, ...]:
    found = []
    for f in dataclasses.fields(cls):
        meta = f.metadata.get("setting")
        if meta is None:
            continue
        entries = meta["settings"]
        if entries[0].name == "":  # one setting, named as its field
            entries = (dataclasses.replace(entries[0], name=f.name),)
        found.append(
            Declared(f.name, entries, f.default, meta["help"], meta["metavar"], meta["words"],
                     meta["discrete_because"])
        )  # fmt: skip
    return tuple(found)


@dataclass(frozen=True)
class Option:
    """A field that holds a setting that is not a number to check by a rule: a choice
    (`..choices`), a switch, a seed.

    Attributes
    ----------
    field : str
    default : object
    help, metavar, words, label : as `Declared`'s and `Setting`'s.
    """

    field: str
    default: Any
    help: str
    metavar: str | None = None
    words: str | None = None
    label: str = ""

    @property
    def choices(self) -> type[StrEnum] | None:
        """The choice's enum, for a field whose default is a member of one."""
        return type(self.default) if isinstance(self.default, StrEnum) else None


def option(
    default: Any, help: str, *, metavar: str | None = None, words: str | None = None,
    label: str = "",
) -> Any:  # fmt: skip
    """A dataclass field declared as an `Option`."""
    meta = {"help": help, "metavar": metavar, "words": words, "label": label}
    return field(default=default, metadata={"option": meta})


def options(cls: type) -> tuple[Option, ...]:
    """The option fields of dataclass ``cls``, in field order."""
    return _options(cls)


@cache
def _options(cls: Any) -> tuple[Option, ...]:
    return tuple(
        Option(f.name, f.default, **f.metadata["option"])
        for f in dataclasses.fields(cls)
        if "option" in f.metadata
    )


def as_field(declaration: Declared, default: Any = MISSING) -> Any:
    """A dataclass field of ``declaration`` (another holder's, or one no object holds),
    with its default or ``default``."""
    meta = {"help": declaration.help, "metavar": declaration.metavar,
            "words": declaration.words, "discrete_because": declaration.discrete_because,
            "settings": declaration.settings}  # fmt: skip
    value = declaration.default if default is MISSING else default
    return field(default=value, metadata={"setting": meta})


def check_declared(holder: Any) -> None:
    """Check and normalise every setting field of the dataclass ``holder`` in place (by
    each setting's rule; a tuple to its count of numbers), or a `ParameterError`."""
    for declaration in declared(type(holder)):
        value = getattr(holder, declaration.field)
        if declaration.vector:
            count = len(declaration.settings)
            if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != count:
                raise ParameterError(f"{declaration.field} = {value!r} must be {count} numbers")
            value = tuple(s.checked(v) for s, v in zip(declaration.settings, value, strict=True))
        else:
            value = declaration.settings[0].checked(value)
        object.__setattr__(holder, declaration.field, value)


def flat(holder: Any) -> Iterator[tuple[Setting, Any]]:
    """Each setting of ``holder``'s setting fields with its value (None: not there)."""
    for declaration in declared(type(holder)):
        value = getattr(holder, declaration.field)
        values = value if declaration.vector else (value,)
        yield from zip(declaration.settings, values, strict=True)


def replaced(holder: Any, values: dict[str, Any]) -> Any:
    """``holder`` with the settings of ``values`` (by flat name) changed, checked again."""
    changes = {}
    for declaration in declared(type(holder)):
        names = [s.name for s in declaration.settings]
        if not any(name in values for name in names):
            continue
        now = getattr(holder, declaration.field)
        entries = list(now) if declaration.vector else [now]
        entries = [values.get(name, entry) for name, entry in zip(names, entries, strict=True)]
        changes[declaration.field] = tuple(entries) if declaration.vector else entries[0]
    return dataclasses.replace(holder, **changes) if changes else holder


@dataclass(frozen=True)
class PIDGains:
    """Independent-joint PID gains, V/(rad s), V/rad, V s/rad."""

    K_i: float = setting(MISSING, "V/(rad s)", Rule.NONNEGATIVE, "integral gain",
                         present=Presence.PID)  # fmt: skip
    K_p: float = setting(MISSING, "V/rad", Rule.NONNEGATIVE, "proportional gain",
                         present=Presence.PID)  # fmt: skip
    K_d: float = setting(MISSING, "V s/rad", Rule.NONNEGATIVE, "derivative gain",
                         present=Presence.PID)  # fmt: skip

    def __post_init__(self) -> None:
        check_declared(self)

    def as_array(self) -> np.ndarray:
        """(K_i, K_p, K_d), shape (3,)."""
        return np.array([self.K_i, self.K_p, self.K_d])

    def record(self) -> dict[str, float]:
        """The gains as plain JSON values."""
        return {"K_i": self.K_i, "K_p": self.K_p, "K_d": self.K_d}


#: The independent-joint PID's gains, in their order, and the unit of each (the
#: controller's output is a voltage; a coupled law's entries have the same units).
GAIN_NAMES = tuple(s.name for d in declared(PIDGains) for s in d.settings)
GAIN_UNITS = {s.name: s.unit for d in declared(PIDGains) for s in d.settings}

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class CoupledGains:
    """A multivariable PID: V = G_i int(e) + G_p e + G_d e_dot, each G a 3 x 3 matrix.

    Row j gives motor j's voltage from every limb's error, so a limb's motor
    answers the others' errors too (``..sim.design.coupled_lqr.coupled_lqr`` designs them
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


_DISCRETE: dict[str, Any] = {
    "present": Presence.DISCRETE
}  # (a sampling's settings are a discrete run's)


@dataclass(frozen=True)
class Sampling:
    """A discrete controller's sampling: its rate, derivative filter and sensing.

    A continuous controller has none (`Controller.sampling` is None): it reads the exact
    angle at once and differentiates exactly.

    Parameters
    ----------
    rate : float, Hz
        The sample rate; 1/rate must be a whole number of simulation steps.
    derivative_filter : float, s
        Time constant T_f of the derivative filter (0: a plain backward difference).
    encoder_counts : int, optional
        The controller reads each angle from an encoder of this many counts per
        revolution, round(theta1 N / (2 pi)) 2 pi / N (None: the angle as it is).
    noise_std : float, rad
        Gaussian noise on each measured angle (before the encoder rounds it), one
        independent draw per joint and sample (``..sim.execution.noise``; the run's seed
        picks them).
    delay_samples : int
        Whole controller periods between a measurement and the voltage it produces
        reaching the motor (0: at once, the zero-order hold), at most `MAX_DELAY_SAMPLES`.

    The discrete PID differentiates the measured angles (a filtered backward difference
    of the measured error): a real controller has no tachometer.
    """

    rate: float = setting(
        MISSING, "Hz", Rule.POSITIVE, "the discrete controller's rate, Hz", metavar="HZ",
        words="", label="rate", constant=False, discrete_because="the continuous PID has no rate",
        **_DISCRETE,
    )  # fmt: skip
    derivative_filter: float = setting(
        0.0, "s", Rule.NONNEGATIVE,
        "the discrete derivative's filter time constant, s (0: a difference)", metavar="T_F",
        words="0 in discrete mode", label="derivative filter T_f",
        discrete_because="the continuous PID differentiates exactly", **_DISCRETE,
    )  # fmt: skip
    encoder_counts: int | None = setting(
        None, "counts/rev", Rule.COUNTS,
        "discrete: the controller reads encoders of N counts per revolution", metavar="N",
        words="none (the exact angle)", label="encoder", ideal=0, absent=0, whole=True,
        discrete_because="the continuous PID reads the exact angle at once", **_DISCRETE,
    )  # fmt: skip
    noise_std: float = setting(
        0.0, "rad", Rule.NONNEGATIVE, "discrete: Gaussian noise on each measured angle, rad",
        metavar="RAD", label="measurement noise", ideal=0.0,
        discrete_because="the continuous PID reads the exact angle at once", **_DISCRETE,
    )  # fmt: skip
    delay_samples: int = setting(
        0, "periods", Rule.DELAY,
        "discrete: controller periods from a measurement to its voltage at the motor",
        metavar="K", label="delay", ideal=0, whole=True,
        discrete_because="the continuous PID reads the exact angle at once", **_DISCRETE,
    )  # fmt: skip

    def __post_init__(self) -> None:
        check_declared(self)


@dataclass(frozen=True)
class Controller:
    """PID on theta1: independent per joint (the paper's), or coupled across the joints.

    Parameters
    ----------
    gains : PIDGains or CoupledGains
    sampling : Sampling, optional
        A discrete controller's (zero-order hold, filtered derivative, sensing); None:
        the paper's continuous PID.
    voltage_limit : float, V
        Saturation of the motor voltage (inf: none); the integrator stops while
        saturated (anti-windup).
    setpoint_weights : tuple of 2 float
        A 2-DOF PID's weights of the reference, b in the P term and c in the D term:
        V = K_i int(r - y) + K_p (b r - y) + K_d (c r_dot - y_dot), each in [0, 1]; (1, 1)
        is the plain PID, c = 0 differentiates the measurement alone (no derivative kick).
    feedforward : Feedforward or {"none", "gravity", "computed-torque"}
        Voltage added from the generated inverse dynamics of the reference.
    """

    gains: PIDGains | CoupledGains
    sampling: Sampling | None = None
    voltage_limit: float = setting(
        math.inf, "V", Rule.LIMIT, "motor voltage limit, V", metavar="V", words="none",
        label="voltage limit",
    )  # fmt: skip
    setpoint_weights: tuple[float, float] = setting(
        (1.0, 1.0), "-", Rule.UNIT_INTERVAL,
        "2-DOF PID: the reference's weight in the P term (b) and in the D term (c; 0: "
        "derivative on the measurement)", names=("setpoint_weight_p", "setpoint_weight_d"),
        metavar=("B", "C"), label=("setpoint weight b (P)", "setpoint weight c (D)"), ideal=1.0,
        why="a weight above 1 overshoots by construction; 0 to 1 is the literature's range",
    )  # fmt: skip
    feedforward: Feedforward = option(  # noqa: RUF009 (a field: its default is the member)
        Feedforward.NONE, "voltage from the generated inverse dynamics", label="feedforward"
    )

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "feedforward", parse_choice(Feedforward, "feedforward", self.feedforward)
        )
        if not isinstance(self.gains, PIDGains | CoupledGains):
            hint = " (an LQRTuning: pass its .gains)" if hasattr(self.gains, "gains") else ""
            raise ParameterError(
                f"gains = {type(self.gains).__name__}{hint}: a Controller takes PIDGains(K_i, "
                "K_p, K_d) or CoupledGains(G_i, G_p, G_d)"
            )
        if not isinstance(self.sampling, Sampling | None):
            raise ParameterError(
                f"sampling = {type(self.sampling).__name__}: a Controller takes a Sampling(rate, "
                "...) for a discrete controller, or None for the continuous one"
            )
        check_declared(self)

    @property
    def mode(self) -> ControllerMode:
        """Discrete where the controller samples, else continuous."""
        return ControllerMode.CONTINUOUS if self.sampling is None else ControllerMode.DISCRETE

    @property
    def coupled(self) -> bool:
        """True for `CoupledGains` (a loop structure of its own)."""
        return isinstance(self.gains, CoupledGains)


_ARMATURE: dict[str, Any] = {"present": Presence.ARMATURE}


@dataclass(frozen=True)
class Armature:
    """DC motor armature: resistance (ohm), inductance (H), K_t (N m/A), K_b (V s/rad)."""

    R: float = setting(MISSING, "ohm", Rule.POSITIVE, "armature resistance",
                       names=("armature_R",), label="armature R", **_ARMATURE)  # fmt: skip
    L: float = setting(MISSING, "H", Rule.POSITIVE, "armature inductance",
                       names=("armature_L",), label="armature L", **_ARMATURE)  # fmt: skip
    K_t: float = setting(MISSING, "N m/A", Rule.POSITIVE, "torque constant",
                         names=("armature_K_t",), label="armature K_t", **_ARMATURE)  # fmt: skip
    K_b: float = setting(MISSING, "V s/rad", Rule.POSITIVE, "back-EMF constant",
                         names=("armature_K_b",), label="armature K_b", **_ARMATURE)  # fmt: skip

    def __post_init__(self) -> None:
        check_declared(self)

    def values(self) -> dict[str, float]:
        """The constants by their setting names (``armature_R``, ...)."""
        return {s.name: value for s, value in flat(self)}


#: The armature's constants by their setting names, in order.
ARMATURE_NAMES = tuple(s.name for d in declared(Armature) for s in d.settings)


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

    K_m: float = setting(
        PAPER_MOTOR_CONSTANT, "N m/V", Rule.POSITIVE, "motor constant, N m/V", label="K_m",
        constant=Presence.IDEAL_MOTOR,
    )  # fmt: skip
    armature: Armature | None = None
    torque_limit: float = setting(
        math.inf, "N m", Rule.LIMIT, "the ideal motor's driver: torque limit, N m",
        metavar="N_M", label="driver torque limit", present=Presence.IDEAL_MOTOR,
        ideal=math.inf,
    )  # fmt: skip
    current_limit: float = setting(
        math.inf, "A", Rule.LIMIT, "the armature's driver: current limit, A (with --armature)",
        metavar="A", label="driver current limit", present=Presence.ARMATURE, ideal=math.inf,
    )  # fmt: skip

    def __post_init__(self) -> None:
        if not isinstance(self.armature, Armature | None):
            raise ParameterError(
                f"armature = {type(self.armature).__name__} ({self.armature!r}): an Armature or "
                "None"
            )
        check_declared(self)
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


#: The objects that hold a controller's and a motor's settings, in the order the loop's
#: constants take them (`.structure.LoopStructure.constants`).
CONTROLLER_HOLDERS = (PIDGains, Controller, Motor, Armature)
#: Every loop setting by its flat name (the controller's, the sampling's, the motor's).
LOOP_SETTINGS: dict[str, Setting] = {
    s.name: s
    for holder in (*CONTROLLER_HOLDERS, Sampling)
    for d in declared(holder)
    for s in d.settings
}
#: The discrete controller's sensing among them: the settings the ideal step assumes.
SENSING_NAMES = tuple(s.name for d in declared(Sampling) for s in d.settings if s.ideal is not None)
