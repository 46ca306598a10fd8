"""Parameter sweeps and Monte Carlo studies from a TOML file (``maryland sweep``).

A sweep file names a base case, a design and its factors::

    [base]
    preset = "maryland"          # or params = "robot.toml"
    trajectory = "paper"         # or a trajectory TOML file
    duration = 18.283            # s, optional
    dt = 0.001                   # s, optional; "auto": the largest stable, accurate step
                                 # for the base case and the design's extreme variants
    mode = "continuous"          # controller template, optional
    voltage_limit = 24.0         # V, optional
    feedforward = "none"         # optional

    [design]
    kind = "lhs"                 # grid | random | lhs
    samples = 200
    seed = 1

    [[factor]]
    name = "m_p"                 # a parameter (a, b, d, e, r, h, s, f, m_a, m_b, m_p, I_m),
    distribution = "uniform"     # a gain (K_i, K_p, K_d), an LQR weight (Q1, Q2, Q3, R),
    low = 0.37                   # an initial error (offset_x, offset_y, offset_z, m)
    high = 0.45                  # or trajectory_scale (excursion factor)

Results go to the folder's Parquet parts as groups finish (`.sweep_store`:
one row per variant, its inputs, ``status`` ("ok" or "failed"), ``failure``
and the metrics), and, for sweeps up to 100,000 variants, to ``sweep.csv``
at the end; ``maryland sweep`` also draws ``sweep_summary.png``
(`..outputs.plots.sweep_summary`). `load_sweep` reads them back. Running the
same file again into the same folder skips the variants already finished (an
interrupted sweep resumes) and refuses a folder holding a different design.
The design is generated a stretch at a time (`.designs.Design.rows`), so the
sweep's memory does not grow with its size.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from ..errors import MarylandError, ParameterError
from ..loop.metrics import METRIC_COLUMNS
from ..model.params import DEFAULT_PRESET, FIELD_UNITS, PARAM_NAMES, Params
from ..model.robot import Robot
from ..sim.run_inputs import ReferenceInputs
from ..sim.settings import (
    AUTO_STEP,
    DEFAULT_DT,
    DEFAULT_FEEDFORWARD,
    DEFAULT_MODE,
    GAIN_UNITS,
    NO_VOLTAGE_LIMIT,
    PAPER_Q,
    PAPER_R,
    Controller,
    PIDGains,
    RunSettings,
    require_pid,
)
from ..sim.single_link import SingleLinkModel, lqr_pid, paper_gains
from ..sim.step_choice import StepChoice, choose_step
from ..sim.trajectory import DEFAULT_TRAJECTORY, load_trajectory
from .batch import (
    DEFAULT_GROUP_SIZE,
    BatchResult,
    ReferenceKey,
    Variant,
    VariantTable,
    simulate_table,
    variant_settings,
)
from .designs import Design
from .sweep_store import CSV_ROWS, SweepStore, schema

PARAM_FACTORS = ("a", "b", "d", "e", "r", "h", "s", "f", "m_a", "m_b", "m_p", "I_m")
GAIN_FACTORS = ("K_i", "K_p", "K_d")
WEIGHT_FACTORS = ("Q1", "Q2", "Q3", "R")
OFFSET_FACTORS = ("offset_x", "offset_y", "offset_z")
FACTOR_NAMES = (*PARAM_FACTORS, *GAIN_FACTORS, *WEIGHT_FACTORS, *OFFSET_FACTORS, "trajectory_scale")
#: The unit of each factor, as axes label it ("-": a ratio or a weight).
FACTOR_UNITS: dict[str, str] = {
    **{name: FIELD_UNITS[name] for name in PARAM_FACTORS},
    **GAIN_UNITS,
    **dict.fromkeys(WEIGHT_FACTORS, "-"),
    **dict.fromkeys(OFFSET_FACTORS, "m"),
    "trajectory_scale": "-",
}
_BASE_KEYS = (
    "preset",
    "params",
    "trajectory",
    "duration",
    "dt",
    "mode",
    "rate",
    "voltage_limit",
    "feedforward",
)


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file: the base robot and run, and the design.

    ``references`` keeps the reference inputs computed so far, so that the
    groups of a sweep share them (one per distinct geometry); it travels
    empty to Dask workers, which fill their own.
    """

    params: Params
    settings: RunSettings
    design: Design
    text_hash: str
    step_choice: StepChoice | None = None
    references: dict[ReferenceKey, ReferenceInputs | MarylandError] = field(
        default_factory=dict, compare=False, repr=False
    )

    @property
    def design_hash(self) -> str:
        """The sweep's identity: the file's text (its design and seed), the step and the
        metric columns its rows hold."""
        identity = {"file": self.text_hash, "dt": self.settings.dt, "metrics": METRIC_COLUMNS}
        return hashlib.sha256(json.dumps(identity).encode()).hexdigest()

    @classmethod
    def from_toml(cls, path: str | Path, dt: float | str | None = None) -> SweepSpec:
        """Parse and check a sweep file; ``dt`` (s, or ``"auto"``) overrides its ``base.dt``."""
        path = Path(path)
        try:
            raw = path.read_bytes()
            data = tomllib.loads(raw.decode("utf-8"))
        except OSError as exc:
            raise ParameterError(f"cannot read sweep file {path}: {exc.strerror}") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ParameterError(f"{path}: not valid TOML: {exc}") from exc
        if dt is not None:
            data.setdefault("base", {})["dt"] = dt
        try:
            return cls._from_mapping(data, path.parent, hashlib.sha256(raw).hexdigest())
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from exc

    @classmethod
    def _from_mapping(cls, data: dict[str, Any], folder: Path, text_hash: str) -> SweepSpec:
        for key in data:
            if key not in ("base", "design", "factor"):
                raise ParameterError(f"unknown table {key}; valid: base, design, factor")
        base = data.get("base", {})
        for key in base:
            if key not in _BASE_KEYS:
                raise ParameterError(f"unknown key base.{key}; valid: {', '.join(_BASE_KEYS)}")
        params = (
            Params.from_toml(folder / base["params"])
            if "params" in base
            else Params.preset(base.get("preset", DEFAULT_PRESET))
        )
        trajectory = load_trajectory(base.get("trajectory", DEFAULT_TRAJECTORY), folder)
        design = Design.from_mapping(data)
        for factor in design.factors:
            if factor.name not in FACTOR_NAMES:
                raise ParameterError(
                    f"factor {factor.name!r} is not sweepable; valid: {', '.join(FACTOR_NAMES)}"
                )
        gains = paper_gains(params)
        controller = Controller(
            gains,
            mode=base.get("mode", DEFAULT_MODE),
            rate=base.get("rate"),
            voltage_limit=float(base.get("voltage_limit", NO_VOLTAGE_LIMIT)),
            feedforward=base.get("feedforward", DEFAULT_FEEDFORWARD),
        )
        step = base.get("dt", DEFAULT_DT)
        if step != AUTO_STEP and (isinstance(step, bool) or not isinstance(step, int | float)):
            raise ParameterError(f"base.dt = {step!r} must be a step in s or {AUTO_STEP!r}")
        settings = RunSettings(
            trajectory, controller, dt=DEFAULT_DT if step == AUTO_STEP else float(step),
            duration=base.get("duration"),
        )  # fmt: skip
        spec = cls(params, settings, design, text_hash)
        return spec.with_automatic_step() if step == AUTO_STEP else spec

    def with_automatic_step(self) -> SweepSpec:
        """This sweep with the step `choose_step` gives for its base case and for the
        design's extreme variants (the rows where a factor takes its least and its
        greatest value): the smallest of them, so that no variant gets an unstable one.
        Extreme variants that cannot run at all (their trajectory leaves the
        workspace) are left to fail in the sweep."""
        cases = [(self.params, self.settings)]
        for row in self.design.extremes():
            variant = self.variant(row)
            cases.append((variant.params, variant_settings(variant, self.settings)))
        choices = [choose_step(Robot(cases[0][0]), cases[0][1])]  # the base case must run
        for params, settings in cases[1:]:
            try:
                choices.append(choose_step(Robot(params), settings))
            except MarylandError:
                continue  # a variant that cannot run fails in the sweep, with its reason
        smallest = min(choices, key=lambda choice: choice.dt)
        return dataclasses.replace(
            self, settings=dataclasses.replace(self.settings, dt=smallest.dt), step_choice=smallest
        )

    def variant(self, row: np.ndarray) -> Variant:
        """The `Variant` of one design row (columns in `Design.names` order)."""
        table = self.variant_table(row[None, :])
        params = Params.from_vector(table.params[0], self.params.name)
        gains = None
        if table.gains is not None and not np.isnan(table.gains[0]).all():
            gains = PIDGains(*table.gains[0])
        offset = table.initial_offset[0] if table.initial_offset is not None else np.zeros(3)
        return Variant(params, gains, (offset[0], offset[1], offset[2]), table.scales()[0])

    def variant_table(self, rows: np.ndarray) -> VariantTable:
        """The variants of design rows ``rows`` (n, factors) as arrays, column by column.

        LQR weights become gains one row at a time (python-control's Riccati
        solver); everything else is array arithmetic.
        """
        columns = dict(zip(self.design.names, np.asarray(rows, dtype=float).T, strict=True))
        n = rows.shape[0]
        params = np.tile(self.params.vector(), (n, 1))
        for name in PARAM_FACTORS:
            if name in columns:
                params[:, PARAM_NAMES.index(name)] = columns[name]
        gains = None
        if any(k in columns for k in WEIGHT_FACTORS):
            Q = np.column_stack(
                [columns.get(f"Q{i}", np.full(n, PAPER_Q[i - 1])) for i in (1, 2, 3)]
            )
            R = columns.get("R", np.full(n, PAPER_R))
            gains = np.array([self._weights_gains(params[k], Q[k], R[k]) for k in range(n)])
        if any(k in columns for k in GAIN_FACTORS):
            if gains is None:
                pid = require_pid(self.settings.controller.gains, "a sweep of the gains")
                gains = np.tile(pid.as_array(), (n, 1))
            for k, name in enumerate(GAIN_FACTORS):
                if name in columns:
                    gains[:, k] = columns[name]
        offsets = None
        if any(k in columns for k in OFFSET_FACTORS):
            offsets = np.column_stack([columns.get(k, np.zeros(n)) for k in OFFSET_FACTORS])
        return VariantTable(
            params, gains, offsets, columns.get("trajectory_scale"), self.params.name
        )

    def _weights_gains(self, vector: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
        """PID gains of LQR weights on a row's single-link model (NaN: its parameters fail)."""
        try:
            model = SingleLinkModel.from_params(Params.from_vector(vector, self.params.name))
            return lqr_pid(model, Q=Q, R=float(R)).gains.as_array()
        except MarylandError:
            return np.full(3, np.inf)  # the batch reports the row's parameter error


def _group_table(
    spec: SweepSpec,
    indices: np.ndarray,
    inputs: np.ndarray,
    batch: BatchResult | None,
    failure: str = "",
) -> pa.Table:
    """The rows of one group: the variants' inputs, status, failure and metrics.

    ``batch`` None marks every variant failed with ``failure``.
    """
    count = len(indices)
    metrics = np.full((count, len(METRIC_COLUMNS)), np.nan)
    failures = [failure] * count
    if batch is not None:
        failures = [f or "" for f in batch.failures]
        for k, m in enumerate(batch.metrics):
            if m is not None:
                metrics[k] = list(m.columns().values())
    columns: dict[str, object] = {"variant": np.asarray(indices, dtype=np.int64)}
    columns.update(zip(spec.design.names, np.asarray(inputs, dtype=float).T, strict=True))
    columns["status"] = ["failed" if f else "ok" for f in failures]
    columns["failure"] = failures
    columns.update(zip(METRIC_COLUMNS, metrics.T, strict=True))
    return pa.table(columns, schema=schema(spec.design.names, spec.design_hash))


def evaluate_group(spec: SweepSpec, indices: np.ndarray, threads: int | None = None) -> pa.Table:
    """Run the design's variants ``indices`` (increasing); their rows.

    The unit of work both locally and on a Dask worker, so results are the
    same wherever it runs; it writes nothing.
    """
    indices = np.asarray(indices, dtype=np.int64)
    start = int(indices[0])
    inputs = spec.design.rows(start, int(indices[-1]) + 1)[indices - start]
    batch = simulate_table(
        spec.variant_table(inputs), spec.settings, group_size=len(indices), threads=threads,
        references=spec.references,
    )  # fmt: skip
    return _group_table(spec, indices, inputs, batch)


def _failed_group(spec: SweepSpec, indices: np.ndarray, reason: str) -> pa.Table:
    """The rows of a group whose task failed as a whole, each with the reason."""
    start = int(indices[0])
    inputs = spec.design.rows(start, int(indices[-1]) + 1)[indices - start]
    return _group_table(spec, indices, inputs, None, reason)


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    group_size: int = DEFAULT_GROUP_SIZE,
    progress: bool | Callable[[int, int], None] = False,
    scheduler: str | None = None,
    threads: int | None = None,
    csv: bool | None = None,
) -> Path:
    """Run (or resume) a sweep into ``out_dir``; returns the folder.

    Rows go to the Parquet parts of `.sweep_store.SweepStore` as groups
    finish; a variant already there is not run again.

    Parameters
    ----------
    group_size : int
        Variants per group: one executor call, one task on a cluster.
    progress : bool or callable
        True: a progress bar on stderr (finished/total, rate, time left,
        failures); a callable is called after each group with the numbers of
        variants finished and failed so far (this run's and earlier ones').
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``): groups run on its
        workers, a few per worker thread in flight. Default: here, the
        groups' runs threaded over the cores.
    threads : int, optional
        Local runs only: threads per group (default one per core).
    csv : bool, optional
        Write ``sweep.csv`` at the end: default for sweeps up to `CSV_ROWS`
        variants.

    Raises
    ------
    ParameterError
        A bad group size, a folder holding another sweep, a scheduler that
        does not answer.
    """
    if isinstance(group_size, bool) or not isinstance(group_size, int) or group_size < 1:
        raise ParameterError(f"group_size = {group_size!r} must be a positive whole number")
    out_dir = Path(out_dir)
    size = spec.design.size
    store = SweepStore(out_dir, spec.design_hash, size, spec.design.names)
    done = store.finished()
    todo = np.flatnonzero(~done)
    groups = [todo[k : k + group_size] for k in range(0, todo.size, group_size)]
    bar = _progress_bar(size, int(done.sum())) if progress is True else None
    finished, failed = int(done.sum()), 0
    try:
        results = (
            ((g, evaluate_group(spec, g, threads)) for g in groups)
            if scheduler is None
            else _distributed_results(scheduler, spec, groups)
        )
        for group, rows in results:
            store.append(rows)
            finished += len(group)
            failed += rows.num_rows - pc.sum(pc.equal(rows["status"], "ok")).as_py()
            if bar is not None:
                bar.update(len(group))
                bar.set_postfix(failed=failed, refresh=False)
            elif callable(progress):
                progress(finished, failed)
    finally:
        store.flush()  # what finished is kept, even when interrupted
        if bar is not None:
            bar.close()
    if csv or (csv is None and size <= CSV_ROWS):
        store.write_csv()
    return out_dir


