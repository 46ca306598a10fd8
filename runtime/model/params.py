"""Robot parameters: the `Params` value, its TOML file format and the presets.

Every quantity is SI (m, kg, kg m^2, rad, m/s^2); names follow derive/CONVENTIONS.md
(section 1).
`PARAM_NAMES` fixes the order of the flat parameter vector that every generated
function takes as its ``params`` input. It is declared here, once; the
derivation builds its SymPy symbols from it and the manifest records it.

TOML format (see FILES.md, "Parameter files")::

    name = "my-robot"            # optional label
    [geometry]                   # lengths in m, angles in deg; each length a number
    a = 0.2032                   # (the three limbs) or a list of three (limb by limb)
                                 # a: input link A_iB_i
    b = 0.2540                   # parallelogram long side B_iC_i
    d = 0.0159                   # parallelogram offset at B_i
    e = 0.0159                   # parallelogram offset at C_i
    r = 0.127                    # base radius
    h = 0.127                    # platform radius
    s = 0.0                      # A_i offset along y_i (optional, default 0)
    f = 0.0                      # C_i offset along y_i (optional, default 0)
    phi_deg = [0.0, 120.0, 240.0]
    zero_offset_deg = 0.0        # optional: limb i's encoder reads theta1_i - zero_offset_i
    [mass]                       # optional as a whole: kinematics only without it
    m_a = 0.184                  # kg, input link (uniform rod)
    m_b = 0.085                  # kg, one parallelogram rod
    m_p = 0.413                  # kg, platform
    I_m = 0.00434                # kg m^2, rotor inertia
    [environment]                # optional
    gravity = [0.0, 0.0, -9.81]  # m/s^2, base frame
    [friction]                   # optional (none: frictionless joints); each entry a
    viscous = 0.003              # number (the three joints) or a list of three.
    coulomb = 0.02               # N m s/rad, N m
    static = 0.03                # N m, >= coulomb (default = coulomb: no Stribeck hump)
    stribeck_velocity = 0.05     # rad/s (default 0.1)
    smoothing_velocity = 0.01    # rad/s, the smooth sign's width (default 0.01)

The friction law at each actuated joint (derive/CONVENTIONS.md section 4):
tau_f(w) = viscous w + tanh(w / smoothing_velocity) (coulomb + (static - coulomb)
exp(-(w / stribeck_velocity)^2)), w = theta1_dot, opposing the joint.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MissingDynamicsError, ParameterError
from ..fileio import read_toml, toml_string
from . import presets

#: The entries of the joint friction law, each per joint, with their units and bounds
#: ("pos" > 0, "nonneg" >= 0): in the parameter vector as <entry>_1, <entry>_2, <entry>_3.
FRICTION_KEYS: dict[str, tuple[str, str]] = {
    "viscous": ("N m s/rad", "nonneg"),
    "coulomb": ("N m", "nonneg"),
    "static": ("N m", "nonneg"),
    "stribeck_velocity": ("rad/s", "pos"),
    "smoothing_velocity": ("rad/s", "pos"),
}
#: The friction law's velocities where a parameter file gives none, rad/s.
DEFAULT_STRIBECK_VELOCITY = 0.1
DEFAULT_SMOOTHING_VELOCITY = 0.01
#: The dry friction's keys: every linearisation leaves them out (at rest the smooth sign's
#: slope, coulomb / smoothing_velocity, is a device of the model, not damping a joint has;
#: derive/CONVENTIONS.md, "Dry friction in a linearisation").
DRY_FRICTION_KEYS = ("coulomb", "static")
#: The friction entries of the parameter vector, in order.
FRICTION_NAMES: tuple[str, ...] = tuple(f"{key}_{i}" for key in FRICTION_KEYS for i in (1, 2, 3))

#: The lengths of the architecture's drawing, each per limb, with their units and bounds
#: ("pos" > 0, "nonneg" >= 0, None any real): in the parameter vector as <key>_1, <key>_2,
#: <key>_3 (limb i's).
LENGTH_KEYS: dict[str, tuple[str, str | None]] = {
    "a": ("m", "pos"),
    "b": ("m", "pos"),
    "d": ("m", "nonneg"),
    "e": ("m", "nonneg"),
    "r": ("m", "nonneg"),
    "h": ("m", "nonneg"),
    "s": ("m", None),
    "f": ("m", None),
}
#: Pairs of lengths the model sees only together, with the combination it sees: a limb's
#: offsets through their sum (L = d + e + b sin theta3, the torus), its radii and its
#: y offsets through their differences (c_i = Rz(phi_i)^T p + (h - r, f - s, 0)). Across
#: the limbs one more: moving every limb's (h_i - r_i, f_i - s_i) by -Rz(phi_i)^T delta is
#: moving p by delta (in the base plane), unseen wherever p itself is fitted (identify's
#: segment states; a calibration that fits the tracker's frame).
LENGTH_COMBINATIONS: dict[tuple[str, str], str] = {
    ("d", "e"): "d + e", ("r", "h"): "h - r", ("s", "f"): "f - s",
}  # fmt: skip


def check_length_pairs(names: Any, option: str) -> None:
    """Refuse both lengths of a pair the model sees only together (`LENGTH_COMBINATIONS`)
    for one limb, each given as its key (the three limbs) or per limb: no data can
    separate them. ``option`` names where the names came from (``--estimate``)."""
    for (first, second), combination in LENGTH_COMBINATIONS.items():
        for i in (1, 2, 3):
            given = [
                next((n for n in (key, f"{key}_{i}") if n in names), None)
                for key in (first, second)
            ]
            if None not in given:
                raise ParameterError(
                    f"{option} {given[0]} {given[1]}: the model sees limb {i}'s {first} and "
                    f"{second} only through {combination} (derive/CONVENTIONS.md sections 2 "
                    f"and 3), so no data separates them: estimate one and hold the other"
                )


#: The lengths of the parameter vector (m), in order: limb by limb, key by key.
LENGTH_NAMES: tuple[str, ...] = tuple(f"{key}_{i}" for key in LENGTH_KEYS for i in (1, 2, 3))
#: Each limb's encoder zero, rad (`Params.zero_offset`), by limb: in the parameter vector,
#: read by the loop's encoders (derive/CONVENTIONS.md section 5), no model function.
ZERO_OFFSET_NAMES = ("zero_offset_1", "zero_offset_2", "zero_offset_3")
#: The largest encoder zero a parameter file may give, rad: one further than half a turn
#: from the joint's zero is the same mark as one within it.
MAX_ZERO_OFFSET = math.pi

_MASS_KEYS = {
    "m_a": ("kg", "pos"),
    "m_b": ("kg", "pos"),
    "m_p": ("kg", "pos"),
    "I_m": ("kg m^2", "nonneg"),
}
#: The masses of the parameter vector, in order.
MASS_NAMES: tuple[str, ...] = tuple(_MASS_KEYS)

#: Order of the flat parameter vector passed to every generated function.
#: Limb i's angle phi_i enters as the unit vector (cos phi_i, sin phi_i): the
#: generated code then needs no trigonometry of parameters at each call.
PARAM_NAMES: tuple[str, ...] = (
    *LENGTH_NAMES,
    "cos_phi_1", "sin_phi_1", "cos_phi_2", "sin_phi_2", "cos_phi_3", "sin_phi_3",
    *ZERO_OFFSET_NAMES,
    *MASS_NAMES,
    "g_x", "g_y", "g_z",
    *FRICTION_NAMES,
)  # fmt: skip

_GEOMETRY_OPTIONAL = {"s": 0.0, "f": 0.0}
#: Longest length a parameter file may give, m: anything longer is taken for a unit
#: mistake (lengths in mm) rather than a robot.
MAX_LENGTH = 5.0
_DEFAULT_GRAVITY = (0.0, 0.0, -9.81)

#: SI unit of every numeric `Params` field (phi is stored in rad); a parameter-vector
#: entry's is its `field_key`'s.
FIELD_UNITS: dict[str, str] = {
    **{key: unit for key, (unit, _) in LENGTH_KEYS.items()},
    "phi": "rad",
    "zero_offset": "rad",
    **{key: unit for key, (unit, _) in _MASS_KEYS.items()},
    "gravity": "m/s^2",
}
#: The unit of each friction entry: for the three joints (``viscous``) or one (``viscous_2``).
FRICTION_UNITS: dict[str, str] = {
    name: unit
    for key, (unit, _) in FRICTION_KEYS.items()
    for name in (key, f"{key}_1", f"{key}_2", f"{key}_3")
}
#: The lower bound of each length, mass and friction key: "pos" (> 0), "nonneg" (>= 0) or
#: None (any real), as a parameter file is checked.
FIELD_BOUNDS: dict[str, str | None] = {
    key: bound for table in (LENGTH_KEYS, _MASS_KEYS, FRICTION_KEYS)
    for key, (_, bound) in table.items()
} | {"zero_offset": None}  # fmt: skip
_TOP_LEVEL_KEYS = ("name", "geometry", "mass", "environment", "friction")


def field_key(name: str) -> str:
    """The parameter file's key of a parameter-vector entry or friction name, as
    `FIELD_UNITS` and `FIELD_BOUNDS` hold it: a joint's friction entry, a limb's length or
    encoder zero its key (``viscous_2`` -> ``viscous``, ``b_2`` -> ``b``, ``zero_offset_2``
    -> ``zero_offset``), a gravity component ``gravity``, else ``name``."""
    if name in FRICTION_NAMES or name in LENGTH_NAMES or name in ZERO_OFFSET_NAMES:
        return name.rsplit("_", 1)[0]
    return "gravity" if name in ("g_x", "g_y", "g_z") else name


#: The entries of the parameter vector the kinematics reads (lengths and limb angles): what
#: a reference without feedforward depends on (the model's angles: not the encoders' zeros).
KINEMATIC_ENTRIES: tuple[int, ...] = tuple(
    k
    for k, name in enumerate(PARAM_NAMES)
    if name not in (*MASS_NAMES, *FRICTION_NAMES, *ZERO_OFFSET_NAMES) and not name.startswith("g_")
)

PRESET_NAMES: tuple[str, ...] = ("maryland", "maryland-zero-offset", "falcon")
#: The robot of the paper: what every command uses unless told otherwise.
DEFAULT_PRESET = "maryland"
#: The platform position of the check values (derive/CONVENTIONS.md section 2), m.
CHECK_POSE = (0.0, 0.0, 0.35)


Triple = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class Friction:
    """Friction at each actuated joint: the torque tau_f(theta1_dot) opposing it (N m).

    tau_f(w) = viscous w + tanh(w / smoothing_velocity) (coulomb + (static - coulomb)
    exp(-(w / stribeck_velocity)^2)); derive/CONVENTIONS.md section 4. Each field is
    one value per joint (a number is taken for all three); the default is none.

    Parameters
    ----------
    viscous : float or 3 floats, N m s/rad
    coulomb : float or 3 floats, N m
        The dry friction at speed (well above the Stribeck velocity).
    static : float or 3 floats or None, N m
        The breakaway torque, >= coulomb; None: equal to coulomb (no Stribeck hump).
    stribeck_velocity : float or 3 floats, rad/s
        How fast the static torque falls to the Coulomb one.
    smoothing_velocity : float or 3 floats, rad/s
        The width of the smooth sign (tanh) that replaces sign(w).
    """

    viscous: Triple = (0.0, 0.0, 0.0)
    coulomb: Triple = (0.0, 0.0, 0.0)
    static: Triple | None = None
    stribeck_velocity: Triple = (DEFAULT_STRIBECK_VELOCITY,) * 3
    smoothing_velocity: Triple = (DEFAULT_SMOOTHING_VELOCITY,) * 3

    def __post_init__(self) -> None:
        for key, (unit, bound) in FRICTION_KEYS.items():
            value = getattr(self, key)
            if value is None:
                continue
            name = f"friction.{key}"
            if isinstance(value, list | tuple):
                triple = _triple(name, value, unit, "joint")
                for i, component in enumerate(triple):
                    _check_number(f"{name} at joint {i + 1}", component, unit, bound)
            else:  # one number for the three joints
                _check_number(name, value, unit, bound)
                triple = (float(value),) * 3
            object.__setattr__(self, key, triple)
        for i, (static, coulomb) in enumerate(zip(self.breakaway, self.coulomb, strict=True)):
            if static < coulomb:
                raise ParameterError(
                    f"friction.static = {static!r} N m at joint {i + 1} must be >= "
                    f"friction.coulomb = {coulomb!r} N m (breakaway is at least sliding)"
                )

    @property
    def breakaway(self) -> Triple:
        """The static torque per joint, N m (the Coulomb one where none was given)."""
        return self.coulomb if self.static is None else self.static

    @property
    def is_zero(self) -> bool:
        """True for frictionless joints (every torque zero)."""
        return not any((*self.viscous, *self.coulomb, *self.breakaway))

    def linearised(self) -> Friction:
        """The friction a linearisation keeps: the viscous alone, `DRY_FRICTION_KEYS` zero
        (`.robot.Robot.linearised`, `without_dry_friction`)."""
        return dataclasses.replace(self, **{key: (0.0, 0.0, 0.0) for key in DRY_FRICTION_KEYS})

    def entries(self) -> dict[str, float]:
        """The parameter vector's friction entries by `FRICTION_NAMES`."""
        values = {**{key: getattr(self, key) for key in FRICTION_KEYS}, "static": self.breakaway}
        return {f"{key}_{i + 1}": values[key][i] for key in FRICTION_KEYS for i in range(3)}

    @classmethod
    def from_entries(cls, values: dict[str, float]) -> Friction:
        """The friction of a parameter vector's entries (a static equal to the Coulomb
        torque at every joint reads as None, as it was most likely written)."""
        triples: dict[str, tuple[float, ...] | None] = {
            key: tuple(values[f"{key}_{i}"] for i in (1, 2, 3)) for key in FRICTION_KEYS
        }
        if triples["static"] == triples["coulomb"]:
            triples["static"] = None
        return cls(**triples)  # type: ignore[arg-type]

    def to_toml(self) -> list[str]:
        """This friction as the lines of a [friction] table (a number where the joints
        agree)."""
        lines = ["[friction]  # N m s/rad, N m, rad/s"]
        for key in FRICTION_KEYS:
            value = getattr(self, key)
            if value is None:
                continue
            lines.append(f"{key} = {_toml_value(value)}")
        return lines


