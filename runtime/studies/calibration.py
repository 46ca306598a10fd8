"""Geometric calibration from measured platform positions (``maryland calibrate``).

The data. Each row holds the three encoder readings q (rad) at a pose and the platform
centre y (m) an instrument measured there (a laser tracker, a CMM, a probe), optionally
each row's position standard deviation (`read_measurements`).

The residual. Each row's measured position against the model's forward kinematics of its
readings, y_k - (R FK(q_k + z; g) + t): the geometry g (every limb's lengths and base
angle), the encoders' zeros z, and, with ``frame="fit"``, the instrument's pose R, t
(else the identity: the instrument is registered in the base frame). In metres, in the
instrument's own error, so that least squares is the maximum-likelihood fit for Gaussian
position errors, the standard errors mean what they say, and the RMS is the positioning
error a user asks about; the loop-closure equations (m^2) would weight the rows by the
limbs' lever arms instead. Not errors-in-variables: an encoder's noise (2e-5 rad) moves
the platform by |J^-1| 2e-5 rad, about 5 um on the paper's robot, a small part of a
tracker's 20 um, and left out it biases nothing to first order. FK is Newton on the torus
constraints Gamma(p, theta1; g) = 0 from the row's last position, and its derivatives
are the implicit function theorem's, dp = -Gamma_p^-1 (Gamma_g dg + Gamma_theta dz),
through CasADi's differentiation of the generated constraint. The fit is SciPy's
trust-region least squares with bounds (`LENGTH_BOUND`, `ANGLE_BOUND` about the start,
and each length's sign), the Jacobian exact.

Identifiability, said before the fit. Structurally, the model sees a limb's d and e only
through d + e, its r and h through h - r, its s and f through f - s
(`..model.params.LENGTH_COMBINATIONS`); with the frame fitted, a common turn of the three
phi is the frame's turn about z, and a shift of every limb's (h - r, f - s) by
-Rz(phi_i)^T delta is the frame's shift by delta. An explicit set holding both of such a
pair is refused with the combination named; ``"geometry"`` takes every entry the data can
identify and says which are held. Numerically, the column-scaled Jacobian at the start
gives the rank and condition (refused below full rank, the weakest direction named), and
pairs correlated beyond `CORRELATION_WARNING` are warned.
"""

from __future__ import annotations

import copy
import functools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..errors import (
    FitFailedError,
    ForwardKinematicsError,
    IdentificationWarning,
    ParameterError,
)
from ..fileio import csv_numbers, read_csv
from ..model.compiled import load_vm_functions
from ..model.manifest import load_manifest
from ..model.params import (
    LENGTH_COMBINATIONS,
    LENGTH_KEYS,
    LENGTH_NAMES,
    PARAM_NAMES,
    ZERO_OFFSET_NAMES,
    Params,
    check_length_pairs,
)
from ..model.robot import FK_MODE_TOL, Robot

#: The columns a measurement file must have: the readings (rad), then the position (m).
READING_COLUMNS = ("theta1_1", "theta1_2", "theta1_3")
POSITION_COLUMNS = ("x", "y", "z")
#: Optional columns: one position standard deviation per row (m), or one per axis.
SD_COLUMN = "sd"
SD_AXIS_COLUMNS = ("sd_x", "sd_y", "sd_z")
#: Readings beyond this (rad) look like degrees (warned); positions beyond this (m) like
#: millimetres (refused).
MAX_READING = 2.0 * math.pi
MAX_POSITION = 10.0

#: The limb angles' names (rad), as the lengths' and the zeros'.
PHI_NAMES = ("phi_1", "phi_2", "phi_3")
#: Every entry a calibration can estimate, in this order.
CALIBRATION_NAMES: tuple[str, ...] = (*LENGTH_NAMES, *PHI_NAMES, *ZERO_OFFSET_NAMES)
#: The instrument's pose with ``frame="fit"``: position (m) and rotation vector (rad), the
#: base frame's in the instrument's.
FRAME_NAMES = ("frame_x", "frame_y", "frame_z", "frame_rx", "frame_ry", "frame_rz")
FRAMES = ("base", "fit")
#: How far an estimate may move from the start: lengths (m), angles (rad). A built robot
#: is tenths of a millimetre and degree from its drawing; further is a wrong start.
LENGTH_BOUND = 0.005
ANGLE_BOUND = math.radians(5.0)
#: Correlation of two estimates above which they are warned near-dependent.
CORRELATION_WARNING = 0.99
#: Below this times the largest singular value of the column-scaled Jacobian, a direction
#: counts as unseen (rank): its standard error would be a million times the best one's
#: (poses on the vertical axis give 1e-8: the readings' noise, not the geometry, moves it).
RANK_TOLERANCE = 1e-6
#: Newton on the torus constraints: the step (m) it stops at, and its most iterations.
FK_STEP_TOLERANCE = 1e-13
FK_ITERATIONS = 30


