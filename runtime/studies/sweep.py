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
    distribution = "uniform"     # m_p, I_m; the friction's viscous .. smoothing_velocity
    low = 0.37                   # for all joints or viscous_1 .. for one), a gain (K_i, K_p,
    high = 0.45                  # K_d), an LQR weight (Q1, Q2, Q3, R, c_d) or a numeric
                                 # setting of the run (K_m, voltage_limit, rate,
                                 # derivative_filter, armature_R .., torque_limit,
                                 # current_limit, offset_x .., trajectory_scale)

A variant is the run ``maryland simulate`` makes with the base's settings
and the variant's values, checked by the same rules: a variant a single run
would refuse fails with its reason, and the sweep goes on. Without ``gains``
in the base each variant's PID is designed as a single run designs it (the
paper's LQR on its own single-link model, with its Q, R, c_d and K_m;
`..sim.design.single_link.lqr_pid_many` designs all the rows of a group at once),
and gain factors then replace entries of the design; with ``gains`` one
controller is held across the design, as a robustness study wants.

Results go to the folder's Parquet parts as groups finish (`.sweep_store`:
one row per variant, its inputs, ``status`` ("ok" or "failed"), ``failure``
and the metrics), and, for sweeps up to 100,000 variants, to ``sweep.csv``
at the end; ``maryland sweep`` also draws ``sweep_summary.png``
(`..outputs.plots.sweep_summary`). `load_sweep` reads them back. Running the
same file again into the same folder skips the variants already finished (an
interrupted sweep resumes) and refuses a folder holding a different design.
The design is generated a stretch at a time (`.designs.Design.rows`), and
which variants are done is a bit each (`.sweep_store.SweepStore.finished`),
so the sweep's memory grows by an eighth of a byte a variant (and, for a
Latin hypercube, 8 bytes a variant a factor); a design of more than
`.designs.MAX_VARIANTS` variants is refused unless allowed (``max_variants``,
``--max-variants``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ..choices import ControllerDesign
from ..errors import MarylandError, ParameterError
from ..fileio import read_toml
from ..loop.metrics import METRIC_COLUMNS
from ..loop.settings import GAIN_NAMES
from ..model.params import (
    FIELD_UNITS,
    FRICTION_KEYS,
    FRICTION_NAMES,
    FRICTION_UNITS,
    LENGTH_KEYS,
    LENGTH_NAMES,
    MASS_NAMES,
    PARAM_NAMES,
    ZERO_OFFSET_NAMES,
    Params,
    field_key,
    invalid_rows,
)
from ..model.robot import Robot
from ..sim.analysis.step_choice import StepChoice, choose_step
from ..sim.design.single_link import (
    design_link,
    error_state_space_many,
    gravity_of,
    inertia_and_gravity,
    lqr_pid_many,
)
from ..sim.execution.inputs import ReferenceInputs
from ..sim.execution.noise import variant_seeds
from ..sim.run_spec import RunSpec
from ..sim.setup.settings import (
    AUTO_STEP,
    DEFAULT_DT,
    PAPER_Q,
    PAPER_R,
    ROW_SETTINGS,
    SETTINGS,
    RunSettings,
    check_varied,
    record_defaults,
)
from ..sim.setup.trajectory import value_key
from .designs import MAX_VARIANTS, Design
from .interrupts import DeferredSignals
from .sweep_store import CSV_ROWS, SEED_COLUMN, SweepStore, schema
from .variants import (
    DEFAULT_GROUP_SIZE,
    Outcome,
    ReferenceKey,
    VariantTable,
    invalid_rows_of,
    simulate_batch,
)

#: The parameters a sweep varies (phi and gravity are vectors: not factors): a length for
#: the three limbs (``b``) or one (``b_2``), a mass.
PARAM_FACTORS = (*LENGTH_KEYS, *LENGTH_NAMES, "zero_offset", *ZERO_OFFSET_NAMES, *MASS_NAMES)
#: The per-limb factors a key of which sets the three limbs' entries (``b``: b_1..b_3).
_LIMB_KEYS = (*LENGTH_KEYS, "zero_offset")
#: The joints' friction a sweep varies: an entry of the law for the three joints
#: (``viscous``) or for one (``viscous_2``).
FRICTION_FACTORS = (*FRICTION_KEYS, *FRICTION_NAMES)
#: The inputs of the PID's LQR design besides the parameters: its weights and damping.
DESIGN_FACTORS = ("Q1", "Q2", "Q3", "R", "c_d")
#: Every factor a sweep may vary: parameters, design inputs, and the run's numeric settings.
FACTOR_NAMES = (*PARAM_FACTORS, *FRICTION_FACTORS, *DESIGN_FACTORS, *ROW_SETTINGS)
#: What the single-link design reads: these varying make each variant design its own PID.
_DESIGNED_FROM = ("a", "a_1", "a_2", "a_3", *MASS_NAMES, *DESIGN_FACTORS, "K_m")
#: The unit of each factor, as axes label it ("-": a ratio or a weight).
FACTOR_UNITS: dict[str, str] = {
    **{name: FIELD_UNITS[field_key(name)] for name in PARAM_FACTORS},
    **FRICTION_UNITS,
    **{name: SETTINGS[name].unit for name in (*DESIGN_FACTORS, *ROW_SETTINGS)},
}


def _set_friction(params: np.ndarray, columns: dict[str, np.ndarray], static_follows: bool) -> None:
    """Write the friction factors among ``columns`` into the rows' parameter vectors
    ``params`` (n, len(PARAM_NAMES)): a law entry's column into its three joints', a
    joint's into its own. Where the base gave no static torque (``static_follows``) and no
    factor sets one, it stays equal to the Coulomb torque, as a parameter file without
    ``static`` has it."""
    for key in FRICTION_KEYS:
        for i in (1, 2, 3):
            for name in (key, f"{key}_{i}"):  # the joint's own after the three joints'
                if name in columns:
                    params[:, PARAM_NAMES.index(f"{key}_{i}")] = columns[name]
    if static_follows:
        for i in (1, 2, 3):
            if "static" not in columns and f"static_{i}" not in columns:
                params[:, PARAM_NAMES.index(f"static_{i}")] = params[
                    :, PARAM_NAMES.index(f"coulomb_{i}")
                ]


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
    step_choice : StepChoice or None
    """

    base: RunSpec
    params: Params
    settings: RunSettings
    design: Design
    step_choice: StepChoice | None = None
    references: dict[ReferenceKey, ReferenceInputs | MarylandError] = field(
        default_factory=dict, compare=False, repr=False
    )

    @property
    def design_hash(self) -> str:
        """The sweep's identity, over what it parsed to (not the file's text: a comment or a
        reordered key is the same sweep): the base as written, its robot, its run's
        settings and trajectory by value, the design and the metric columns its rows hold.
        A setting at its default is left out of it, so that a sweep written before a new
        setting existed keeps its identity (and resumes) after."""
        defaults = record_defaults()
        settings = {
            key: value for key, value in self.settings.record().items()
            if key not in defaults or value != defaults[key]
        }  # fmt: skip
        identity = {
            "base": self.base.given(),
            "params": self.params.vector().tolist(),
            "settings": settings,
            "trajectory": repr(value_key(self.settings.trajectory)),
            "design": dataclasses.asdict(self.design),
            "metrics": METRIC_COLUMNS,
        }
        text = json.dumps(identity, default=str, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    @classmethod
    def from_toml(
        cls, path: str | Path, dt: float | str | None = None, max_variants: int = MAX_VARIANTS
    ) -> SweepSpec:
        """Parse and check a sweep file; ``dt`` (s, or ``"auto"``) overrides its ``base.dt``;
        a design of more than ``max_variants`` variants is refused (`Design.check_size`)."""
        path = Path(path)
        data = read_toml(path, "sweep")
        if dt is not None:
            data.setdefault("base", {})["dt"] = dt
        return cls.from_mapping(data, path, max_variants)

    @classmethod
    def from_mapping(
        cls, data: dict[str, Any], path: str | Path, max_variants: int = MAX_VARIANTS
    ) -> SweepSpec:
        """A sweep from the tables of file ``path`` as read (its errors name the file; its
        relative paths are from the file's folder)."""
        path = Path(path)
        try:
            return cls._from_mapping(data, path.parent, max_variants)
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from exc

    @classmethod
    def _from_mapping(cls, data: dict[str, Any], folder: Path, max_variants: int) -> SweepSpec:
        for key in data:
            if key not in ("base", "design", "factor"):
                raise ParameterError(f"unknown table {key}; valid: base, design, factor")
        table = data.get("base", {})
        if not isinstance(table, dict):
            raise ParameterError(f"base must be a table ([base]), got {table!r}")
        base = RunSpec.from_mapping(table, folder, where="base.")
        design = Design.from_mapping(data, max_variants)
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
        given: dict[str, Any] = {
            "dt": DEFAULT_DT if automatic else base.dt,
            "trajectory_scale": 1.0 if "trajectory_scale" in varied else base.trajectory_scale,
        }  # a factor's values are the scale itself, not a factor of the base's
        template = dataclasses.replace(base, **given)
        params = base.load_params()
        settings = template.resolve(params).settings
        check_varied([n for n in design.names if n in ROW_SETTINGS], settings)
        spec = cls(base, params, settings, design)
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

    def variant_table(self, rows: np.ndarray, variants: np.ndarray | None = None) -> VariantTable:
        """The variants of design rows ``rows`` (n, factors) as a table, column by column;
        given their indices ``variants`` (n,), each with its noise seed
        (`..sim.execution.noise.variant_seeds` of the base's seed), else the base's.

        Without ``base.gains`` and with a factor the PID's design reads (the
        masses, ``a``, ``K_m``, the weights, ``c_d``), every row designs its own
        (`_designed_gains`); gain factors then replace entries of the gains.
        """
        columns = dict(zip(self.design.names, np.asarray(rows, dtype=float).T, strict=True))
        n = rows.shape[0]
        params = np.tile(self.params.vector(), (n, 1))
        for name in PARAM_FACTORS:
            if name in columns:  # a length's or zero's key sets its three limbs'
                entries = [f"{name}_{i}" for i in (1, 2, 3)] if name in _LIMB_KEYS else [name]
                params[:, [PARAM_NAMES.index(entry) for entry in entries]] = columns[name][:, None]
        _set_friction(params, columns, self.params.friction.static is None)
        settings = {name: columns[name] for name in ROW_SETTINGS if name in columns}
        failures = None
        designs = self.base.gains is None and self.base.controller is ControllerDesign.PID
        if designs and any(name in columns for name in _DESIGNED_FROM):
            gains, failures = self._designed_gains(params, columns)
            for k, name in enumerate(GAIN_NAMES):
                settings.setdefault(name, gains[:, k])
        seeds = None if variants is None else variant_seeds(self.settings.seed, variants)
        return VariantTable(params, settings, failures, self.params.name, seeds=seeds)

    def _designed_gains(
        self, params: np.ndarray, columns: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, tuple[str | None, ...]]:
        """Each row's PID by the base's design (the paper's LQR on the row's single-link
        model, `..sim.design.single_link.lqr_pid_many`), and per row the reason a design input is
        refused (NaN gains there; the rows whose parameters are refused are left to the
        batch, which names them)."""
        n = params.shape[0]
        base = self.base
        given: dict[str, Any] = {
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
            entry = {name: params[usable, PARAM_NAMES.index(name)] for name in MASS_NAMES}
            links = params[usable][:, [PARAM_NAMES.index(f"a_{i}") for i in (1, 2, 3)]]
            alpha, beta = inertia_and_gravity(
                design_link(links), entry["m_a"], entry["m_b"], entry["m_p"], entry["I_m"],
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
    outcomes: list[Outcome] | None,
    failure: str = "",
) -> pa.Table:
    """The rows of one group: the variants' inputs, status, failure and metrics.

    ``outcomes`` None marks every variant failed with ``failure``.
    """
    count = len(indices)
    metrics = np.full((count, len(METRIC_COLUMNS)), np.nan)
    failures = [failure] * count
    if outcomes is not None:
        failures = [outcome.failure or "" for outcome in outcomes]
        for k, outcome in enumerate(outcomes):
            if outcome.metrics is not None:
                metrics[k] = list(outcome.metrics.columns().values())
    columns: dict[str, object] = {"variant": np.asarray(indices, dtype=np.int64)}
    columns.update(zip(spec.design.names, np.asarray(inputs, dtype=float).T, strict=True))
    columns["status"] = ["failed" if f else "ok" for f in failures]
    columns["failure"] = failures
    columns[SEED_COLUMN] = variant_seeds(spec.settings.seed, indices)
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
    outcomes = simulate_batch(
        spec.variant_table(inputs, indices), spec.settings, group_size=len(indices),
        threads=threads,
        references=spec.references,
    )  # fmt: skip
    return _group_table(spec, indices, inputs, outcomes)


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
    import pyarrow.compute as pc  # on use: a tenth of a second of every command's start

    if isinstance(group_size, bool) or not isinstance(group_size, int) or group_size < 1:
        raise ParameterError(f"group_size = {group_size!r} must be a positive whole number")
    if scheduler is not None:
        check_scheduler(scheduler)
    out_dir = Path(out_dir)
    size = spec.design.size
    store = SweepStore(out_dir, spec.design_hash, size, spec.design.names)
    done = store.finished()
    finished, failed = int(np.bitwise_count(done).sum()), 0

    groups = _groups(done, size, group_size)
    bar = _Progress(size, finished) if progress is True else None
    try:
        results = (
            ((g, evaluate_group(spec, g, threads)) for g in groups)
            if scheduler is None
            else _distributed_results(scheduler, spec, groups)
        )
        with DeferredSignals() as signals:  # an interrupt stops between groups
            for group, rows in results:
                store.append(rows)
                finished += len(group)
                failed += rows.num_rows - pc.sum(pc.equal(rows["status"], "ok")).as_py()
                if bar is not None:
                    bar.update(len(group), failed)
                elif callable(progress):
                    progress(finished, failed)
                signals.checkpoint()
    finally:
        store.flush()  # what finished is kept, even when interrupted
        if bar is not None:
            bar.close()
    if csv or (csv is None and size <= CSV_ROWS):
        store.write_csv()
    return out_dir


#: Variants whose done-bits are unpacked at once to find the next groups.
_SCAN = 1 << 20


def _groups(done: np.ndarray, size: int, group_size: int) -> Iterator[np.ndarray]:
    """The variants not ``done`` (packed bits, `.sweep_store.SweepStore.finished`) in groups
    of ``group_size``, in order, found `_SCAN` variants at a time (the same groups as
    slicing the whole list, without holding it)."""
    waiting = np.empty(0, dtype=np.int64)
    for start in range(0, size, _SCAN):
        stop = min(start + _SCAN, size)
        bits = np.unpackbits(done[start // 8 : -(-stop // 8)], bitorder="little")[: stop - start]
        waiting = np.concatenate([waiting, start + np.flatnonzero(bits == 0)])
        whole = waiting.size // group_size * group_size
        for k in range(0, whole, group_size):
            yield waiting[k : k + group_size]
        waiting = waiting[whole:]
    if waiting.size:
        yield waiting


#: Seconds between the progress lines written where stderr is not a terminal (a log).
PROGRESS_SECONDS = 30.0


class _Progress:
    """A sweep's progress on stderr: tqdm's bar on a terminal; in a log, a line every
    `PROGRESS_SECONDS` from the first group's (a bar's redraws are noise there; the command
    sums up the end)."""

    def __init__(self, total: int, initial: int) -> None:
        self.total, self.done, self.failed = total, initial, 0
        self.start, self.initial = time.monotonic(), initial
        self.last: float | None = None
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="run", file=sys.stderr,
                            smoothing=0.1, dynamic_ncols=True)  # fmt: skip

    def update(self, count: int, failed: int) -> None:
        self.done, self.failed = self.done + count, failed
        if self.bar is not None:
            self.bar.set_postfix(failed=failed, refresh=False)
            self.bar.update(count)
        elif self.last is None or time.monotonic() - self.last >= PROGRESS_SECONDS:
            self._line()  # the first group's at once: the sweep is under way, at this rate

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def _line(self) -> None:
        now = time.monotonic()
        self.last = now
        rate = (self.done - self.initial) / max(now - self.start, 1e-9)
        print(f"maryland sweep: {self.done:,} of {self.total:,} variants ({self.failed:,} "
              f"failed), {rate:.0f} runs/s", file=sys.stderr, flush=True)  # fmt: skip


#: How long to wait for a Dask scheduler to answer, s.
SCHEDULER_TIMEOUT = 15.0


def check_scheduler(address: str) -> None:
    """Refuse what is not a Dask scheduler's address (Dask's own parser), before any work.

    Raises
    ------
    ParameterError
        Naming the address, why, and what one looks like.
    """
    from distributed.comm import get_address_host_port

    try:
        get_address_host_port(address)
    except (ValueError, TypeError) as exc:
        raise ParameterError(
            f"--scheduler {address!r} is not a Dask scheduler address ({exc}); e.g. "
            "tcp://10.0.0.5:8786"
        ) from exc


def _distributed_results(
    scheduler: str, spec: SweepSpec, groups: Iterator[np.ndarray]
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
