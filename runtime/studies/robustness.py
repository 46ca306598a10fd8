"""The probability that a design fails over the robot's uncertainty (``maryland robustness``).

A robustness file is a sweep file (`.sweep.SweepSpec`: ``[base]``, ``[design]``, the
uncertain quantities as ``[[factor]]``) with the user's failure criteria::

    [[criterion]]                       # a variant fails where any criterion holds
    metric = "max_position_distance_m"  # any metric column of a sweep's rows
    above = 0.005                       # or below = ...

A variant that does not finish (it diverges, leaves the workspace...) fails whatever
the criteria. The sweep runs as any sweep does (the lanes, a Dask scheduler, a resume
from its folder: the rows do not depend on the criteria, so a new criterion on a
finished study runs nothing). Reported: the failure fraction k / n with its 95 %
Wilson score interval (SciPy's ``binomtest``), the worst variants (by how far past
its threshold their worst criterion is, a variant that did not finish or whose metric
is NaN first; the closest to failing where fewer fail), and
each factor's influence: |Spearman's rank correlation| between the factor and that
badness, over the variants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..fileio import read_toml
from ..loop.metrics import COLUMN_UNITS, METRIC_COLUMNS, METRICS_BY_NAME
from .sweep import SweepSpec
from .sweep_store import load_sweep
from .variants import invalid_rows_of

#: The interval's confidence.
CONFIDENCE = 0.95
#: The worst variants reported.
WORST = 10


@dataclass(frozen=True)
class Criterion:
    """A variant fails where its ``metric`` is above ``above`` (or below ``below``)."""

    metric: str
    threshold: float
    above: bool

    @classmethod
    def from_mapping(cls, table: object, where: str) -> Criterion:
        if not isinstance(table, dict):
            raise ParameterError(f"{where} must be a table ([[criterion]]), got {table!r}")
        unknown = set(table) - {"metric", "above", "below"}
        if unknown:
            raise ParameterError(f"{where}: unknown key {sorted(unknown)[0]}; valid: metric, "
                                 "above, below")  # fmt: skip
        metric = table.get("metric")
        spec = METRICS_BY_NAME.get(metric) if isinstance(metric, str) else None
        if spec is not None and metric not in METRIC_COLUMNS:  # metrics.json's name of a list
            raise ParameterError(
                f"{where}.metric = {metric!r} is metrics.json's list of {len(spec.columns)}; a "
                f"sweep's rows hold it per channel: give one of {', '.join(spec.columns)} (a "
                "criterion each for all)"
            )
        if metric not in METRIC_COLUMNS:
            raise ParameterError(
                f"{where}.metric = {metric!r} names no metric; valid: {', '.join(METRIC_COLUMNS)}"
            )
        bounds = [key for key in ("above", "below") if key in table]
        if len(bounds) != 1:
            raise ParameterError(f"{where}: give one of above = X or below = X for {metric}")
        value = table[bounds[0]]
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not number or not math.isfinite(value):
            raise ParameterError(f"{where}.{bounds[0]} = {value!r} must be a finite number")
        return cls(metric, float(value), bounds[0] == "above")

    def excess(self, values: np.ndarray) -> np.ndarray:
        """How far past the threshold, relative to it (> 0: fails), per value."""
        scale = abs(self.threshold) or 1.0
        past = (values - self.threshold) if self.above else (self.threshold - values)
        return past / scale

    def record(self) -> dict[str, object]:
        return {"metric": self.metric, "above" if self.above else "below": self.threshold}

    def text(self, value: float | None = None) -> str:
        """The failure condition as read, ``metric > threshold`` (or <), with a variant's
        value if given, in the metric's unit."""
        unit = COLUMN_UNITS[self.metric]
        shown = "" if value is None else f" = {value:.4g}"
        return f"{self.metric}{shown} {'>' if self.above else '<'} {self.threshold:g} {unit}"