def _angle_of(cos_phi: float, sin_phi: float) -> float:
    """An angle whose cosine and sine are ``cos_phi`` and ``sin_phi`` to the last bit where
    one lies within a few ulps of atan2's or of it plus or minus 2 pi (so that a vector read
    back gives itself, and the run of a table's row computes with the row's own entries),
    else atan2's."""
    angle = math.atan2(sin_phi, cos_phi)
    for turn in (angle, angle + 2 * math.pi, angle - 2 * math.pi):
        up = down = turn
        for _ in range(8):
            for trial in (up, down):
                if math.cos(trial) == cos_phi and math.sin(trial) == sin_phi:
                    return trial
            up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
    return angle


@dataclasses.dataclass(frozen=True)
class Params:
    """Geometry, inertia and gravity of one robot, SI units.

    Each length is one value per limb, a tuple of three (a number is taken for all three,
    as a parameter file's is): a built robot's limbs differ.

    Parameters
    ----------
    a, b : float or 3 floats, m
        Input link length |A_iB_i| and parallelogram long side |B_iC_i|.
    d, e : float or 3 floats, m
        Parallelogram offsets at B_i and at C_i (0 for Tsai's geometry).
    r, h : float or 3 floats, m
        Base radius (A_i at r along x_i) and platform radius (C_i at h).
    s, f : float or 3 floats, m
        Offsets of A_i and of C_i along y_i (Stamper's parameterisation).
    phi : tuple of 3 float, rad
        Limb angles about the base z axis.
    zero_offset : float or 3 floats, rad
        Each limb's encoder zero: the encoder of limb i reads theta1_i - zero_offset_i
        (`readings`), theta1_i the model's angle (`true_angles` inverts it). Default 0.
        The model's functions take the model's angles; the loop's encoders read the
        angle less the zero, and the controller, knowing its robot's zeros, adds them back.
    m_a, m_b, m_p : float or None, kg
        Input link, one parallelogram rod, platform. ``None`` means unknown:
        the robot is then usable for kinematics only.
    I_m : float or None, kg m^2
        Rotor inertia of each actuator.
    gravity : tuple of 3 float, m/s^2
        Gravity vector in the base frame.
    friction : Friction
        The actuated joints' friction (default none).
    name : str
        A label for messages and plots.
    """

    a: Triple
    b: Triple
    d: Triple
    e: Triple
    r: Triple
    h: Triple
    s: Triple = (0.0, 0.0, 0.0)
    f: Triple = (0.0, 0.0, 0.0)
    phi: tuple[float, float, float] = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
    zero_offset: Triple = (0.0, 0.0, 0.0)
    m_a: float | None = None
    m_b: float | None = None
    m_p: float | None = None
    I_m: float | None = None
    gravity: tuple[float, float, float] = _DEFAULT_GRAVITY
    friction: Friction = dataclasses.field(default_factory=lambda: Friction())
    name: str = "custom"

    def __post_init__(self) -> None:
        for key, (unit, bound) in LENGTH_KEYS.items():
            lengths = _per_limb(f"geometry.{key}", getattr(self, key), unit, bound)
            object.__setattr__(self, key, lengths)
        for i, (b, d, e) in enumerate(zip(self.b, self.d, self.e, strict=True)):
            if b <= d + e:
                where = _of_limb((*self.b, *self.d, *self.e), i)  # any of them per limb
                raise ParameterError(
                    f"geometry.b = {b!r} m must exceed d + e = {d + e!r} m{where} "
                    "(the parallelogram side must be longer than its offsets)"
                )
        _check_vector("geometry.phi", self.phi, "rad", "limb")
        zero = _limbs("geometry.zero_offset", self.zero_offset, "rad")
        _check_vector("geometry.zero_offset", zero, "rad", "limb")
        for i, angle in enumerate(zero):
            if abs(angle) > MAX_ZERO_OFFSET:
                raise ParameterError(
                    f"geometry.zero_offset at limb {i + 1} = {angle!r} rad is more than half "
                    "a turn: give the same mark within +-180 deg"
                )
        object.__setattr__(self, "zero_offset", zero)
        _check_vector("environment.gravity", self.gravity, "m/s^2", "component")
        masses = [getattr(self, key) for key in _MASS_KEYS]
        if any(m is not None for m in masses):
            for key, (unit, bound) in _MASS_KEYS.items():
                value = getattr(self, key)
                if value is None:
                    raise ParameterError(
                        f"mass.{key} is missing: give all of {', '.join(_MASS_KEYS)} "
                        "or none of them (kinematics only)"
                    )
                _check_number(f"mass.{key}", value, unit, bound)
        if not isinstance(self.friction, Friction):
            raise ParameterError(f"friction = {self.friction!r} must be a Friction(...)")

    @property
    def has_dynamics(self) -> bool:
        """True when the masses and the rotor inertia are known."""
        return self.m_a is not None

    def readings(self, theta1: Any) -> np.ndarray:
        """What the encoders read at the model's angles ``theta1`` ((..., 3), rad):
        theta1 - `zero_offset`, rad."""
        return np.asarray(theta1, dtype=float) - np.array(self.zero_offset)

    def true_angles(self, readings: Any) -> np.ndarray:
        """The model's angles at the encoders' ``readings`` ((..., 3), rad): readings +
        `zero_offset`, rad (the inverse of `readings`)."""
        return np.asarray(readings, dtype=float) + np.array(self.zero_offset)

    def masses(self) -> tuple[float, float, float, float]:
        """(m_a, m_b, m_p, I_m) in kg, kg, kg, kg m^2.

        Raises
        ------
        MissingDynamicsError
            When this parameter set has no masses (e.g. the ``falcon`` preset).
        """
        if self.m_a is None or self.m_b is None or self.m_p is None or self.I_m is None:
            raise MissingDynamicsError(
                f"parameter set {self.name!r} has no masses (its [mass] table is missing): "
                "dynamics needs m_a, m_b, m_p (kg) and I_m (kg m^2); copy its TOML file and "
                "add a [mass] table"
            )
        return self.m_a, self.m_b, self.m_p, self.I_m

    def vector(self) -> np.ndarray:
        """The flat parameter vector in `PARAM_NAMES` order.

        Returns
        -------
        ndarray, shape (len(PARAM_NAMES),)
            Unknown masses are NaN, so a dynamics result computed from them is
            NaN rather than plausible-looking.
        """
        values = {"g_x": self.gravity[0], "g_y": self.gravity[1], "g_z": self.gravity[2]}
        values.update(self.friction.entries())
        for i, angle in enumerate(self.phi, start=1):
            values[f"cos_phi_{i}"], values[f"sin_phi_{i}"] = math.cos(angle), math.sin(angle)
        values.update(zip(ZERO_OFFSET_NAMES, self.zero_offset, strict=True))
        for key in LENGTH_KEYS:
            values.update({f"{key}_{i}": v for i, v in enumerate(getattr(self, key), start=1)})
        for key in _MASS_KEYS:
            value = getattr(self, key)
            values[key] = math.nan if value is None else value
        return np.array([values[name] for name in PARAM_NAMES], dtype=float)

    @classmethod
    def from_vector(cls, vector: np.ndarray, name: str = "custom") -> Params:
        """The parameter set of a flat vector in `PARAM_NAMES` order (validated).

        NaN masses mean unknown (kinematics only), as `vector` writes them.
        """
        values = dict(zip(PARAM_NAMES, (float(v) for v in vector), strict=True))
        phi = tuple(_angle_of(values[f"cos_phi_{i}"], values[f"sin_phi_{i}"]) for i in (1, 2, 3))
        lengths: dict[str, Any] = {
            key: (values[f"{key}_1"], values[f"{key}_2"], values[f"{key}_3"]) for key in LENGTH_KEYS
        }
        masses: dict[str, float | None] = {key: values[key] for key in _MASS_KEYS}
        if all(math.isnan(values[key]) for key in _MASS_KEYS):
            masses = dict.fromkeys(_MASS_KEYS)
        return cls(
            **lengths,
            phi=(phi[0], phi[1], phi[2]),
            zero_offset=(values["zero_offset_1"], values["zero_offset_2"], values["zero_offset_3"]),
            **masses,  # type: ignore[arg-type]
            gravity=(values["g_x"], values["g_y"], values["g_z"]),
            friction=Friction.from_entries(values),
            name=name,
        )

    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_toml(self) -> str:
        """This parameter set in the documented TOML format."""
        lines = [f"name = {toml_string(self.name)}", "", "[geometry]  # m, deg"]
        lines += [f"{key} = {_toml_value(getattr(self, key))}" for key in LENGTH_KEYS]
        # 12 significant digits: degrees -> rad -> degrees is not exact in binary.
        phi_deg = ", ".join(f"{math.degrees(x):.12g}" for x in self.phi)
        lines.append(f"phi_deg = [{phi_deg}]")
        if any(self.zero_offset):
            zero_deg = tuple(float(f"{math.degrees(x):.15g}") for x in self.zero_offset)
            lines.append(f"zero_offset_deg = {_toml_value(zero_deg)}")  # type: ignore[arg-type]
        if self.has_dynamics:
            lines += ["", "[mass]  # kg, kg m^2"]
            lines += [f"{key} = {getattr(self, key)!r}" for key in _MASS_KEYS]
        gravity = ", ".join(repr(x) for x in self.gravity)
        lines += ["", "[environment]  # m/s^2", f"gravity = [{gravity}]", ""]
        if self.friction != Friction():
            lines += [*self.friction.to_toml(), ""]
        return "\n".join(lines)

    @classmethod
    def from_toml(cls, path: str | Path) -> Params:
        """Load and validate a parameter file.

        Raises
        ------
        ParameterError
            Naming the file, the key, the value and the expected unit or range.
        """
        path = Path(path)
        data = read_toml(path, "parameter")
        try:
            return cls.from_mapping(data, default_name=path.stem)
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from exc

    @classmethod
    def from_toml_string(cls, text: str, default_name: str = "custom") -> Params:
        """Parse the documented TOML format from a string."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"not valid TOML: {exc}") from exc
        return cls.from_mapping(data, default_name=default_name)

    @classmethod
    def from_mapping(cls, data: dict[str, Any], default_name: str = "custom") -> Params:
        """Build from the nested mapping a TOML file parses to."""
        _reject_unknown("", data, _TOP_LEVEL_KEYS)
        geometry = _table(data, "geometry", required=True) or {}
        _reject_unknown("geometry.", geometry, (*LENGTH_KEYS, "phi_deg", "zero_offset_deg"))
        kwargs: dict[str, Any] = {}
        for key, (unit, _) in LENGTH_KEYS.items():
            if key in geometry:
                kwargs[key] = geometry[key]  # a number or three: `_per_limb` checks it
            elif key in _GEOMETRY_OPTIONAL:
                kwargs[key] = _GEOMETRY_OPTIONAL[key]
            else:
                raise ParameterError(f"geometry.{key} is missing (a length in {unit})")
        if "phi_deg" not in geometry:
            raise ParameterError("geometry.phi_deg is missing (three limb angles in deg)")
        kwargs["phi"] = tuple(
            math.radians(x) for x in _triple("geometry.phi_deg", geometry["phi_deg"], "deg", "limb")
        )
        if "zero_offset_deg" in geometry:
            degrees = _limbs("geometry.zero_offset_deg", geometry["zero_offset_deg"], "deg")
            kwargs["zero_offset"] = tuple(math.radians(x) for x in degrees)
        mass = _table(data, "mass", required=False)
        if mass is not None:
            _reject_unknown("mass.", mass, tuple(_MASS_KEYS))
            for key, (unit, _) in _MASS_KEYS.items():
                if key not in mass:
                    raise ParameterError(f"mass.{key} is missing (in {unit})")
                kwargs[key] = _number(f"mass.{key}", mass[key], unit)
        environment = _table(data, "environment", required=False)
        if environment is not None:
            _reject_unknown("environment.", environment, ("gravity",))
            if "gravity" in environment:
                kwargs["gravity"] = _triple("environment.gravity", environment["gravity"], "m/s^2")
        friction = _table(data, "friction", required=False)
        if friction is not None:
            _reject_unknown("friction.", friction, tuple(FRICTION_KEYS))
            kwargs["friction"] = Friction(**friction)
        name = data.get("name", default_name)
        if not isinstance(name, str):
            raise ParameterError(f"name = {name!r} must be a string")
        return cls(name=name, **kwargs)

    @classmethod
    def preset(cls, name: str) -> Params:
        """One of the shipped parameter sets, `PRESET_NAMES`."""
        if name not in PRESET_NAMES:
            raise ParameterError(
                f"unknown preset {name!r}; valid presets: {', '.join(PRESET_NAMES)}"
            )
        text = resources.files(presets).joinpath(f"{name}.toml").read_text()
        return cls.from_toml_string(text, default_name=name)


def _table(data: dict[str, Any], key: str, required: bool) -> dict[str, Any] | None:
    if key not in data:
        if required:
            raise ParameterError(f"[{key}] table is missing")
        return None
    value = data[key]
    if not isinstance(value, dict):
        raise ParameterError(f"{key} must be a table ([{key}]), got {value!r}")
    return value


def _reject_unknown(prefix: str, table: dict[str, Any], valid: tuple[str, ...]) -> None:
    for key in table:
        if key not in valid:
            raise ParameterError(
                f"unknown key {prefix}{key!s}; valid keys here: {', '.join(valid)}"
            )


def _number(key: str, value: Any, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{key} = {value!r} must be a number in {unit}")
    return float(value)


def _triple(key: str, value: Any, unit: str, part: str = "component") -> Triple:
    """Three numbers, each named by ``part`` and its number from 1 in a message (``limb``,
    ``joint``, ``component``)."""
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ParameterError(f"{key} = {value!r} must be a list of three numbers in {unit}")
    x, y, z = (_number(f"{key} at {part} {i + 1}", v, unit) for i, v in enumerate(value))
    return (x, y, z)


def _limbs(key: str, value: Any, unit: str) -> Triple:
    """One value per limb from a number (the three limbs) or a list of three."""
    if isinstance(value, list | tuple | np.ndarray):
        if len(value) != 3:
            raise ParameterError(
                f"{key} = {list(value)!r} must be a number (the three limbs) or a list of "
                f"three, limb by limb, in {unit}"
            )
        return _triple(key, list(value), unit, "limb")
    return (_number(key, value, unit),) * 3


def _per_limb(key: str, value: Any, unit: str, bound: str | None) -> Triple:
    """A length per limb (`_limbs`), each checked against ``bound`` and `MAX_LENGTH` (a
    length in mm is refused, saying so)."""
    triple = _limbs(key, value, unit)
    for i, length in enumerate(triple):
        where = f"{key}{_of_limb(triple, i)}"
        _check_number(where, length, unit, bound)
        if abs(length) > MAX_LENGTH:
            raise ParameterError(
                f"{where} = {length!r} m is implausible for this architecture (over "
                f"{MAX_LENGTH:g} m): lengths are in metres ({length!r} mm would be "
                f"{length / 1000:g} m)"
            )
    return triple


def _of_limb(values: tuple[float, ...], i: int) -> str:
    """ " at limb i + 1" where the limbs' ``values`` differ, else nothing (one number each
    was given)."""
    return "" if len(set(values)) == 1 else f" at limb {i + 1}"


def _toml_value(triple: Triple) -> str:
    """A per-limb or per-joint entry as a parameter file writes it: one number where the
    three agree, else the list."""
    return repr(triple[0]) if len(set(triple)) == 1 else f"[{', '.join(map(repr, triple))}]"


def _within(values: Any, bound: str | None) -> np.ndarray:
    """Which of ``values`` (float or array) meet ``bound`` ("pos" > 0, "nonneg" >= 0,
    None any), finite: the rule of `_check_number`, for one value or a column."""
    values = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore"):
        if bound == "pos":
            return np.isfinite(values) & (values > 0.0)
        if bound == "nonneg":
            return np.isfinite(values) & (values >= 0.0)
        return np.isfinite(values)


def _check_number(key: str, value: Any, unit: str, bound: str | None) -> None:
    number = _number(key, value, unit)
    if not math.isfinite(number):
        raise ParameterError(f"{key} = {value!r} must be finite (in {unit})")
    if not _within(number, bound):
        wanted = "positive" if bound == "pos" else "zero or positive"
        raise ParameterError(f"{key} = {value!r} {unit} must be {wanted}")


def invalid_rows(vectors: np.ndarray) -> np.ndarray:
    """Which parameter vectors (n, len(`PARAM_NAMES`)) `Params` refuses, by its own bounds in
    bulk (bool, shape (n,)); all-NaN masses are unknown, not invalid. For the rows it
    flags, `Params.from_vector` gives the message."""
    vectors = np.asarray(vectors, dtype=float)
    column = {name: vectors[:, k] for k, name in enumerate(PARAM_NAMES)}
    bad = np.zeros(vectors.shape[0], dtype=bool)
    for key, (_, bound) in LENGTH_KEYS.items():
        for i in (1, 2, 3):
            length = column[f"{key}_{i}"]
            with np.errstate(invalid="ignore"):
                bad |= ~_within(length, bound) | (np.abs(length) > MAX_LENGTH)
    for i in (1, 2, 3):
        with np.errstate(invalid="ignore"):
            bad |= ~(column[f"b_{i}"] > column[f"d_{i}"] + column[f"e_{i}"])
    vector_entries = [name for name in PARAM_NAMES if name.startswith(("cos_phi", "sin_phi", "g_"))]
    bad |= ~np.isfinite(vectors[:, [PARAM_NAMES.index(n) for n in vector_entries]]).all(axis=1)
    zeros = vectors[:, [PARAM_NAMES.index(n) for n in ZERO_OFFSET_NAMES]]
    with np.errstate(invalid="ignore"):
        bad |= ~(np.abs(zeros) <= MAX_ZERO_OFFSET).all(axis=1)
    masses = np.column_stack([column[key] for key in _MASS_KEYS])
    unknown = np.isnan(masses).all(axis=1)
    for k, (_, bound) in enumerate(_MASS_KEYS.values()):
        bad |= ~unknown & ~_within(masses[:, k], bound)
    for key, (_, bound) in FRICTION_KEYS.items():
        for i in (1, 2, 3):
            bad |= ~_within(column[f"{key}_{i}"], bound)
    for i in (1, 2, 3):
        with np.errstate(invalid="ignore"):
            bad |= ~(column[f"static_{i}"] >= column[f"coulomb_{i}"])
    return bad


def without_dry_friction(vectors: np.ndarray) -> np.ndarray:
    """Parameter vectors ((..., len(`PARAM_NAMES`))) as a linearisation takes them: a copy
    with the dry friction (`DRY_FRICTION_KEYS`) zero, the viscous kept."""
    vectors = np.array(vectors, dtype=float)
    dry = [PARAM_NAMES.index(f"{key}_{i}") for key in DRY_FRICTION_KEYS for i in (1, 2, 3)]
    vectors[..., dry] = 0.0
    return vectors


def with_friction(vectors: np.ndarray) -> np.ndarray:
    """Which parameter vectors ((n, len(`PARAM_NAMES`)), or one (len(`PARAM_NAMES`),)) give
    their joints friction: a viscous, Coulomb or static entry not zero (bool, (n,) or ())."""
    vectors = np.asarray(vectors, dtype=float)
    torques = [PARAM_NAMES.index(f"{key}_{i}") for key in ("viscous", "coulomb", "static")
               for i in (1, 2, 3)]  # fmt: skip
    return (vectors[..., torques] != 0.0).any(axis=-1)


def _check_vector(key: str, value: Any, unit: str, part: str) -> None:
    for i, component in enumerate(_triple(key, value, unit, part)):
        if not math.isfinite(component):
            raise ParameterError(
                f"{key} at {part} {i + 1} = {component!r} must be finite (in {unit})"
            )