def units(name: str) -> str:
    """The unit of a calibration entry or frame entry."""
    return "m" if name in LENGTH_NAMES or name in FRAME_NAMES[:3] else "rad"


@dataclass(frozen=True)
class Measurements:
    """Measured poses: readings, positions and optionally their standard deviations.

    Parameters
    ----------
    readings : ndarray, shape (n, 3), rad
        The three encoders' readings at each pose.
    positions : ndarray, shape (n, 3), m
        The platform centre the instrument measured there.
    sd : ndarray, shape (n, 3), m, optional
        Each position's standard deviation (None: equal, estimated from the fit).
    rows : tuple of str, optional
        Where each row came from, for messages ("poses.csv line 7").
    """

    readings: np.ndarray
    positions: np.ndarray
    sd: np.ndarray | None = None
    rows: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        readings = np.asarray(self.readings, dtype=float)
        positions = np.asarray(self.positions, dtype=float)
        if readings.ndim != 2 or readings.shape[1] != 3 or positions.shape != readings.shape:
            raise ParameterError(
                f"readings {readings.shape} and positions {positions.shape} must both have "
                "shape (n, 3)"
            )
        rows = self.rows or tuple(f"row {k + 1}" for k in range(len(readings)))
        sd = (
            None if self.sd is None else np.broadcast_to(np.asarray(self.sd, float), readings.shape)
        )
        object.__setattr__(self, "readings", readings)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "sd", sd)
        object.__setattr__(self, "rows", rows)
        self._check()

    def _check(self) -> None:
        if len(self.readings) == 0:
            raise ParameterError("no measurements: no rows")
        for name, values in (("readings", self.readings), ("positions", self.positions),
                             ("sd", self.sd)):  # fmt: skip
            if values is not None and not np.isfinite(values).all():
                k, j = np.argwhere(~np.isfinite(values))[0]
                raise ParameterError(f"{self.rows[k]}: {name} column {j + 1} is {values[k, j]}")
        if self.sd is not None and (self.sd <= 0).any():
            k = int(np.argwhere(self.sd <= 0)[0, 0])
            raise ParameterError(f"{self.rows[k]}: a standard deviation must be positive (m)")
        far = np.abs(self.positions).max(axis=1) > MAX_POSITION
        if far.any():
            k = int(np.argmax(far))
            raise ParameterError(
                f"{self.rows[k]}: position {self.positions[k].tolist()} is over "
                f"{MAX_POSITION:g} m from the base: positions are in metres (millimetres?)"
            )
        both = np.hstack([self.readings, self.positions])
        _, first, counts = np.unique(both, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            k = int(first[np.argmax(counts > 1)])
            again = [
                self.rows[j] for j in range(len(both)) if j != k and (both[j] == both[k]).all()
            ]
            raise ParameterError(
                f"{self.rows[k]} is repeated at {', '.join(again)}: a pose measured once, "
                "given twice, counts twice (remove the copies)"
            )
        if (np.abs(self.readings) > MAX_READING).any():
            k = int(np.argmax((np.abs(self.readings) > MAX_READING).any(axis=1)))
            warnings.warn(
                f"{self.rows[k]}: a reading of {np.abs(self.readings[k]).max():.4g} is over "
                "2 pi: the readings are taken in rad (degrees?)",
                IdentificationWarning,
                stacklevel=3,
            )

    def subset(self, keep: np.ndarray) -> Measurements:
        """The rows where ``keep`` (bool, (n,)) is true (checked rows: not checked again,
        nor warned about twice)."""
        part = copy.copy(self)
        object.__setattr__(part, "readings", self.readings[keep])
        object.__setattr__(part, "positions", self.positions[keep])
        object.__setattr__(part, "sd", None if self.sd is None else self.sd[keep])
        object.__setattr__(part, "rows", tuple(np.array(self.rows, dtype=object)[keep]))
        return part


def read_columns(path: str | Path, columns: Sequence[str], what: str):
    """The named ``columns`` of every row of a CSV file with a header, as floats, and each
    row's place ("poses.csv line 7"), a ``what`` file (e.g. "measurement").

    Returns
    -------
    values : ndarray, shape (n, len(columns))
    rows : tuple of str

    Raises
    ------
    ParameterError
        An unreadable file, a missing column, a cell that is not a finite number (file,
        row, line and column named), no rows.
    """
    path = Path(path)
    header, lines = read_csv(path, what)
    missing = [c for c in dict.fromkeys(columns) if c not in header]
    if missing:
        raise ParameterError(
            f"{path}: no column {', '.join(missing)}; a {what} file's header names "
            f"{', '.join(dict.fromkeys(columns))}"
        )
    if not lines:
        raise ParameterError(f"{path}: no {what}s (a header and no rows)")
    values = csv_numbers(path, header, lines, tuple(columns))
    return values, tuple(f"{path} line {line}" for line, _ in lines)


def read_measurements(paths: Sequence[str | Path]) -> Measurements:
    """The rows of one or more CSV files of measured poses.

    Columns (header named, any order, others ignored): `READING_COLUMNS` (rad),
    `POSITION_COLUMNS` (m), and optionally `SD_COLUMN` or `SD_AXIS_COLUMNS` (m).

    Raises
    ------
    ParameterError
        A file that cannot be read, a missing column, a cell that is not a number
        (file, line and column named), an empty file, repeated rows, positions in mm.
    """
    tables, rows = [], []
    with_sd: bool | None = None
    for path in map(Path, paths):
        header, _ = read_csv(path, "measurement")
        sd_names = (
            SD_AXIS_COLUMNS
            if all(c in header for c in SD_AXIS_COLUMNS)
            else (SD_COLUMN,) * 3 if SD_COLUMN in header else ()
        )  # fmt: skip
        if with_sd is not None and with_sd != bool(sd_names):
            raise ParameterError(f"{path}: standard deviations in some files and not others")
        with_sd = bool(sd_names)
        values, where = read_columns(
            path, (*READING_COLUMNS, *POSITION_COLUMNS, *sd_names), "measurement"
        )
        tables.append(values)
        rows += where
    table = np.concatenate(tables)
    return Measurements(table[:, :3], table[:, 3:6], table[:, 6:9] if with_sd else None,
                        tuple(rows))  # fmt: skip


@dataclass(frozen=True)
class CalibrationEstimate:
    """One estimated entry: value, its standard error and 95 % interval, the start (SI)."""

    value: float
    standard_error: float
    ci95: tuple[float, float]
    start: float
    unit: str


@dataclass
class Calibration:
    """What `calibrate` found.

    Attributes
    ----------
    params : Params
        The start with the estimates in (per-limb where the limbs differ).
    estimates : dict of str to CalibrationEstimate
        By `CALIBRATION_NAMES` and `FRAME_NAMES` (the frame's only with ``frame="fit"``).
    held : dict of str to str
        Entries left at the start, each with why.
    frame : tuple of (ndarray (3, 3), ndarray (3,))
        The base frame's rotation and origin (m) in the instrument's (identity with
        ``frame="base"``).
    rms_before, rms_after : float, m
        The fitted rows' position residual RMS at the start and at the estimates (the
        start's with its best frame where the frame is fitted).
    holdout_rms_before, holdout_rms_after : float or None, m
        The same over the held-out rows.
    frame_mode : str
        `FRAMES`' choice.
    rank, condition : int, float
        Of the column-scaled Jacobian at the estimates.
    iterations : int
        The fit's Jacobian evaluations (its accepted steps and the start).
    positions : ndarray, shape (n, 3), m
        Every row's measured position; ``residuals_before`` and ``residuals_after`` the
        same shape, measured minus modelled; ``held_out`` (bool, (n,)) the holdout's rows.
    warnings : list of str
        What was warned: estimates at a bound, nearly confounded pairs.
    """

    params: Params
    estimates: dict[str, CalibrationEstimate]
    held: dict[str, str]
    frame: tuple[np.ndarray, np.ndarray]
    frame_mode: str
    rms_before: float
    rms_after: float
    holdout_rms_before: float | None
    holdout_rms_after: float | None
    rank: int
    condition: float
    iterations: int
    positions: np.ndarray
    residuals_before: np.ndarray
    residuals_after: np.ndarray
    held_out: np.ndarray
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """The JSON record of ``calibration.json``."""
        return {
            "frame": self.frame_mode,
            "estimates": {name: _record(e) for name, e in self.estimates.items()},
            "held": self.held,
            "rms_before_m": self.rms_before,
            "rms_after_m": self.rms_after,
            "holdout": {
                "rows": int(self.held_out.sum()),
                "rms_before_m": self.holdout_rms_before,
                "rms_after_m": self.holdout_rms_after,
            },
            "rows": int((~self.held_out).sum()),
            "rank": self.rank,
            "unknowns": len(self.estimates),
            "condition": self.condition,
            "iterations": self.iterations,
            "warnings": self.warnings,
        }


def _record(estimate: CalibrationEstimate) -> dict[str, Any]:
    return {
        "value": estimate.value,
        "standard_error": estimate.standard_error,
        "ci95": list(estimate.ci95),
        "start": estimate.start,
        "unit": estimate.unit,
    }


# -- which entries ------------------------------------------------------------------------


def _limb_names(key: str) -> tuple[str, ...]:
    return (f"{key}_1", f"{key}_2", f"{key}_3")


def _shift_free(names: Sequence[str]) -> bool:
    """True when every limb has a radial (h or r) and a y offset (f or s) estimated: a
    shift of the platform in the base plane is then unseen beside a fitted frame."""
    return all(
        ({f"h_{i}", f"r_{i}"} & set(names)) and ({f"f_{i}", f"s_{i}"} & set(names))
        for i in (1, 2, 3)
    )


def geometry_names(frame: str) -> tuple[tuple[str, ...], dict[str, str]]:
    """Every entry of `CALIBRATION_NAMES` the data can identify with ``frame`` (`FRAMES`),
    and those held, each with why: one of each `LENGTH_COMBINATIONS` pair (its first), and
    with the frame fitted limb 1's phi, h and f (the frame's turn about z and shift)."""
    held: dict[str, str] = {}
    for (first, second), combination in LENGTH_COMBINATIONS.items():
        for i in (1, 2, 3):
            held[f"{first}_{i}"] = (
                f"limb {i}'s {first} and {second} are seen only through {combination}: "
                f"{second}_{i} is estimated"
            )
    if frame == "fit":
        held["phi_1"] = "a common turn of phi_1..3 is the instrument frame's turn about z"
        for name in ("h_1", "f_1"):
            held[name] = "the limbs' h - r and f - s shifted together are the frame's shift"
    return tuple(n for n in CALIBRATION_NAMES if n not in held), held


def resolve_names(estimate: str | Sequence[str], frame: str) -> tuple[tuple[str, ...], dict]:
    """The entries ``estimate`` asks for (``"geometry"``, or names: an entry, or a key for
    its three limbs: ``b``, ``phi``, ``zero_offset``) and those held with why; refuses
    a set the model cannot separate structurally, naming the combination."""
    if frame not in FRAMES:
        raise ParameterError(f"frame = {frame!r}; valid: {', '.join(FRAMES)}")
    if isinstance(estimate, str):
        if estimate == "geometry":
            return geometry_names(frame)
        estimate = [part.strip() for part in estimate.split(",") if part.strip()]
    keys = (*LENGTH_KEYS, "phi", "zero_offset")
    names: list[str] = []
    for name in estimate:
        expanded = _limb_names(name) if name in keys else (name,)
        for entry in expanded:
            if entry not in CALIBRATION_NAMES:
                raise ParameterError(
                    f"cannot estimate {name!r}: give 'geometry', or entries such as b_2, "
                    f"phi_1, zero_offset_3, or keys for their three limbs ({', '.join(keys)})"
                )
            if entry not in names:
                names.append(entry)
    if not names:
        raise ParameterError("--estimate names nothing; e.g. geometry, or b,zero_offset")
    check_length_pairs(names, "--estimate")
    if frame == "fit":
        if all(n in names for n in PHI_NAMES):
            raise ParameterError(
                "phi_1, phi_2 and phi_3 with the frame fitted: a common turn of the three is "
                "the frame's turn about z; hold one (e.g. leave out phi_1)"
            )
        if _shift_free(names):
            raise ParameterError(
                "every limb's h or r and f or s with the frame fitted: shifting them together "
                "is shifting the frame; hold limb 1's (leave out h_1 and f_1)"
            )
    held = {n: "not asked for" for n in CALIBRATION_NAMES if n not in names}
    return tuple(n for n in CALIBRATION_NAMES if n in names), held


# -- the model --------------------------------------------------------------------------


class _Kinematics:
    """The torus constraints and their derivatives over rows (CasADi's VM, built once)."""

    def __init__(self) -> None:
        constraint = load_vm_functions(load_manifest())["constraint"]
        p, theta = ca.SX.sym("p", 3), ca.SX.sym("theta1", 3)
        params = ca.SX.sym("params", len(PARAM_NAMES))
        gamma = constraint(p, theta, params)
        gamma_p = ca.jacobian(gamma, p)
        self._newton = ca.Function("newton", [p, theta, params], [gamma, gamma_p])
        self._full = ca.Function(
            "full", [p, theta, params],
            [gamma_p, ca.jacobian(gamma, theta), ca.jacobian(gamma, params)],
        )  # fmt: skip
        self._mapped: dict[tuple[str, int], ca.Function] = {}

    def _map(self, which: str, n: int) -> ca.Function:
        key = (which, n)
        if key not in self._mapped:
            function = self._newton if which == "newton" else self._full
            self._mapped[key] = function.map(n)
        return self._mapped[key]

    def _call(self, which: str, p: np.ndarray, theta: np.ndarray, vector: np.ndarray):
        n = len(p)
        out = self._map(which, n)(p.T, theta.T, np.tile(vector[:, None], (1, n)))
        return [np.asarray(x).reshape(x.shape[0], n, -1).transpose(1, 0, 2) for x in out]

    def positions(self, theta: np.ndarray, vector: np.ndarray, start: np.ndarray):
        """FK of each row by Newton from ``start`` ((n, 3), m); also whether it converged."""
        p = start.copy()
        converged = np.zeros(len(p), dtype=bool)
        for _ in range(FK_ITERATIONS):
            gamma, gamma_p = self._call("newton", p, theta, vector)
            step = np.linalg.solve(gamma_p, gamma)[..., 0]
            p -= step
            converged = np.abs(step).max(axis=1) < FK_STEP_TOLERANCE
            if converged.all():
                break
        return p, converged & np.isfinite(p).all(axis=1)

    def derivatives(self, p: np.ndarray, theta: np.ndarray, vector: np.ndarray):
        """dp/dparams ((n, 3, len(PARAM_NAMES))) and dp/dtheta1 ((n, 3, 3)) at FK's rows."""
        gamma_p, gamma_theta, gamma_params = self._call("full", p, theta, vector)
        inverse = np.linalg.inv(gamma_p)
        return -inverse @ gamma_params, -inverse @ gamma_theta


@functools.cache
def _kinematics() -> _Kinematics:
    """The one `_Kinematics` of the process (its derivatives built on first use)."""
    return _Kinematics()


def entries_of(params: Params) -> np.ndarray:
    """`CALIBRATION_NAMES`' values of ``params`` (SI)."""
    lengths = [v for key in LENGTH_KEYS for v in getattr(params, key)]
    return np.array([*lengths, *params.phi, *params.zero_offset])


def with_entries(params: Params, values: np.ndarray) -> Params:
    """``params`` with `CALIBRATION_NAMES`' ``values`` (SI) in (validated again)."""
    lengths = {key: tuple(values[3 * k : 3 * k + 3]) for k, key in enumerate(LENGTH_KEYS)}
    n = len(LENGTH_NAMES)
    return params.replace(
        **lengths, phi=tuple(values[n : n + 3]), zero_offset=tuple(values[n + 3 : n + 6])
    )


def _vector_and_chain(params: Params, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The parameter vector at calibration entries ``values``, and d vector / d values
    ((len(PARAM_NAMES), len(CALIBRATION_NAMES))); the zeros enter the angles, not it."""
    vector = params.vector()
    chain = np.zeros((len(PARAM_NAMES), len(CALIBRATION_NAMES)))
    for k, name in enumerate(LENGTH_NAMES):
        vector[PARAM_NAMES.index(name)] = values[k]
        chain[PARAM_NAMES.index(name), k] = 1.0
    for i in range(3):
        phi = values[len(LENGTH_NAMES) + i]
        cos_at, sin_at = (
            PARAM_NAMES.index(f"cos_phi_{i + 1}"),
            PARAM_NAMES.index(f"sin_phi_{i + 1}"),
        )
        vector[cos_at], vector[sin_at] = math.cos(phi), math.sin(phi)
        chain[cos_at, len(LENGTH_NAMES) + i] = -math.sin(phi)
        chain[sin_at, len(LENGTH_NAMES) + i] = math.cos(phi)
    return vector, chain


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


def _rotation_vector(matrix: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(matrix).as_rotvec()


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x for rows v (n, 3): (n, 3, 3)."""
    out = np.zeros((*v.shape, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


class _Problem:
    """The residuals and their Jacobian at unknowns x: the estimated entries, then the
    frame's small turn (about its start) and origin where it is fitted."""

    def __init__(self, data: Measurements, start: Params, names: Sequence[str], fit_frame: bool,
                 frame: tuple[np.ndarray, np.ndarray], p_start: np.ndarray) -> None:  # fmt: skip
        self.data, self.start, self.fit_frame = data, start, fit_frame
        self.columns = [CALIBRATION_NAMES.index(n) for n in names]
        self.rotation0, self.origin0 = frame
        self.p = p_start.copy()
        self.weights = 1.0 / data.sd if data.sd is not None else np.ones_like(data.positions)
        self.values0 = entries_of(start)
        self._memo: tuple[bytes, np.ndarray, np.ndarray] | None = None

    def values(self, x: np.ndarray) -> np.ndarray:
        values = self.values0.copy()
        values[self.columns] = x[: len(self.columns)]
        return values

    def frame(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.fit_frame:
            return self.rotation0, self.origin0
        turn = x[len(self.columns) : len(self.columns) + 3]
        return _rotation(turn) @ self.rotation0, self.origin0 + x[len(self.columns) + 3 :]

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residuals (3n,) and their Jacobian (3n, len(x))."""
        key = x.tobytes()
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1], self._memo[2]
        values = self.values(x)
        vector, chain = _vector_and_chain(self.start, values)
        zero_at = len(LENGTH_NAMES) + 3
        theta = self.data.readings + values[zero_at : zero_at + 3]
        kinematics = _kinematics()
        p, converged = kinematics.positions(theta, vector, self.p)
        if not converged.all():
            residual = np.full(self.data.positions.size, np.inf)
            self._memo = (key, residual, np.zeros((residual.size, len(x))))
            return self._memo[1], self._memo[2]
        self.p = p
        rotation, origin = self.frame(x)
        modelled = p @ rotation.T + origin
        residual = (self.data.positions - modelled) * self.weights
        dp_dvector, dp_dtheta = kinematics.derivatives(p, theta, vector)
        dp_dvalues = dp_dvector @ chain
        dp_dvalues[..., zero_at : zero_at + 3] += dp_dtheta
        blocks = [rotation @ dp_dvalues[..., self.columns]]
        if self.fit_frame:
            rotated = p @ rotation.T
            blocks += [-_skew(rotated), np.broadcast_to(np.eye(3), (len(p), 3, 3))]
        jacobian = -np.concatenate(blocks, axis=2) * self.weights[..., None]
        self._memo = (key, residual.ravel(), jacobian.reshape(residual.size, len(x)))
        return self._memo[1], self._memo[2]


def position_jacobian(
    params: Params, names: Sequence[str], frame: str, points: np.ndarray
) -> np.ndarray:
    """The platform positions' derivatives in the entries ``names`` (and with ``frame`` =
    "fit" the frame's) at ``params``, each of ``points`` ((n, 3), m, reachable) as the
    encoders read it there: shape (n, 3, unknowns), SI (what a pose tells a fit)."""
    readings = params.readings(Robot(params).ik(points)[..., 0])
    fit_frame = frame == "fit"
    problem = _Problem(
        Measurements(readings, points), params, names, fit_frame, (np.eye(3), np.zeros(3)),
        points,
    )  # fmt: skip
    x0 = np.concatenate([problem.values0[problem.columns], np.zeros(6 if fit_frame else 0)])
    _, jacobian = problem.evaluate(x0)
    return -jacobian.reshape(len(points), 3, -1)


def _bounds(names: Sequence[str], start: np.ndarray, fit_frame: bool):
    lower, upper = [], []
    for name, value in zip(names, start, strict=True):
        if name in LENGTH_NAMES:
            low, high = value - LENGTH_BOUND, value + LENGTH_BOUND
            sign = LENGTH_KEYS[name.rsplit("_", 1)[0]][1]
            if sign == "pos":
                low = max(low, 1e-6)
            elif sign == "nonneg":
                low = max(low, 0.0)
        else:
            low, high = value - ANGLE_BOUND, value + ANGLE_BOUND
        lower.append(low)
        upper.append(high)
    frame_count = 6 if fit_frame else 0
    return (np.array([*lower, *[-np.inf] * frame_count]),
            np.array([*upper, *[np.inf] * frame_count]))  # fmt: skip


def _scaled_svd(jacobian: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    scale = np.linalg.norm(jacobian, axis=0)
    scale[scale == 0] = 1.0
    _, singular, vt = np.linalg.svd(jacobian / scale, full_matrices=False)
    return singular, vt, scale


def _rank_check(jacobian: np.ndarray, unknowns: Sequence[str]) -> tuple[int, float]:
    singular, vt, _ = _scaled_svd(jacobian)
    rank = int((singular > RANK_TOLERANCE * singular[0]).sum())
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    if rank < len(unknowns):
        weakest = vt[-1]
        order = np.argsort(-np.abs(weakest))[:3]
        direction = " ".join(f"{weakest[k]:+.2f} {unknowns[k]}" for k in order)
        raise ParameterError(
            f"these poses cannot separate the {len(unknowns)} unknowns: the scaled Jacobian "
            f"has rank {rank}; unseen along {direction}: hold one of them, or measure poses "
            "that move it (maryland calibration-poses)"
        )
    return rank, condition


def _best_frame(modelled: np.ndarray, measured: np.ndarray):
    """R, t minimising |measured - (R modelled + t)| (Kabsch, SciPy's align_vectors)."""
    from scipy.spatial.transform import Rotation

    centre_m, centre_y = modelled.mean(axis=0), measured.mean(axis=0)
    rotation, _ = Rotation.align_vectors(measured - centre_y, modelled - centre_m)
    matrix = rotation.as_matrix()
    return matrix, centre_y - matrix @ centre_m


def _rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals**2, axis=1)))) if len(residuals) else math.nan


def holdout_rows(count: int, holdout: int) -> np.ndarray:
    """Which of ``count`` rows are held out: ``holdout`` of them evenly spread (bool)."""
    if isinstance(holdout, bool) or not isinstance(holdout, int) or holdout < 0:
        raise ParameterError(f"holdout = {holdout!r} must be a whole number of rows >= 0")
    if holdout >= count:
        raise ParameterError(f"holdout = {holdout} rows leaves none of the {count} to fit")
    held = np.zeros(count, dtype=bool)
    if holdout:
        held[np.round(np.linspace(0, count - 1, holdout + 2)[1:-1]).astype(int)] = True
    return held


def _start_positions(
    start: Params, theta: np.ndarray, data: Measurements, fit_frame: bool
) -> np.ndarray:
    """Every row's FK at the start robot, the first row no robot near it closes named.

    In the base frame, Newton from the measured position itself (the start robot is
    millimetres from the built one), the working mode checked by the IK; with the frame
    fitted, where the position says nothing yet, the model's own FK (`Robot.fk`).
    """
    robot = Robot(start)
    if not fit_frame:
        points, closes = _kinematics().positions(theta, start.vector(), data.positions)
        closes[closes] = robot.reachable(points[closes])
        if closes.any():
            back = robot.ik(points[closes])[..., 0]
            closes[closes] = np.abs(back - theta[closes]).max(axis=1) <= FK_MODE_TOL
        if closes.all():
            return points
        k = int(np.argmin(closes))
        raise ParameterError(
            f"{data.rows[k]}: the start robot cannot close its loops at these readings near "
            f"the measured position {data.positions[k].round(6).tolist()} m: a reading of "
            "another robot, or a far start"
        )
    points = np.empty_like(theta)
    for k, angles in enumerate(theta):
        try:
            points[k] = robot.fk(angles)
        except ForwardKinematicsError as exc:
            raise ParameterError(
                f"{data.rows[k]}: the start robot cannot close its loops at these readings "
                f"({exc.detail}): a reading of another robot, or a far start"
            ) from None
    return points


def calibrate(
    measurements: Measurements | str | Path | Sequence[str | Path],
    params: Params | None = None,
    estimate: str | Sequence[str] = "geometry",
    frame: str = "base",
    holdout: int = 0,
) -> Calibration:
    """Fit the geometry and the encoder zeros to measured poses.

    Parameters
    ----------
    measurements : Measurements, or CSV path(s) (`read_measurements`)
    params : Params, optional
        The start: the drawing, or an earlier calibration (default the maryland preset).
    estimate : str or sequence of str
        ``"geometry"`` (every entry the data can identify) or entries / keys
        (`resolve_names`).
    frame : {"base", "fit"}
        "base": positions are in the base frame; "fit": the instrument's pose is fitted too.
    holdout : int
        Rows (evenly spread) left out of the fit, to check it on.

    Returns
    -------
    Calibration

    Raises
    ------
    ParameterError
        Bad rows, names the model cannot separate, too few rows, a pose the start
        cannot close.
    FitFailedError
        The fit did not converge.
    """
    from scipy import optimize, stats

    if not isinstance(measurements, Measurements):
        paths = [measurements] if isinstance(measurements, str | Path) else measurements
        measurements = read_measurements(paths)
    start = params if params is not None else Params.preset("maryland")
    names, held = resolve_names(estimate, frame)
    fit_frame = frame == "fit"
    unknowns = [*names, *(FRAME_NAMES if fit_frame else ())]
    held_out = holdout_rows(len(measurements.readings), holdout)
    data = measurements.subset(~held_out)
    needed = -(-(len(unknowns) + 1) // 3)
    if len(data.readings) < needed:
        raise ParameterError(
            f"{len(data.readings)} rows to fit give {3 * len(data.readings)} equations; "
            f"{len(unknowns)} unknowns need at least {needed} rows (3 equations each, one "
            "more equation than unknowns)"
        )
    p_all = _start_positions(
        start, start.true_angles(measurements.readings), measurements, fit_frame
    )
    if fit_frame:
        rotation, origin = _best_frame(p_all[~held_out], data.positions)
    else:
        rotation, origin = np.eye(3), np.zeros(3)
    before_all = measurements.positions - (p_all @ rotation.T + origin)

    problem = _Problem(data, start, names, fit_frame, (rotation, origin), p_all[~held_out])
    x0 = np.concatenate([problem.values0[problem.columns], np.zeros(6 if fit_frame else 0)])
    _, jacobian0 = problem.evaluate(x0)
    _rank_check(jacobian0, unknowns)
    lower, upper = _bounds(names, x0[: len(names)], fit_frame)
    solution = optimize.least_squares(
        lambda x: problem.evaluate(x)[0], x0, jac=lambda x: problem.evaluate(x)[1],
        bounds=(lower, upper), method="trf", x_scale="jac", xtol=1e-14, ftol=1e-14,
        gtol=1e-14, max_nfev=200,
    )  # fmt: skip
    if not np.isfinite(solution.fun).all() or solution.status <= 0:
        raise FitFailedError(
            f"the calibration did not converge ({solution.message}); check the rows and the start",
            result=None,
        )
    x = solution.x
    values = problem.values(x)
    rotation_hat, origin_hat = problem.frame(x)
    if fit_frame:  # the covariance at the turn's own origin: the Jacobian exact there
        problem = _Problem(data, start, names, True, (rotation_hat, origin_hat), problem.p)
        x = np.concatenate([x[: len(names)], np.zeros(6)])
    residual, jacobian = problem.evaluate(x)
    rank, condition = _rank_check(jacobian, unknowns)
    dof = residual.size - len(unknowns)
    variance = 1.0 if data.sd is not None else float(residual @ residual) / dof
    singular, vt, scale = _scaled_svd(jacobian)
    covariance = (vt.T / singular**2) @ vt / np.outer(scale, scale) * variance
    errors = np.sqrt(np.diag(covariance))
    # Known standard deviations: the normal quantile; estimated from the residual: Student's.
    t = float(stats.norm.ppf(0.975) if data.sd is not None else stats.t.ppf(0.975, dof))
    notes: list[str] = []
    correlation = covariance / np.outer(errors, errors)
    for i, j in zip(*np.triu_indices(len(unknowns), 1), strict=True):
        if abs(correlation[i, j]) > CORRELATION_WARNING:
            notes.append(
                f"{unknowns[i]} and {unknowns[j]} are nearly confounded on these poses "
                f"(correlation {correlation[i, j]:+.3f}): their intervals are wide"
            )
    frame_values = np.concatenate([origin_hat, _rotation_vector(rotation_hat)])
    frame_start = np.concatenate([origin, _rotation_vector(rotation)])
    estimates: dict[str, CalibrationEstimate] = {}
    for k, name in enumerate(unknowns):
        if name in FRAME_NAMES:  # started from the frame that best fits the start robot
            k_frame = FRAME_NAMES.index(name)
            value, first = float(frame_values[k_frame]), float(frame_start[k_frame])
        else:
            value, first = float(values[CALIBRATION_NAMES.index(name)]), float(x0[k])
        if solution.active_mask[k] != 0:
            notes.append(
                f"{name} ended at its bound ({value:.6g} {units(name)}, the start "
                f"{'+' if solution.active_mask[k] > 0 else '-'}"
                f"{LENGTH_BOUND if units(name) == 'm' else math.degrees(ANGLE_BOUND):g} "
                f"{units(name) if units(name) == 'm' else 'deg'}): a far start or a value "
                "the data cannot fix"
            )
        half = t * float(errors[k])
        estimates[name] = CalibrationEstimate(
            value, float(errors[k]), (value - half, value + half), first, units(name)
        )
    for note in notes:
        warnings.warn(note, IdentificationWarning, stacklevel=2)
    calibrated = with_entries(start, values).replace(name=f"{start.name}-calibrated")
    p_after, converged = _kinematics().positions(
        calibrated.true_angles(measurements.readings), calibrated.vector(), p_all
    )
    if not converged.all():
        k = int(np.argmin(converged))
        raise FitFailedError(
            f"{measurements.rows[k]}: the calibrated robot cannot close its loops there",
            result=None,
        )
    after_all = measurements.positions - (p_after @ rotation_hat.T + origin_hat)
    return Calibration(
        params=calibrated, estimates=estimates, held=held, frame=(rotation_hat, origin_hat),
        frame_mode=frame, rms_before=_rms(before_all[~held_out]),
        rms_after=_rms(after_all[~held_out]),
        holdout_rms_before=_rms(before_all[held_out]) if held_out.any() else None,
        holdout_rms_after=_rms(after_all[held_out]) if held_out.any() else None,
        rank=rank, condition=condition, iterations=int(solution.njev),
        positions=measurements.positions, residuals_before=before_all,
        residuals_after=after_all, held_out=held_out, warnings=notes,
    )  # fmt: skip
