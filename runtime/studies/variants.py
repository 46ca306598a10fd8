"""Many closed-loop runs at once: one run's variants, row by row, by setting name.

A batch is a template run (`..sim.setup.settings.RunSettings`) and a `VariantTable`:
per row a parameter vector and, by name, any of the run's numeric settings
(`..sim.setup.settings.ROW_SETTINGS`: the gains, ``voltage_limit``, ``K_m``,
``rate``, ``derivative_filter``, the armature's constants, the initial
offset, the trajectory's scale). `simulate_batch` checks every row by the
rules a single run is checked by (a row that breaks one fails with the
message the single run gets, and the batch goes on; a row whose step is
beyond RK4's stability limit for its loop fails too, `..sim.analysis.step_check`),
then runs the rows in
groups through the executor single runs use (`..sim.execution.executor`: the
generated whole-run C, W rows per call in vector lanes, the lane groups
threaded over the cores), with the metrics computed in C and the traces
kept only for the rows asked for, so memory stays bounded by one group. A
row that diverges, or whose trajectory leaves its workspace, fails with the
reason it gets alone.

`simulate_batch` takes the table, or a list of `Variant` objects (parameters,
gains, initial offset, trajectory scale) it turns into one, and gives an
`Outcome` per row.

The desired joint motion depends on the geometry only (and on the masses and
the motor when feedforward is on, and on the rate of a discrete controller):
rows that share those share it, and the distinct geometries get theirs from
one generated map call over all of them
(`..sim.execution.inputs.reference_inputs_many`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..choices import Feedforward
from ..errors import MarylandError, ParameterError
from ..loop.metrics import Metrics
from ..loop.settings import ARMATURE_NAMES, GAIN_NAMES, PIDGains
from ..model.params import KINEMATIC_ENTRIES, MASS_NAMES, PARAM_NAMES, Params, invalid_rows
from ..sim.analysis.step_check import rows_beyond_step_limit
from ..sim.execution.executor import execute
from ..sim.execution.inputs import ReferenceInputs, prepare_batch, reference_inputs_many
from ..sim.execution.result import SimulationResult
from ..sim.setup.settings import (
    OFFSET_NAMES,
    ROW_SETTINGS,
    SETTINGS,
    RunSettings,
    check_varied,
    checked_seed,
    period_steps,
    require_pid,
    require_type,
    setting_values,
    with_settings,
)

#: Variants per executor call unless told otherwise: 16 lane groups of 8, enough
#: to keep both cores busy (memory grows with it only for the runs kept whole).
DEFAULT_GROUP_SIZE = 128


@dataclass(frozen=True)
class Variant:
    """One run of a batch (`simulate_batch`).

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
        (`..sim.setup.trajectory.Scaled`); 1 leaves it as it is.
    seed : int, optional
        The measurement noise's seed (`..sim.execution.noise`); default the settings' (every
        variant then draws the same noise: give each its own for independent draws).
    """

    params: Params
    gains: PIDGains | None = None
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trajectory_scale: float = 1.0
    seed: int | None = None


@dataclass(frozen=True)
class VariantTable:
    """A batch's rows: a parameter vector each, and per-row settings by name.

    Attributes
    ----------
    params : ndarray, shape (n, len(PARAM_NAMES))
        Parameter vectors (`..model.params.Params.vector`; NaN masses: unknown).
    settings : dict of str to ndarray, shape (n,)
        Per-row values of `..sim.setup.settings.ROW_SETTINGS`, by name; the others
        are the template run's.
    failures : tuple of (str or None), optional
        Rows already known to fail before they run, with the reason (a sweep's
        row whose gains' design failed).
    name : str
        The parameter sets' name, for messages and kept results.
    sources : tuple of Params, optional
        The parameter sets the rows were made from (`of`): kept results carry
        them as they were given.
    seeds : ndarray of int, shape (n,), optional
        Each row's measurement-noise seed (default: the template's for every row).
    """

    params: np.ndarray
    settings: Mapping[str, np.ndarray] = field(default_factory=dict)
    failures: tuple[str | None, ...] | None = None
    name: str = "custom"
    sources: tuple[Params, ...] | None = field(default=None, repr=False)
    seeds: np.ndarray | None = None

    def __post_init__(self) -> None:
        params = np.asarray(self.params, dtype=float)
        if params.ndim != 2 or params.shape[1] != len(PARAM_NAMES):
            raise ParameterError(
                f"params of shape {params.shape}: a table needs one parameter vector of "
                f"{len(PARAM_NAMES)} entries per row (Params.vector)"
            )
        object.__setattr__(self, "params", params)
        columns = {}
        for name, column in self.settings.items():
            if name not in ROW_SETTINGS:
                raise ParameterError(
                    f"{name!r} is not a setting a batch varies; valid: {', '.join(ROW_SETTINGS)}"
                )
            column = np.asarray(column, dtype=float)
            if column.shape != (len(params),):
                raise ParameterError(
                    f"{name} has shape {column.shape}; the table has {len(params)} rows"
                )
            columns[name] = column
        object.__setattr__(self, "settings", columns)
        if self.seeds is not None:
            seeds = np.asarray(self.seeds)
            if seeds.shape != (len(params),) or not np.issubdtype(seeds.dtype, np.integer):
                raise ParameterError(
                    f"seeds of shape {seeds.shape} ({seeds.dtype}): the table needs one whole "
                    f"number per row, {len(params)}"
                )
            object.__setattr__(self, "seeds", seeds.astype(np.int64))

    def __len__(self) -> int:
        return int(self.params.shape[0])

    @classmethod
    def of(cls, variants: Sequence[Variant], template: RunSettings) -> VariantTable:
        """The table of a list of variants (unset gains: the template's)."""
        if not variants:
            return cls(np.empty((0, len(PARAM_NAMES))))
        columns: dict[str, np.ndarray] = {}
        if any(v.gains is not None for v in variants):
            own = require_pid(template.controller.gains, "a batch with per-variant gains")
            gains = np.array([(v.gains or own).as_array() for v in variants])
            columns.update(zip(GAIN_NAMES, gains.T, strict=True))
        offsets = np.array([v.initial_offset for v in variants], dtype=float)
        if offsets.any():
            columns.update(zip(OFFSET_NAMES, offsets.T, strict=True))
        scales = np.array([v.trajectory_scale for v in variants], dtype=float)
        if (scales != 1.0).any():
            columns["trajectory_scale"] = scales
        seeds = None
        if any(v.seed is not None for v in variants):
            seeds = np.array([checked_seed(template.seed if v.seed is None else v.seed)
                              for v in variants])  # fmt: skip
        return cls(
            params=np.stack([v.params.vector() for v in variants]),
            settings=columns,
            name=variants[0].params.name,
            sources=tuple(v.params for v in variants),
            seeds=seeds,
        )

    def params_of(self, row: int) -> Params:
        """The `Params` of row ``row``."""
        if self.sources is not None:
            return self.sources[row]
        return Params.from_vector(self.params[row], self.name)

    def values_of(self, row: int) -> dict[str, float]:
        """Row ``row``'s settings, by name."""
        return {name: float(column[row]) for name, column in self.settings.items()}

    def settings_of(self, row: int, template: RunSettings) -> RunSettings:
        """The settings row ``row`` runs with alone (`..sim.setup.settings.with_settings`, and the
        row's seed)."""
        alone = with_settings(template, self.values_of(row))
        if self.seeds is None:
            return alone
        return dataclasses.replace(alone, seed=int(self.seeds[row]))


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


#: What the reference of a row depends on (see `reference_keys`).
ReferenceKey = tuple[float, ...]


def reference_keys(table: VariantTable, template: RunSettings) -> list[ReferenceKey]:
    """Per row what its reference depends on: the geometry, the trajectory's scale, the
    discrete controller's period and, with feedforward, every parameter and the motor (the
    inverse dynamics through the motor's static inverse)."""
    n, base = len(table), setting_values(template)

    def column(name: str) -> np.ndarray:
        return table.settings.get(name, np.full(n, base.get(name, np.nan)))[:, None]

    feedforward = template.controller.feedforward is not Feedforward.NONE
    parts = [table.params if feedforward else table.params[:, KINEMATIC_ENTRIES]]
    parts.append(column("trajectory_scale"))
    if template.controller.sampling is not None:
        parts.append(column("rate"))
    if feedforward:
        motor = ("K_m", *ARMATURE_NAMES) if template.motor.armature else ("K_m",)
        parts += [column(name) for name in motor]
    return [tuple(row) for row in np.column_stack(parts).tolist()]


def simulate_batch(
    variants: Iterable[Variant] | VariantTable,
    settings: RunSettings,
    group_size: int = DEFAULT_GROUP_SIZE,
    keep: Iterable[int] = (),
    threads: int | None = None,
    references: dict[ReferenceKey, ReferenceInputs | MarylandError] | None = None,
) -> list[Outcome]:
    """Run every variant; one `Outcome` per variant, in order.

    Parameters
    ----------
    variants : iterable of Variant, or VariantTable
        The runs: `Variant` objects, or a table of parameter vectors and settings by
        name (a sweep's rows).
    settings : RunSettings
        The template: every setting the variants do not vary is its.
    group_size : int
        Variants per executor call (memory grows with it for the kept ones).
    keep : iterable of int
        Variants whose whole run (`Outcome.result`) is returned.
    threads : int, optional
        Threads over each call's lane groups; default one per core.
    references : dict, optional
        Reference inputs by key (`reference_keys`), kept by the caller to share
        them between batches (a sweep's groups); filled as they are computed.

    Raises
    ------
    ParameterError
        A column the template cannot vary (a rate beside a continuous
        controller, armature constants beside the ideal motor, gains beside a
        coupled law), or a bad group size.
    """
    require_type("settings", settings, RunSettings, "a RunSettings(trajectory, controller, ...)")
    if isinstance(variants, VariantTable):
        table = variants
    else:
        variants = list(variants)
        for i, variant in enumerate(variants):
            hint = " (wrap it: Variant(params))" if isinstance(variant, Params) else ""
            require_type(f"variants[{i}]", variant, Variant, f"a Variant{hint}")
        table = VariantTable.of(variants, settings)
    if isinstance(group_size, bool) or not (isinstance(group_size, int) and group_size > 0):
        raise ParameterError(f"group_size = {group_size!r} must be a positive whole number")
    check_varied(table.settings, settings)
    count, keep = len(table), set(keep)
    threads = threads or os.cpu_count() or 1
    references = {} if references is None else references
    metrics: list[Metrics | None] = [None] * count
    failures = invalid_rows_of(table, settings)
    kept_runs: dict[int, SimulationResult] = {}
    keys = reference_keys(table, settings)
    runnable = [i for i in range(count) if failures[i] is None]
    _compute_references(table, runnable, keys, settings, references, threads)
    reachable = []
    for i in runnable:
        reference = references[keys[i]]
        if isinstance(reference, MarylandError):
            failures[i] = str(reference)
        else:
            reachable.append(i)
    beyond = rows_beyond_step_limit(settings, table.params, table.settings, np.array(reachable))
    for i, reason in beyond.items():
        failures[i] = reason
    ready = [i for i in reachable if i not in beyond]
    for start in range(0, len(ready), group_size):
        rows = np.array(ready[start : start + group_size])
        distinct = list(dict.fromkeys(keys[i] for i in rows))
        batch = prepare_batch(
            [references[k] for k in distinct],  # type: ignore[misc]
            np.array([distinct.index(keys[i]) for i in rows]),
            table.params[rows], settings,
            {name: column[rows] for name, column in table.settings.items()},
            seeds=None if table.seeds is None else table.seeds[rows],
        )  # fmt: skip
        kept = [slot for slot, i in enumerate(rows.tolist()) if i in keep]
        output = execute(batch, threads=threads, traces=kept)
        for slot, i in enumerate(rows.tolist()):
            failures[i] = output.failures[slot]
            metrics[i] = output.metrics_of(slot)
        for slot in kept:
            i = int(rows[slot])
            if slot in output.traces and output.failures[slot] is None:
                alone = table.settings_of(i, settings)
                kept_runs[i] = SimulationResult.of(batch, output, slot, alone, table.params_of(i))
    return [Outcome(i, metrics[i], failures[i], kept_runs.get(i)) for i in range(count)]


def invalid_rows_of(table: VariantTable, template: RunSettings) -> list[str | None]:
    """Per row the error a single run with its parameters and settings would raise (or
    None): checked in bulk by the rules themselves (`..model.params.invalid_rows`, each
    setting's `..sim.setup.settings.Setting.valid`, the controller's period on the step), and for
    the rows that fail, by the classes that own the rules (their messages)."""
    failures: list[str | None] = (
        list(table.failures) if table.failures is not None else [None] * len(table)
    )
    suspect = invalid_rows(table.params)
    masses = table.params[:, [PARAM_NAMES.index(name) for name in MASS_NAMES]]
    suspect |= np.isnan(masses).any(axis=1)  # unknown masses: no dynamics
    for name, column in table.settings.items():
        suspect |= ~SETTINGS[name].valid(column)
    if "rate" in table.settings:
        for k, rate in enumerate(table.settings["rate"]):
            if SETTINGS["rate"].valid(rate) and period_steps(float(rate), template.dt)[1]:
                suspect[k] = True
    for i in np.flatnonzero(suspect):
        if failures[i] is not None:
            continue
        try:
            table.params_of(int(i)).masses()
            table.settings_of(int(i), template)
        except MarylandError as exc:
            failures[int(i)] = str(exc)
    return failures


def _compute_references(
    table: VariantTable,
    rows: list[int],
    keys: list[ReferenceKey],
    settings: RunSettings,
    references: dict[ReferenceKey, ReferenceInputs | MarylandError],
    threads: int,
) -> None:
    """Fill ``references`` for every key of ``rows`` not there yet: one map call for the
    rows that differ in their geometry alone."""
    missing: dict[tuple, dict[ReferenceKey, int]] = {}
    varied = ("trajectory_scale", "rate", "K_m", *ARMATURE_NAMES)
    shared = [name for name in varied if name in table.settings]
    for i in rows:
        if keys[i] not in references:
            values = tuple(float(table.settings[n][i]) for n in shared)
            missing.setdefault(values, {}).setdefault(keys[i], i)
    for values, by_key in missing.items():
        alone = with_settings(settings, dict(zip(shared, values, strict=True)))
        params = [table.params_of(i) for i in by_key.values()]
        computed = reference_inputs_many(params, alone, threads)
        references.update(zip(by_key, computed, strict=True))
