"""Every metric of a run, declared once: `Metrics`, whose fields say what they accumulate.

A field declared with `metric` names the loop output it reads (a block of
`.structure.OUTPUTS`), how the rows reduce it (`Reduction`), its unit and its
flat column names. Everything else is read from these declarations:

- the generated whole-run C accumulates them as it runs (``derive/run_c.py``
  prints one accumulator per declaration; `RUN_COLUMNS` is the order of its
  ``metrics`` output, recorded in ``generated/MANIFEST.json``);
- runs through CasADi's path compute the same row from their traces here
  (`metric_row`);
- `Metrics.of_row` reads either; sweeps store `METRIC_COLUMNS`; plots and
  reports take the units from `METRICS`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np


class Reduction(StrEnum):
    """How a metric reduces an output over the run's rows (N + 1 of them)."""

    RMS = "rms"  # per channel: sqrt(sum over rows of x^2 / rows)
    MAX_ABS = "max_abs"  # per channel: max over rows of |x|
    MAX_ABS_ANY = "max_abs_any"  # one value: max over rows and channels of |x|
    RMS_NORM = "rms_norm"  # one value: sqrt(sum over rows of |x|^2 / rows), |x| over channels
    MAX_NORM = "max_norm"  # one value: max over rows of |x|
    # per channel: sqrt(sum over rows k >= 1 of (x_k - x_(k-1))^2 / samples), samples the
    # controller's samples after the first (the rows / the steps per period, rounded down):
    # the RMS of the change from one controller sample to the next (held between)
    RMS_CHANGE = "rms_change"
    # one value: the longest stretch of consecutive rows in which some channel's |x| is at
    # the run's voltage limit (or beyond), times the step, s: how long the supply saturates
    LONGEST_AT_LIMIT = "longest_at_limit"


#: Channel names of the per-limb and the per-axis outputs.
LIMBS, AXES = ("1", "2", "3"), ("x", "y", "z")


@dataclass(frozen=True)
class MetricSpec:
    """One declared metric.

    Attributes
    ----------
    name : str
        Its `Metrics` field.
    output : str
        The loop output it reduces (`.structure.OUTPUTS`).
    reduction : Reduction
    unit : str
    columns : tuple of str
        Its flat names: one per channel for the per-channel reductions, else its name.
    """

    name: str
    output: str
    reduction: Reduction
    unit: str
    columns: tuple[str, ...]

    @property
    def per_channel(self) -> bool:
        return self.reduction in (Reduction.RMS, Reduction.MAX_ABS, Reduction.RMS_CHANGE)


def metric(output: str, reduction: Reduction, unit: str, stem: str = "", channels=()) -> Any:
    """A `Metrics` field declared as a metric: ``stem`` and ``channels`` name its columns
    (``rms_error`` and `LIMBS` give ``rms_error_1`` .. ``rms_error_3``)."""
    spec = {"output": output, "reduction": reduction, "unit": unit, "stem": stem}
    return dataclasses.field(metadata={"metric": {**spec, "channels": tuple(channels)}})


@dataclass(frozen=True)
class Metrics:
    """How well a run tracked, and what it cost (``metrics.json``, sweep rows, reports).

    Attributes
    ----------
    rms_error_rad, max_error_rad : tuple of 3 float, rad
        RMS and largest |theta_ref - theta1| per limb over the run.
    rms_position_error_m, max_position_error_m : tuple of 3 float, m
        RMS and largest |p_ref - p| per axis (x, y, z): the platform's error.
    rms_position_distance_m, max_position_distance_m : float, m
        RMS and largest distance |p_ref - p| between the desired and the
        actual platform position.
    max_abs_voltage_V : float, V
    rms_voltage_change_V : tuple of 3 float, V
        The voltage's chatter per motor: the RMS of its change from one controller
        sample to the next (each step, for the continuous PID).
    longest_saturation_s : float, s
        The longest time some motor's voltage stays at the voltage limit (0 without one).
    max_abs_tau_Nm : float, N m
    max_constraint_residual_m2 : float, m^2
        Largest |Gamma_i| along the run (0 up to rounding: the IK closes the loop).
    simulation_call_wall_time_s : float, s
        This run's share of the compiled call (not a metric of the motion).
    steps : int
    """

    rms_error_rad: tuple[float, float, float] = metric(
        "error", Reduction.RMS, "rad", "rms_error", LIMBS
    )
    max_error_rad: tuple[float, float, float] = metric(
        "error", Reduction.MAX_ABS, "rad", "max_error", LIMBS
    )
    rms_position_error_m: tuple[float, float, float] = metric(
        "position_error", Reduction.RMS, "m", "rms_position_error", AXES
    )
    max_position_error_m: tuple[float, float, float] = metric(
        "position_error", Reduction.MAX_ABS, "m", "max_position_error", AXES
    )
    rms_position_distance_m: float = metric("position_error", Reduction.RMS_NORM, "m")
    max_position_distance_m: float = metric("position_error", Reduction.MAX_NORM, "m")
    max_abs_voltage_V: float = metric("voltage", Reduction.MAX_ABS_ANY, "V")
    rms_voltage_change_V: tuple[float, float, float] = metric(
        "voltage", Reduction.RMS_CHANGE, "V", "rms_voltage_change", LIMBS
    )
    longest_saturation_s: float = metric("voltage", Reduction.LONGEST_AT_LIMIT, "s")
    max_abs_tau_Nm: float = metric("tau", Reduction.MAX_ABS_ANY, "N m")
    max_constraint_residual_m2: float = metric("residual", Reduction.MAX_ABS_ANY, "m^2")
    simulation_call_wall_time_s: float = 0.0
    steps: int = 0

    @classmethod
    def of_row(cls, row: np.ndarray, steps: int, wall_time: float) -> Metrics:
        """From one run's flat row in `RUN_COLUMNS` (or `METRIC_COLUMNS`) order."""
        values = iter(float(v) for v in row[: len(METRIC_COLUMNS)])
        fields: dict[str, Any] = {}
        for spec in METRICS:
            taken = tuple(next(values) for _ in spec.columns)
            fields[spec.name] = taken if spec.per_channel else taken[0]
        return cls(**fields, simulation_call_wall_time_s=wall_time, steps=steps)

    @property
    def worst_rms_error_rad(self) -> float:
        """The largest of the three limbs' RMS errors, rad (what tuning minimises)."""
        return max(self.rms_error_rad)

    def columns(self) -> dict[str, float]:
        """The metrics by flat column name (`METRIC_COLUMNS`)."""
        flat: dict[str, float] = {}
        for spec in METRICS:
            value = getattr(self, spec.name)
            flat.update(zip(spec.columns, value if spec.per_channel else (value,), strict=True))
        return flat

    def record(self) -> dict[str, object]:
        """Plain JSON values, keyed by the field names (units in the names)."""
        return {
            key: list(value) if isinstance(value, tuple) else value
            for key, value in dataclasses.asdict(self).items()
        }