@dataclass(frozen=True)
class RobustnessSpec:
    """A robustness file: its sweep and its criteria."""

    sweep: SweepSpec
    criteria: tuple[Criterion, ...]

    @classmethod
    def from_toml(
        cls, path: str | Path, dt: float | str | None = None, max_variants: int | None = None
    ) -> RobustnessSpec:
        """Parse and check a robustness file (``dt`` as `SweepSpec.from_toml`'s)."""
        path = Path(path)
        data = read_toml(path, "robustness")
        if dt is not None:
            data.setdefault("base", {})["dt"] = dt
        tables = data.pop("criterion", None)
        if isinstance(tables, dict):
            raise ParameterError(
                f"{path}: [criterion] must be an array of tables: write [[criterion]] (one "
                "per criterion)"
            )
        if not isinstance(tables, list) or not tables:
            raise ParameterError(
                f"{path}: no [[criterion]]: state when a variant fails, e.g. [[criterion]] "
                'metric = "max_position_distance_m", above = 0.005'
            )
        criteria = tuple(
            Criterion.from_mapping(table, f"{path}: criterion[{k}]")
            for k, table in enumerate(tables)
        )
        options = {} if max_variants is None else {"max_variants": max_variants}
        spec = cls(SweepSpec.from_mapping(data, path, **options), criteria)
        spec.refuse_invalid_variants(path)
        return spec

    def refuse_invalid_variants(self, path: Path) -> None:
        """Refuse a design some of whose variants no run takes (a static torque below the
        Coulomb one, say), before any run: counted as failures they would be the design's
        fault, not the uncertainty's, and lead the influence ranking."""
        design = self.sweep.design
        table = self.sweep.variant_table(design.rows(0, design.size))
        invalid = [(k, why) for k, why in enumerate(invalid_rows_of(table, self.sweep.settings))
                   if why is not None]  # fmt: skip
        if invalid:
            first, why = invalid[0]
            raise ParameterError(
                f"{path}: {len(invalid)} of {design.size} variants are no run's (variant "
                f"{first}: {why}): a robustness study counts what the uncertainty does to "
                "valid robots; narrow the factors' ranges so that every variant is one"
            )


@dataclass(frozen=True)
class Robustness:
    """The failure probability of a finished study, its interval, the worst variants and
    the factors' influence (see the module's docstring)."""

    variants: int
    failures: int
    interval: tuple[float, float]
    criteria: tuple[Criterion, ...]
    worst: tuple[dict[str, object], ...]
    influence: tuple[tuple[str, float], ...]
    factors: dict[str, np.ndarray]
    failed: np.ndarray

    @property
    def probability(self) -> float:
        return self.failures / self.variants

    def record(self) -> dict[str, object]:
        """robustness.json."""
        return {
            "variants": self.variants,
            "failures": self.failures,
            "failure_probability": self.probability,
            "ci95": list(self.interval),
            "interval": f"Wilson score, {CONFIDENCE:.0%}",
            "criteria": [c.record() for c in self.criteria],
            "worst": list(self.worst),
            "influence": [{"factor": name, "spearman": score} for name, score in self.influence],
        }


def wilson_interval(failures: int, variants: int) -> tuple[float, float]:
    """The `CONFIDENCE` Wilson score interval of a binomial proportion (SciPy's)."""
    from scipy.stats import binomtest

    ci = binomtest(failures, variants).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return float(ci.low), float(ci.high)


def assess(folder: str | Path, spec: RobustnessSpec) -> Robustness:
    """The failure probability of the finished rows of the study in ``folder``."""
    from scipy.stats import spearmanr

    table = load_sweep(folder)
    count = table.num_rows
    if count == 0:
        raise ParameterError(f"{folder} holds no finished variant yet: run the study first")
    finished = np.array([status == "ok" for status in table["status"].to_pylist()])
    excess = np.stack(
        [c.excess(table[c.metric].to_numpy(zero_copy_only=False)) for c in spec.criteria], axis=1
    )
    excess = np.nan_to_num(excess, nan=np.inf)  # a metric that is NaN fails its criterion
    badness = np.where(finished, excess.max(axis=1), np.inf)
    failed = badness > 0.0
    names = list(spec.sweep.design.names)
    factors = {name: table[name].to_numpy(zero_copy_only=False) for name in names}
    ranked = np.nan_to_num(badness, posinf=np.finfo(float).max)  # (ranks: inf ties)
    influence = []
    for name in names:
        values = factors[name]
        if np.ptp(values) == 0.0 or np.ptp(ranked) == 0.0:
            influence.append((name, 0.0))
            continue
        rho = spearmanr(values, ranked).statistic
        influence.append((name, float(abs(rho)) if np.isfinite(rho) else 0.0))
    influence.sort(key=lambda pair: -pair[1])
    variant, failure = table["variant"].to_pylist(), table["failure"].to_pylist()
    worst = []
    for k in np.argsort(-badness, kind="stable")[:WORST]:
        row: dict[str, object] = {"variant": int(variant[k]), "fails": bool(failed[k])}
        row.update({name: float(factors[name][k]) for name in names})
        if not finished[k]:
            row["failed_by"] = f"did not finish: {failure[k]}"
        else:
            values = {c.metric: float(table[c.metric][k].as_py()) for c in spec.criteria}
            row.update(values)
            past = zip(spec.criteria, excess[k], strict=True)
            row["failed_by"] = [c.text(values[c.metric]) for c, e in past if e > 0.0]
        worst.append(row)
    failures = int(failed.sum())
    return Robustness(
        count, failures, wilson_interval(failures, count), spec.criteria, tuple(worst),
        tuple(influence), factors, failed,
    )  # fmt: skip
