"""A logged run of a robot, as ``maryland identify`` reads it: CSV with a header.

The columns, by the names of ``maryland simulate``'s results.csv:

- ``t``: time, s, increasing (uniform or not);
- the input: ``voltage_1..3`` (V; the plant's torque is K_m V) or ``tau_1..3`` (N m),
  applied from its row's time to the next row's (held); where a file has both (a
  simulated run's results.csv), the voltages unless ``input_kind`` says otherwise;
- the measured input-joint angles: ``theta1_1..3`` (rad), or ``theta1_measured_1..3``
  where the file has them (what a discrete controller read: a simulated run's
  results.csv has both, the true and the measured angles; the measured ones are what a
  real robot logs, so they are preferred); or ``reading_1..3`` (rad), what each
  encoder reads, ``theta1_i - zero_offset_i`` (a real robot's raw counts times the
  count's angle, the FMU's outputs of that name): the robot's zeros are added back, so
  that `RunLog.theta` is always the model's angles.

``columns`` maps these names to a file's own (``{"voltage_1": "u1", ...}``). Any other
column is ignored (`RunLog.ignored` lists them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..fileio import csv_numbers, read_csv

JOINTS = ("1", "2", "3")
#: The input columns, by kind: the voltage (V) or the torque (N m) of each motor.
INPUTS = {"voltage": tuple(f"voltage_{j}" for j in JOINTS),
          "tau": tuple(f"tau_{j}" for j in JOINTS)}  # fmt: skip
#: The encoders' readings of the angles, rad: theta1_i less limb i's zero.
READINGS = tuple(f"reading_{j}" for j in JOINTS)
#: The angle columns, in order of preference: the measured, the plain ones, the readings.
ANGLES = (
    tuple(f"theta1_measured_{j}" for j in JOINTS), tuple(f"theta1_{j}" for j in JOINTS), READINGS
)  # fmt: skip
#: Every name a log's columns can be mapped to.
LOG_NAMES = ("t", *INPUTS["voltage"], *INPUTS["tau"], *(name for names in ANGLES for name in names))


@dataclass(frozen=True)
class RunLog:
    """One logged run.

    Attributes
    ----------
    source : str
        Where it came from (the file).
    t : ndarray, shape (N,), s
    inputs : ndarray, shape (N, 3)
        V or N m (``input_kind``), held from each row to the next.
    input_kind : {"voltage", "tau"}
    theta : ndarray, shape (N, 3), rad
        The measured angles, the model's (readings with their robot's zeros added).
    angle_columns : tuple of str
        The file's columns they came from.
    ignored : tuple of str
        The file's columns not read.
    """

    source: str
    t: np.ndarray
    inputs: np.ndarray
    input_kind: str
    theta: np.ndarray
    angle_columns: tuple[str, ...]
    ignored: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.t)

    def rows(self, start: int, stop: int) -> RunLog:
        """Rows ``start`` to ``stop`` (exclusive) as a log of their own."""
        return RunLog(self.source, self.t[start:stop], self.inputs[start:stop],
                      self.input_kind, self.theta[start:stop], self.angle_columns,
                      self.ignored)  # fmt: skip


def parse_columns(text: str) -> dict[str, str]:
    """``--columns name=column,...`` as a mapping, each name one of `LOG_NAMES`."""
    mapping: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, equals, column = item.partition("=")
        name, column = name.strip(), column.strip()
        if not equals or not name or not column:
            raise ParameterError(f"--columns {item!r}: give name=column, for example voltage_1=u1")
        if name not in LOG_NAMES:
            raise ParameterError(
                f"--columns {item!r}: {name!r} is not a log column; valid: {', '.join(LOG_NAMES)}"
            )
        mapping[name] = column
    return mapping


def read_log(
    path: str | Path,
    columns: Mapping[str, str] | None = None,
    input_kind: str | None = None,
    zero_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> RunLog:
    """Read a logged run from CSV (see the module's docstring); ``input_kind`` "voltage"
    or "tau" picks the input columns (None: the voltages where the file has them);
    ``zero_offset`` (rad, by limb: the robot's `..model.params.Params.zero_offset`) is
    added to ``reading_1..3`` columns.

    Raises
    ------
    ParameterError
        A missing file or column, a value that is not a finite number (its row and column
        named), times that do not increase.
    """
    path = Path(path)
    rename = dict(columns or {})
    header, lines = read_csv(path, "log")
    where = {name: k for k, name in enumerate(header)}

    def column_of(name: str) -> str:
        return rename.get(name, name)

    def present(names: tuple[str, ...]) -> bool:
        return all(column_of(name) in where for name in names)

    for name, column in rename.items():
        if column not in where:
            raise ParameterError(
                f"{path}: --columns {name}={column}: the log has no column {column!r}"
            )
    if input_kind is not None and input_kind not in INPUTS:
        raise ParameterError(f"input {input_kind!r}: it must be one of {', '.join(INPUTS)}")
    kinds = [kind for kind, names in INPUTS.items() if present(names)]
    if input_kind is not None:
        kinds = [kind for kind in kinds if kind == input_kind]
    angles = next((names for names in ANGLES if present(names)), None)
    if column_of("t") not in where or not kinds or angles is None:
        inputs = f"{input_kind}_1..3" if input_kind else "voltage_1..3 (or tau_1..3)"
        raise ParameterError(
            f"{path}: a log needs the columns t, {inputs} and theta1_1..3 (or "
            f"theta1_measured_1..3, or the encoders' reading_1..3; or give --columns "
            f"name=column,...); it has "
            f"{', '.join(header) or 'none'}"
        )
    kind = kinds[0]
    read = (column_of("t"), *(column_of(n) for n in INPUTS[kind]), *(column_of(n) for n in angles))
    data = csv_numbers(path, header, lines, read)
    t = data[:, 0]
    steps = np.diff(t)
    if (steps <= 0).any():
        bad = int(np.argmax(steps <= 0)) + 1
        raise ParameterError(
            f"{path}: row {bad + 1} (line {lines[bad][0]}): t = {t[bad]:.10g} s does not increase "
            f"from the row before's {t[bad - 1]:.10g} s; the times must increase"
        )
    theta = data[:, 4:7]
    beyond = np.abs(theta) > 2 * math.pi
    if beyond.any():  # a joint angle is never a turn or more: degrees, most likely
        row, joint = (int(k) for k in np.argwhere(beyond)[0])
        raise ParameterError(
            f"{path}: row {row + 1} (line {lines[row][0]}), column {read[4 + joint]}: "
            f"{theta[row, joint]:.6g} is more than a turn in rad: the angles must be in rad "
            "(degrees? multiply by pi/180)"
        )
    if angles == READINGS:
        theta = theta + np.asarray(zero_offset, dtype=float)
    ignored = tuple(name for name in header if name not in read)
    return RunLog(str(path), t, data[:, 1:4], kind, theta, tuple(read[4:7]), ignored)
