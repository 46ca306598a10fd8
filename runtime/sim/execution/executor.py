"""The one run executor: prepared runs through compiled whole-run calls.

A single run and a batch take this path alike (a single run is a group of
one). Three engines run them, the first the default:

- ``generated``: the whole-run C of ``generated/maryland_run.c``
  (`.whole_run_c`), W runs per call in vector lanes, the metrics accumulated
  in C, the traces written only for the runs that ask; lane groups spread
  over ``threads`` threads. Batches use the CPU's widest build, single runs
  the scalar one (a lane-wide call costs the time of W runs). The lanes do
  not interact, so a run's numbers do not depend on its neighbours; they may
  differ from the scalar build's in the last bits (the vector maths library's
  sin, cos and atan2 are not bitwise libm's).
- ``casadi``: CasADi's C for the same step (`...loop.graph`), a ``mapaccum``
  of `STEPS_PER_CHUNK` steps compiled into the cache and a ``mapaccum`` of
  whole chunks over that (padded with the last reference row, the extra steps
  dropped), mapped over the group with threads. The reference the generated
  runs are tested against, and the fallback where they do not build.
- ``casadi-vm``: the same in CasADi's virtual machine, without a compiler.

(`...choices.Engine` names them.)

A coupled controller (`..setup.settings.CoupledGains`) has no whole-run C: its runs
take the ``casadi`` engine whatever was asked.

A run whose state became non-finite is marked with `divergence_message`, and
only that run.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Iterable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...choices import Engine, parse_choice
from ...loop.graph import build_step
from ...loop.metrics import DIVERGED_STEP, RUN_COLUMNS, Metrics, metric_row
from ...loop.structure import (
    OUTPUTS,
    LoopStructure,
    limit_entries,
    needs_general,
    period_steps_of,
)
from ...model.compiled import compile_cached
from ...model.fastcall import BufferedFunction
from .inputs import RunBatch
from .whole_run_c import RunLibrary, batch_lanes, load_run_library, thread_pool

#: Steps per compiled chunk of CasADi's path: the chunk's loop runs in C;
#: runs are padded to whole chunks (at most STEPS_PER_CHUNK - 1 extra steps,
#: dropped from the results).
STEPS_PER_CHUNK = 256
#: The metrics row's column that says where a run diverged (-1: it did not).
_DIVERGED = RUN_COLUMNS.index(DIVERGED_STEP)


@dataclass(frozen=True)
class RunTraces:
    """A run's rows t_0 .. t_N.

    Attributes
    ----------
    states : dict of str to ndarray
        `LoopStructure.state` by name, each (N + 1, 3), the initial state first.
    outputs : dict of str to ndarray
        `OUTPUTS` by name, each (N + 1, width); ``residual`` is (N + 1,).

    Views of the buffer the run wrote (no copies).
    """

    states: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]


@dataclass(frozen=True)
class BatchOutput:
    """What the runs of a batch produced.

    Attributes
    ----------
    metrics : ndarray, shape (n, len(RUN_COLUMNS))
        Per run, in `RUN_COLUMNS` order (not meaningful where the run failed).
    failures : list of str or None
        `divergence_message` where the state became non-finite.
    traces : dict of int to RunTraces
        The runs whose traces were asked for (of a run that failed, its rows
        before the divergence).
    engine : Engine
        What ran them (``generated`` falls back to ``casadi`` where it does not
        build).
    wall_time : float, s
        Each run's share of the compiled calls.
    steps : int
    """

    metrics: np.ndarray
    failures: list[str | None]
    traces: dict[int, RunTraces]
    engine: Engine
    wall_time: float
    steps: int

    def metrics_of(self, run: int) -> Metrics | None:
        """The metrics of run ``run``, or None where it failed."""
        if self.failures[run] is not None:
            return None
        return Metrics.of_row(self.metrics[run], self.steps, self.wall_time)


def divergence_message(t: float) -> str:
    """How a run whose state became non-finite at ``t`` (s) is reported in a batch (a
    single run names the likely cause: `..analysis.diagnosis`)."""
    return (
        f"diverged at t = {t:.4f} s (non-finite state): the gains, the voltage limit, the "
        "controller rate or the step (simulate the variant alone for the likely cause)"
    )


def execute(
    batch: RunBatch,
    engine: Engine | str = Engine.GENERATED,
    threads: int = 1,
    traces: bool | Iterable[int] = True,
    lanes: int | None = None,
) -> BatchOutput:
    """Run the runs of ``batch``.

    Parameters
    ----------
    engine : Engine or {"generated", "casadi", "casadi-vm"}
    threads : int
        Threads over the runs (lane groups, or CasADi's map).
    traces : bool or iterable of int
        Which runs' traces to return: all, none, or these indices.
    lanes : int, optional
        The build of the generated engine: default the CPU's widest
        (`.whole_run_c.batch_lanes`); single runs pass 1.
    """
    engine = parse_choice(Engine, "engine", engine)
    count = len(batch)
    wanted = set(range(count)) if traces is True else set() if traces is False else set(traces)
    if engine is Engine.GENERATED and batch.structure.coupled:
        engine = Engine.CASADI  # the generated runs are the independent-joint PID's
    if engine is Engine.GENERATED:
        library = load_run_library(batch_lanes() if lanes is None else lanes)
        if library is not None:
            return _execute_generated(library, batch, threads, wanted)
        engine = Engine.CASADI  # load_run_library has warned
    return _execute_casadi(batch, engine, threads, wanted)


def _execute_generated(
    library: RunLibrary, batch: RunBatch, threads: int, wanted: set[int]
) -> BatchOutput:
    # Runs that share a reference go side by side, so that their lanes share it too; runs
    # of an ideal robot (frictionless, its driver unlimited) apart, in the ideal
    # specialisation (`LoopStructure.ideal`): a run's numbers do not depend on its
    # neighbours'.
    general = needs_general(batch.structure, batch.params, batch.constants)
    order = np.lexsort((batch.reference_index, general))
    lanes, count = library.lanes, len(batch)
    split = int(np.searchsorted(general[order], True))  # (False sorts first)
    groups = [
        part[start : start + lanes]
        for part in (order[:split], order[split:])
        for start in range(0, len(part), lanes)
    ]
    ideal = dataclasses.replace(batch.structure, ideal=True)

    def run_group(group: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, float]:
        structure = batch.structure if general[group[0]] else ideal
        which = batch.reference_index[group]
        if (which == which[0]).all():
            u = batch.references[which[0]].u
        else:
            u = np.stack([batch.references[k].u for k in which])
        seeds = batch.seeds[group] if batch.noisy(group) else None  # drawn in the loop
        start = time.perf_counter()
        metrics, trace = library.run(
            structure, batch.steps, batch.x0[group], u, batch.params[group],
            batch.constants[group], traces=any(int(i) in wanted for i in group), seeds=seeds,
        )  # fmt: skip
        return metrics, trace, time.perf_counter() - start

    if threads > 1 and len(groups) > 1:
        results = list(thread_pool(threads).map(run_group, groups))
    else:
        results = [run_group(group) for group in groups]
    metrics = np.empty((count, len(RUN_COLUMNS)))
    failures: list[str | None] = [None] * count
    kept: dict[int, RunTraces] = {}
    for group, (group_metrics, trace, _) in zip(groups, results, strict=True):
        metrics[group] = group_metrics
        for slot, index in enumerate(group.tolist()):
            diverged = int(group_metrics[slot, _DIVERGED])
            if diverged >= 0:
                failures[index] = divergence_message(batch.reference(index).t[diverged])
            if index in wanted and trace is not None:
                rows = batch.steps + 1 if diverged < 0 else diverged  # a failed run's: before
                kept[index] = _split(batch.structure, trace[slot, :rows])
    wall_time = sum(r[2] for r in results) / count
    return BatchOutput(metrics, failures, kept, Engine.GENERATED, wall_time, batch.steps)


@functools.cache
def compiled_chunk(structure: LoopStructure, engine: Engine) -> ca.Function:
    """`STEPS_PER_CHUNK` RK4 steps of ``structure`` (a mapaccum), compiled unless VM.

    ``params`` and ``constants`` are inputs of the chunk, repeated to every
    step inside it, so a run passes them once per chunk rather than per step.
    """
    step = build_step(structure)
    steps = step.mapaccum("closed_loop_steps", STEPS_PER_CHUNK)
    x = ca.MX.sym("x", step.sparsity_in(0))
    u = ca.MX.sym("u", steps.sparsity_in(1))
    params = ca.MX.sym("params", step.sparsity_in(2))
    constants = ca.MX.sym("constants", step.sparsity_in(3))
    x_next, y = steps(
        x, u, ca.repmat(params, 1, STEPS_PER_CHUNK), ca.repmat(constants, 1, STEPS_PER_CHUNK)
    )
    chunk = ca.Function(
        "closed_loop_chunk", [x, u, params, constants], [x_next, y],
        ["x", "u", "params", "constants"], ["x_next", "y"],
    )  # fmt: skip
    return chunk if engine is Engine.CASADI_VM else compile_cached(chunk)


@functools.lru_cache(maxsize=4)
def _group_call(
    structure: LoopStructure, engine: Engine, chunks: int, size: int, threads: int
) -> BufferedFunction:
    """``size`` runs of ``chunks`` chunks as one function, with bound buffers.

    Cached (the buffers hold whole runs): CasADi takes 0.1-0.5 s to build a
    mapaccum over a long run, the call itself tens of ms, so repeated runs of
    one length reuse it. Not thread-safe: the buffers are shared; use one
    process per concurrent caller.
    """
    run = compiled_chunk(structure, engine).mapaccum("closed_loop_run", chunks)
    if size > 1:
        run = run.map(size, "thread", max(1, min(size, threads)))
    return BufferedFunction(run)


def _execute_casadi(batch: RunBatch, engine: Engine, threads: int, wanted: set[int]) -> BatchOutput:
    structure, steps, size = batch.structure, batch.steps, len(batch)
    chunks = -(-(steps + 1) // STEPS_PER_CHUNK)
    total = chunks * STEPS_PER_CHUNK
    call = _group_call(structure, engine, chunks, size, threads)
    n_x = batch.x0.shape[1]
    # Mapped inputs are run-major: run k owns rows k*total .. (k+1)*total of u
    # (per step) and rows k*chunks .. (k+1)*chunks of params and constants.
    call.inputs["x"].reshape(size, n_x)[...] = batch.x0
    u_in = call.inputs["u"].reshape(size, total, -1)
    for run in range(size):
        u = batch.inputs(run, out=u_in[run, : steps + 1])
        u_in[run, steps + 1 :] = u[-1]  # padding: the reference held
    call.inputs["params"].reshape(size, chunks, -1)[...] = batch.params[:, None, :]
    call.inputs["constants"].reshape(size, chunks, -1)[...] = batch.constants[:, None, :]
    start = time.perf_counter()
    call()
    wall_time = (time.perf_counter() - start) / size
    x_out = call.outputs["x_next"].reshape(size, total, n_x)
    y_out = call.outputs["y"].reshape(size, total, -1)
    metrics = np.full((size, len(RUN_COLUMNS)), np.nan)
    failures: list[str | None] = [None] * size
    kept: dict[int, RunTraces] = {}
    for run in range(size):
        rows = np.hstack([np.vstack([batch.x0[run][None, :], x_out[run, :steps]]),
                          y_out[run, : steps + 1]])  # fmt: skip
        finite = np.isfinite(rows[:, :n_x]).all(axis=1)
        if not finite.all():
            diverged = int(np.argmin(finite))
            metrics[run, _DIVERGED] = diverged  # as the C records it
            failures[run] = divergence_message(batch.reference(run).t[diverged])
            if run in wanted:  # its rows before the divergence
                kept[run] = _split(structure, rows[:diverged])
            continue
        traces = _split(structure, rows)
        constants = batch.constants[run]
        limit, dt = (constants[k] for k in limit_entries(structure))
        metrics[run] = metric_row(traces.outputs, period_steps_of(structure, constants), dt, limit)
        if run in wanted:
            kept[run] = traces
    return BatchOutput(metrics, failures, kept, engine, wall_time, steps)


def _split(structure: LoopStructure, rows: np.ndarray) -> RunTraces:
    """The traces of one run from its rows (N + 1, n_x + n_y): the state, then `OUTPUTS`;
    views, a width-1 output as a vector."""
    n_x = structure.state.width
    outputs = OUTPUTS.split(rows[:, n_x:])
    outputs = {name: v[:, 0] if v.shape[1] == 1 else v for name, v in outputs.items()}
    return RunTraces(structure.state.split(rows[:, :n_x]), outputs)
