"""Parameter sweeps and Monte Carlo studies from a TOML file (``maryland sweep``).

A sweep file names a base case, a design and its factors::

    [base]                       # a run, in the settings of `..sim.run_spec.RunSpec`
    preset = "maryland"          # or params = "robot.toml"
    trajectory = "paper"         # or a trajectory TOML file
    duration = 18.283            # s, optional
    dt = 0.001                   # s, optional; "auto": the largest stable, accurate step
                                 # for the base case and the design's extreme variants
    mode = "discrete"            # the controller, optional, as `maryland simulate`'s
    rate = 1000.0                # Hz
    voltage_limit = 24.0         # V
    # gains = [10.0, 16.78, 10.03]   hold one controller for every variant (see below)

    [design]
    kind = "lhs"                 # grid | random | lhs
    samples = 200
    seed = 1

    [[factor]]
    name = "m_p"                 # any of `FACTOR_NAMES`: a parameter (a .. f, m_a, m_b,
    distribution = "uniform"     # m_p, I_m), a gain (K_i, K_p, K_d), an LQR weight (Q1, Q2,
    low = 0.37                   # Q3, R, c_d) or a numeric setting of the run (K_m,
    high = 0.45                  # voltage_limit, rate, derivative_filter, armature_R ..,
                                 # offset_x .., trajectory_scale)

A variant is the run ``maryland simulate`` makes with the base's settings
and the variant's values, checked by the same rules: a variant a single run
would refuse fails with its reason, and the sweep goes on. Without ``gains``
in the base each variant's PID is designed as a single run designs it (the
paper's LQR on its own single-link model, with its Q, R, c_d and K_m;
`..sim.single_link.lqr_pid_many` designs all the rows of a group at once),
and gain factors then replace entries of the design; with ``gains`` one
controller is held across the design, as a robustness study wants.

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

from ..choices import ControllerDesign
from ..errors import MarylandError, ParameterError
from ..loop.metrics import METRIC_COLUMNS
from ..model.params import FIELD_UNITS, MASS_NAMES, PARAM_NAMES, Params, invalid_rows
from ..model.robot import Robot
from ..sim.run_inputs import ReferenceInputs
from ..sim.run_spec import RunSpec
from ..sim.settings import (
    AUTO_STEP,
    DEFAULT_DT,
    GAIN_NAMES,
    PAPER_Q,
    PAPER_R,
    ROW_SETTINGS,
    SETTINGS,
    RunSettings,
)
from ..sim.single_link import (
    error_state_space_many,
    gravity_of,
    inertia_and_gravity,
    lqr_pid_many,
)
from ..sim.step_choice import StepChoice, choose_step
from .batch import (
    DEFAULT_GROUP_SIZE,
    BatchResult,
    ReferenceKey,
    VariantTable,
    check_columns,
    invalid_rows_of,
    simulate_table,
)
from .designs import Design
from .sweep_store import CSV_ROWS, SweepStore, schema

#: The parameters a sweep varies (phi and gravity are vectors: not factors).
PARAM_FACTORS = ("a", "b", "d", "e", "r", "h", "s", "f", *MASS_NAMES)
#: The inputs of the PID's LQR design besides the parameters: its weights and damping.
DESIGN_FACTORS = ("Q1", "Q2", "Q3", "R", "c_d")
#: Every factor a sweep may vary: parameters, design inputs, and the run's numeric settings.
FACTOR_NAMES = (*PARAM_FACTORS, *DESIGN_FACTORS, *ROW_SETTINGS)
#: What the single-link design reads: these varying make each variant design its own PID.
_DESIGNED_FROM = ("a", *MASS_NAMES, *DESIGN_FACTORS, "K_m")
#: The unit of each factor, as axes label it ("-": a ratio or a weight).
FACTOR_UNITS: dict[str, str] = {
    **{name: FIELD_UNITS[name] for name in PARAM_FACTORS},
    **{name: SETTINGS[name].unit for name in (*DESIGN_FACTORS, *ROW_SETTINGS)},
}


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file: the base run, its robot and settings, and the design.

    ``references`` keeps the reference inputs computed so far, so that the
    groups of a sweep share them (one per distinct geometry); it travels
    empty to Dask workers, which fill their own.

    Attributes
    ----------
    base : RunSpec
        The ``[base]`` table, as written (``dt`` may be ``"auto"``).
    params : Params
        The base robot.
    settings : RunSettings
        The base run, every variant's template (its step chosen when ``auto``).
    design : Design
    text_hash : str
    step_choice : StepChoice or None
    """

    base: RunSpec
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
        table = data.get("base", {})
        if not isinstance(table, dict):
            raise ParameterError(f"base must be a table ([base]), got {table!r}")
        base = RunSpec.from_mapping(table, folder, where="base.")
        design = Design.from_mapping(data)
        for factor in design.factors:
            if factor.name not in FACTOR_NAMES:
                raise ParameterError(
                    f"factor {factor.name!r} is not sweepable; valid: {', '.join(FACTOR_NAMES)}"
                )
        varied = set(design.names)
        if base.gains is not None and varied & set(DESIGN_FACTORS):
            raise ParameterError(
                f"factors {sorted(varied & set(DESIGN_FACTORS))} design the PID, but base.gains "
                "hold it fixed: leave out base.gains, or these factors"
            )
        coupled = base.controller is ControllerDesign.LQR_COUPLED
        if coupled and varied & {*GAIN_NAMES, *DESIGN_FACTORS}:
            raise ParameterError(
                "a sweep varies the independent-joint PID's gains and design; controller = "
                "lqr-coupled has gain matrices: sweep its other settings, or use the pid"
            )
        automatic = base.dt == AUTO_STEP
        template = dataclasses.replace(
            base,
            dt=DEFAULT_DT if automatic else base.dt,
            trajectory_scale=1.0 if "trajectory_scale" in varied else base.trajectory_scale,
        )  # a factor's values are the scale itself, not a factor of the base's
        params = base.load_params()
        settings = template.resolve(params).settings
        check_columns([n for n in design.names if n in ROW_SETTINGS], settings)
        spec = cls(base, params, settings, design, text_hash)
        return spec.with_automatic_step() if automatic else spec

    def with_automatic_step(self) -> SweepSpec:
        """This sweep with the step `choose_step` gives for its base case and for the
        design's extreme variants (the rows where a factor takes its least and its
        greatest value): the smallest of them, so that no variant gets an unstable one.
        Extreme variants that cannot run at all (a single run refuses them, or their
        trajectory leaves the workspace) are left to fail in the sweep."""
        cases = [(self.params, self.settings)]
        extremes = self.design.extremes()
        if len(extremes):
            table = self.variant_table(extremes)
            failures = invalid_rows_of(table, self.settings)
            cases += [
                (table.params_of(i), table.settings_of(i, self.settings))
                for i in range(len(table))
                if failures[i] is None
            ]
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

    def variant_table(self, rows: np.ndarray) -> VariantTable:
        """The variants of design rows ``rows`` (n, factors) as a table, column by column.

        Without ``base.gains`` and with a factor the PID's design reads (the
        masses, ``a``, ``K_m``, the weights, ``c_d``), every row designs its own
        (`_designed_gains`); gain factors then replace entries of the gains.
        """
        columns = dict(zip(self.design.names, np.asarray(rows, dtype=float).T, strict=True))
        n = rows.shape[0]
        params = np.tile(self.params.vector(), (n, 1))
        for name in PARAM_FACTORS:
            if name in columns:
                params[:, PARAM_NAMES.index(name)] = columns[name]
        settings = {name: columns[name] for name in ROW_SETTINGS if name in columns}
        failures = None
        designs = self.base.gains is None and self.base.controller is ControllerDesign.PID
        if designs and any(name in columns for name in _DESIGNED_FROM):
            gains, failures = self._designed_gains(params, columns)
            for k, name in enumerate(GAIN_NAMES):
                settings.setdefault(name, gains[:, k])
        return VariantTable(params, settings, failures, self.params.name)

    def _designed_gains(
        self, params: np.ndarray, columns: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, tuple[str | None, ...]]:
        """Each row's PID by the base's design (the paper's LQR on the row's single-link
        model, `..sim.single_link.lqr_pid_many`), and per row the reason a design input is
        refused (NaN gains there; the rows whose parameters are refused are left to the
        batch, which names them)."""
        n = params.shape[0]
        base = self.base
        given = {
            "Q1": (base.Q or PAPER_Q)[0], "Q2": (base.Q or PAPER_Q)[1],
            "Q3": (base.Q or PAPER_Q)[2], "R": PAPER_R if base.R is None else base.R,
            "c_d": 0.0 if base.c_d is None else base.c_d, "K_m": base.K_m,
        }  # fmt: skip
        inputs = {name: columns.get(name, np.full(n, value)) for name, value in given.items()}
        failures: list[str | None] = [None] * n
        usable = ~invalid_rows(params) & ~np.isnan(params).any(axis=1)
        for name, values in inputs.items():
            refused = ~SETTINGS[name].valid(values)
            for i in np.flatnonzero(refused & usable):
                failures[i] = failures[i] or SETTINGS[name].message(float(values[i]))
            usable &= ~refused
        gains = np.full((n, 3), np.nan)
        if usable.any():
            entry = {name: params[usable, PARAM_NAMES.index(name)] for name in ("a", *MASS_NAMES)}
            alpha, beta = inertia_and_gravity(
                entry["a"], entry["m_a"], entry["m_b"], entry["m_p"], entry["I_m"],
                gravity_of(self.params),
            )  # fmt: skip
            A, B = error_state_space_many(alpha, beta, inputs["c_d"][usable], inputs["K_m"][usable])
            weights = np.column_stack([inputs[name][usable] for name in ("Q1", "Q2", "Q3")])
            gains[usable] = lqr_pid_many(A, B, weights, inputs["R"][usable])
        return gains, tuple(failures)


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