def _declared() -> tuple[MetricSpec, ...]:
    specs = []
    for field in dataclasses.fields(Metrics):
        declaration = field.metadata.get("metric")
        if declaration is None:
            continue
        channels = declaration["channels"]
        columns = (
            tuple(f"{declaration['stem']}_{c}" for c in channels) if channels else (field.name,)
        )
        specs.append(
            MetricSpec(field.name, declaration["output"], declaration["reduction"],
                       declaration["unit"], columns)
        )  # fmt: skip
    return tuple(specs)


#: The declared metrics, in `Metrics` field order.
METRICS: tuple[MetricSpec, ...] = _declared()
#: The declared metrics by name.
METRICS_BY_NAME: dict[str, MetricSpec] = {spec.name: spec for spec in METRICS}
#: Every metric's flat columns, in order (sweep rows, the C's output).
METRIC_COLUMNS: tuple[str, ...] = tuple(c for spec in METRICS for c in spec.columns)
#: The first row whose state is not finite, or -1: the whole-run C's last column.
DIVERGED_STEP = "diverged_step"
#: The whole-run C's ``metrics`` output, per lane.
RUN_COLUMNS: tuple[str, ...] = (*METRIC_COLUMNS, DIVERGED_STEP)
#: The unit of every flat column.
COLUMN_UNITS: dict[str, str] = {c: spec.unit for spec in METRICS for c in spec.columns}


def change_samples(steps: int, period_steps: int) -> int:
    """The controller's samples after the first in a run of ``steps`` + 1 rows, sampling
    every ``period_steps`` rows (at least 1): `Reduction.RMS_CHANGE`'s count."""
    return max(1, steps // period_steps)


def longest_stretch(flags: np.ndarray) -> int:
    """The length of the longest run of consecutive True entries of ``flags`` (1-D)."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((stops - starts).max(initial=0))


def reduce(
    reduction: Reduction,
    values: np.ndarray,
    period_steps: int = 1,
    dt: float = 0.0,
    voltage_limit: float = np.inf,
) -> np.ndarray:
    """``values`` (rows, channels) reduced over the rows as `Reduction` says: shape
    (channels,) for the per-channel reductions, else (1,); ``period_steps``, the rows per
    controller sample, counts the samples of `Reduction.RMS_CHANGE`; the step ``dt`` (s)
    and the ``voltage_limit`` (V) time `Reduction.LONGEST_AT_LIMIT`."""
    if reduction is Reduction.LONGEST_AT_LIMIT:
        at_limit = (np.abs(values) >= voltage_limit).any(axis=1)
        return np.array([longest_stretch(at_limit) * dt])
    if reduction is Reduction.RMS_CHANGE:
        samples = change_samples(len(values) - 1, period_steps)
        return np.sqrt(np.sum(np.diff(values, axis=0) ** 2, axis=0) / samples)
    if reduction is Reduction.RMS:
        return np.sqrt(np.mean(values**2, axis=0))
    if reduction is Reduction.MAX_ABS:
        return np.abs(values).max(axis=0)
    if reduction is Reduction.MAX_ABS_ANY:
        return np.array([np.abs(values).max()])
    squared = np.sum(values**2, axis=1)
    if reduction is Reduction.RMS_NORM:
        return np.array([np.sqrt(np.mean(squared))])
    return np.array([np.sqrt(squared.max())])


def metric_row(
    outputs: dict[str, np.ndarray], period_steps: int, dt: float, voltage_limit: float
) -> np.ndarray:
    """A run's metrics from its traces (``outputs`` by `.structure.OUTPUTS` name, each
    (N + 1, width)) with its controller sampling every ``period_steps`` rows, its step
    ``dt`` (s) and ``voltage_limit`` (V), as the whole-run C gives them: `RUN_COLUMNS`
    order, not diverged."""
    parts = [
        reduce(spec.reduction, outputs[spec.output].reshape(len(outputs[spec.output]), -1),
               period_steps, dt, voltage_limit)
        for spec in METRICS
    ]  # fmt: skip
    return np.concatenate([*parts, [-1.0]])