def _progress_bar(total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, smoothing=0.1,
                dynamic_ncols=True)  # fmt: skip


#: How long to wait for a Dask scheduler to answer, s.
SCHEDULER_TIMEOUT = 15.0


def _distributed_results(
    scheduler: str, spec: SweepSpec, groups: list[np.ndarray]
) -> Iterator[tuple[np.ndarray, pa.Table]]:
    """Groups evaluated on a Dask cluster, yielded as they finish.

    A few groups per worker thread are in flight; a new one goes out as one
    comes back, so the client holds at most those. Each task runs one group
    on one thread (the workers are the parallelism) and returns its rows,
    which only the client writes: a task retried after its worker died cannot
    add a row twice. A task that raises fails its group's variants with the
    reason; a worker that keeps dying on one group (Dask's KilledWorker)
    likewise.
    """
    from distributed import Client, as_completed

    try:
        client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT}s")
    except (OSError, TimeoutError) as exc:
        raise ParameterError(
            f"cannot reach the Dask scheduler at {scheduler} within {SCHEDULER_TIMEOUT:g} s "
            f"({exc}): start it, or leave out --scheduler to run here"
        ) from exc
    with client:
        shared = client.scatter(spec, broadcast=True)
        in_flight = max(2, 3 * sum(client.nthreads().values()))
        waiting = iter(groups)
        owner: dict = {}
        finished = as_completed()

        def submit() -> None:
            group = next(waiting, None)
            if group is not None:
                future = client.submit(evaluate_group, shared, group, 1, pure=False)
                owner[future] = group
                finished.add(future)

        for _ in range(in_flight):
            submit()
        for future in finished:
            group = owner.pop(future)
            try:
                rows = future.result()
            except Exception as exc:  # the group's task failed as a whole: say why, go on
                rows = _failed_group(
                    spec, group, f"the group's task failed: {type(exc).__name__}: {exc}"
                )
            submit()
            yield group, rows
