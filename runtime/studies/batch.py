"""Many closed-loop runs at once: variants of parameters, gains and initial errors.

`simulate_table` runs a `VariantTable` (the variants as arrays, one row each)
in groups through the executor that single runs use (`..sim.executor`: the
generated whole-run C, W variants per call in vector lanes, the lane groups
threaded over the cores), with the metrics computed in C and the traces kept
only for the variants asked for, so memory stays bounded by one group.
`simulate_batch` is the same for a list of `Variant` objects. A variant whose
parameters are invalid, whose trajectory leaves its workspace, or whose run
diverges is reported as failed with the reason it gets alone; it never stops
the batch.

The desired joint motion depends on the geometry only (and on the masses when
feedforward is on): variants with one geometry share it, and the distinct
geometries get theirs from one generated map call over all of them
(`..sim.run_inputs.reference_inputs_many`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..choices import Feedforward
from ..errors import MarylandError, ParameterError
from ..loop.metrics import Metrics
from ..model.params import PARAM_NAMES, Params
from ..sim.executor import execute
from ..sim.result import SimulationResult
from ..sim.run_inputs import ReferenceInputs, prepare_batch, reference_inputs_many
from ..sim.settings import CoupledGains, PIDGains, RunSettings, require_pid, require_type
from ..sim.trajectory import Scaled

#: Variants per executor call unless told otherwise: 16 lane groups of 8, enough
#: to keep both cores busy (memory grows with it only for the runs kept whole).
DEFAULT_GROUP_SIZE = 128

#: The parameter vector's geometry: what a reference depends on without feedforward.
_GEOMETRY = slice(0, PARAM_NAMES.index("m_a"))


@dataclass(frozen=True)
class Variant:
    """One run of a batch.

    Parameters
    ----------
    params : Params
        Plant parameters (masses needed).
    gains : PIDGains, optional
        Default: the settings' controller gains.
    initial_offset : tuple of 3 float, m
        Platform position error at t = 0 (the robot starts at rest there).
    trajectory_scale : float
        The trajectory's excursion from its start scaled by this factor
        (`..sim.trajectory.Scaled`); 1 leaves it as it is.
    """

    params: Params
    gains: PIDGains | None = None
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trajectory_scale: float = 1.0


@dataclass(frozen=True)
class VariantTable:
    """Variants as arrays, one row each.

    Attributes
    ----------
    params : ndarray, shape (n, len(PARAM_NAMES))
        Parameter vectors (`..model.params.Params.vector`; NaN masses: unknown).
    gains : ndarray, shape (n, 3), optional
        (K_i, K_p, K_d) per variant; rows of NaN (or no array): the settings'
        controller gains.
    initial_offset : ndarray, shape (n, 3), m, optional
    trajectory_scale : ndarray, shape (n,), optional
    name : str
        The parameter sets' name, for messages and kept results.
    sources : tuple of Params, optional
        The parameter sets the rows were made from (`of`): kept results carry
        them as they were given.
    """

    params: np.ndarray
    gains: np.ndarray | None = None
    initial_offset: np.ndarray | None = None
    trajectory_scale: np.ndarray | None = None
    name: str = "custom"
    sources: tuple[Params, ...] | None = field(default=None, repr=False)

    def params_of(self, row: int) -> Params:
        """The `Params` of row ``row``."""
        if self.sources is not None:
            return self.sources[row]
        return Params.from_vector(self.params[row], self.name)

    def __len__(self) -> int:
        return int(self.params.shape[0])

    @classmethod
    def of(cls, variants: Sequence[Variant]) -> VariantTable:
        """The table of a list of variants."""
        if not variants:
            return cls(np.empty((0, len(PARAM_NAMES))))
        base = variants[0].params.name
        return cls(
            params=np.stack([v.params.vector() for v in variants]),
            gains=(
                None
                if all(v.gains is None for v in variants)
                else np.array(
                    [
                        np.full(3, np.nan) if v.gains is None else v.gains.as_array()
                        for v in variants
                    ]
                )
            ),
            initial_offset=np.array([v.initial_offset for v in variants], dtype=float),
            trajectory_scale=np.array([v.trajectory_scale for v in variants], dtype=float),
            name=base,
            sources=tuple(v.params for v in variants),
        )

    def scales(self) -> np.ndarray:
        """The trajectory scale of every row, (n,)."""
        n = len(self)
        return np.ones(n) if self.trajectory_scale is None else self.trajectory_scale

    def gains_for(self, rows: np.ndarray, template: PIDGains | CoupledGains) -> np.ndarray | None:
        """(K_i, K_p, K_d) of ``rows``, (len(rows), 3), NaN rows filled from ``template``;
        None when the table has no gains."""
        if self.gains is None:
            return None
        gains = self.gains[rows].copy()
        unset = np.isnan(gains).all(axis=1)
        gains[unset] = require_pid(template, "a batch with per-variant gains").as_array()
        return gains


@dataclass
class BatchResult:
    """What a batch gave, per variant (rows as in the table).

    Attributes
    ----------
    metrics : list of Metrics or None
        None where the variant failed.
    failures : list of str or None
        The reason a variant failed, as it would alone.
    results : dict of int to SimulationResult
        The variants kept whole.
    """

    metrics: list[Metrics | None]
    failures: list[str | None]
    results: dict[int, SimulationResult] = field(default_factory=dict)


@dataclass
class Outcome:
    """Result of one variant: metrics, or the reason it failed; the whole run if kept."""

    index: int
    metrics: Metrics | None = None
    failure: str | None = None
    result: SimulationResult | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.failure is None


#: What the reference of a variant depends on (see `reference_keys`).
ReferenceKey = tuple[float, ...]


def reference_keys(table: VariantTable, feedforward: bool) -> np.ndarray:
    """Per row what its reference depends on: the geometry, the trajectory's scale, and
    every parameter with feedforward (the inverse dynamics); shape (n, k)."""
    columns = table.params if feedforward else table.params[:, _GEOMETRY]
    return np.column_stack([columns, table.scales()])


def simulate_batch(
    variants: Iterable[Variant],
    settings: RunSettings,
    group_size: int = DEFAULT_GROUP_SIZE,
    keep: Iterable[int] = (),
    threads: int | None = None,
    references: dict[ReferenceKey, ReferenceInputs | MarylandError] | None = None,
) -> list[Outcome]:
    """Run every variant of ``variants``; one `Outcome` per variant, in order.

    Parameters are those of `simulate_table`.
    """
    variants = list(variants)
    for i, variant in enumerate(variants):
        hint = " (wrap it: Variant(params))" if isinstance(variant, Params) else ""
        require_type(f"variants[{i}]", variant, Variant, f"a Variant{hint}")
    batch = simulate_table(
        VariantTable.of(variants), settings, group_size, keep, threads, references
    )
    return [
        Outcome(i, batch.metrics[i], batch.failures[i], batch.results.get(i))
        for i in range(len(variants))
    ]


def simulate_table(
    table: VariantTable,
    settings: RunSettings,
    group_size: int = DEFAULT_GROUP_SIZE,
    keep: Iterable[int] = (),
    threads: int | None = None,
    references: dict[ReferenceKey, ReferenceInputs | MarylandError] | None = None,
) -> BatchResult:
    """Run every row of ``table``.

    Parameters
    ----------
    settings : RunSettings
        The template: trajectory, step, duration, motor and the controller's
        mode, rate, limit and feedforward are shared; gains come from the
        table when it has them.
    group_size : int
        Variants per executor call (memory grows with it for the kept ones).
    keep : iterable of int
        Rows whose whole run (`BatchResult.results`) is returned.
    threads : int, optional
        Threads over each call's lane groups; default one per core.
    references : dict, optional
        Reference inputs by key (`reference_keys`), kept by the caller to share
        them between batches (a sweep's groups); filled as they are computed.
    """
    require_type("settings", settings, RunSettings, "a RunSettings(trajectory, controller, ...)")
    if not (isinstance(group_size, int) and group_size > 0):
        raise ParameterError(f"group_size = {group_size!r} must be a positive integer")
    count, keep = len(table), set(keep)
    threads = threads or os.cpu_count() or 1
    references = {} if references is None else references
    metrics: list[Metrics | None] = [None] * count
    failures: list[str | None] = _invalid_rows(table)
    feedforward = settings.controller.feedforward is not Feedforward.NONE
    keys = [tuple(row) for row in reference_keys(table, feedforward)]
    runnable = [i for i in range(count) if failures[i] is None]
    _compute_references(table, runnable, keys, settings, references, threads)
    ready = []
    for i in runnable:
        reference = references[keys[i]]
        if isinstance(reference, MarylandError):
            failures[i] = str(reference)
        else:
            ready.append(i)
    result = BatchResult(metrics, failures)
    for start in range(0, len(ready), group_size):
        rows = np.array(ready[start : start + group_size])
        distinct = list(dict.fromkeys(keys[i] for i in rows))
        batch = prepare_batch(
            [references[k] for k in distinct],  # type: ignore[misc]
            np.array([distinct.index(keys[i]) for i in rows]),
            table.params[rows], settings,
            None if table.initial_offset is None else table.initial_offset[rows],
            table.gains_for(rows, settings.controller.gains),
        )  # fmt: skip
        kept = [slot for slot, i in enumerate(rows.tolist()) if i in keep]
        output = execute(batch, threads=threads, traces=kept)
        for slot, i in enumerate(rows.tolist()):
            failures[i] = output.failures[slot]
            metrics[i] = output.metrics_of(slot)
        for slot in kept:
            i = int(rows[slot])
            if slot in output.traces and output.failures[slot] is None:
                alone = _row_settings(table, i, settings)
                result.results[i] = SimulationResult.of(
                    batch, output, slot, alone, table.params_of(i)
                )
    return result


def _invalid_rows(table: VariantTable) -> list[str | None]:
    """Per row the error its parameters, gains or scale give (or None): checked in bulk,
    and for the rows that fail, by the classes that own the checks (their messages)."""
    failures: list[str | None] = [None] * len(table)
    x = table.params
    suspect = ~np.isfinite(x).all(axis=1)  # NaN masses, or anything non-finite
    suspect |= (x[:, : PARAM_NAMES.index("r")] <= 0.0).any(axis=1)  # a, b, d, e
    index = {name: k for k, name in enumerate(PARAM_NAMES)}
    suspect |= x[:, index["b"]] <= x[:, index["d"]] + x[:, index["e"]]
    if table.gains is not None:
        unset = np.isnan(table.gains).all(axis=1)
        suspect |= ~unset & ~(np.isfinite(table.gains) & (table.gains >= 0)).all(axis=1)
    suspect |= ~(np.isfinite(table.scales()) & (table.scales() > 0))
    for i in np.flatnonzero(suspect):
        try:
            table.params_of(int(i)).masses()
            if table.gains is not None and not np.isnan(table.gains[i]).all():
                PIDGains(*table.gains[i])
            Scaled(_Nowhere(), float(table.scales()[i]))
        except MarylandError as exc:
            failures[int(i)] = str(exc)
    return failures


@dataclass(frozen=True)
class _Nowhere:
    """A stand-in trajectory, for checking a scale alone."""

    duration: float = 1.0
    name: str = ""

    def evaluate(self, t: np.ndarray):  # pragma: no cover - never evaluated
        raise NotImplementedError


def _row_settings(table: VariantTable, row: int, template: RunSettings) -> RunSettings:
    """The settings row ``row`` runs with alone."""
    controller = template.controller
    gains = table.gains_for(np.array([row]), controller.gains)
    if gains is not None:
        controller = dataclasses.replace(controller, gains=PIDGains(*gains[0]))
    scale = float(table.scales()[row])
    trajectory = template.trajectory if scale == 1.0 else Scaled(template.trajectory, scale)
    return dataclasses.replace(template, trajectory=trajectory, controller=controller)


def variant_settings(variant: Variant, template: RunSettings) -> RunSettings:
    """The settings ``variant`` runs with alone."""
    return _row_settings(VariantTable.of([variant]), 0, template)


def _compute_references(
    table: VariantTable,
    rows: list[int],
    keys: list[ReferenceKey],
    settings: RunSettings,
    references: dict[ReferenceKey, ReferenceInputs | MarylandError],
    threads: int,
) -> None:
    """Fill ``references`` for every key of ``rows`` not there yet: one map call per scale."""
    missing: dict[float, dict[ReferenceKey, int]] = {}
    scales = table.scales()
    for i in rows:
        if keys[i] not in references:
            missing.setdefault(float(scales[i]), {}).setdefault(keys[i], i)
    for scale, by_key in missing.items():
        scaled = settings
        if scale != 1.0:
            scaled = dataclasses.replace(settings, trajectory=Scaled(settings.trajectory, scale))
        params = [table.params_of(i) for i in by_key.values()]
        computed = reference_inputs_many(params, scaled, threads)
        references.update(zip(by_key, computed, strict=True))
