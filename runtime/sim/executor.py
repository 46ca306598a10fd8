"""The one run executor: prepared runs through compiled whole-run calls.

A single run and a batch take this path alike (a single run is a group of
one). Three engines run them, the first the default:

- ``generated``: the whole-run C of ``generated/maryland_run.c``
  (`.run_library`), W runs per call in vector lanes, the metrics accumulated
  in C, the traces written only for the runs that ask; lane groups spread
  over ``threads`` threads. A single run (or no more runs than threads) uses
  the scalar build, since a lane-wide call costs the time of W runs.
- ``casadi``: CasADi's C for the same step (`.loop_graph`), a ``mapaccum``
  of `STEPS_PER_CHUNK` steps compiled into the cache and a ``mapaccum`` of
  whole chunks over that (padded with the last reference row, the extra steps
  dropped), mapped over the group with threads. The reference the generated
  runs are tested against, and the fallback where they do not build.
- ``casadi-vm``: the same in CasADi's virtual machine, without a compiler.

A run whose state became non-finite is marked with `divergence_message`, and
only that run.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model.compiled import compile_cached
from ..model.fastcall import BufferedFunction
from .loop_graph import OUTPUT_LAYOUT, LoopStructure, build_step
from .metrics import RUN_METRICS, Metrics
from .run_inputs import PreparedRun
from .run_library import RunLibrary, batch_lanes, load_run_library

#: Steps per compiled chunk of CasADi's path: the chunk's loop runs in C;
#: runs are padded to whole chunks (at most STEPS_PER_CHUNK - 1 extra steps,
#: dropped from the results).
STEPS_PER_CHUNK = 256

ENGINES = ("generated", "casadi", "casadi-vm")


@dataclass(frozen=True)
class RunTraces:
    """A run's rows t_0 .. t_N.

    Attributes
    ----------
    states : ndarray, shape (N + 1, n_x)
        In `LoopStructure.state_names` order, the initial state first.
    outputs : dict of str to ndarray
        `OUTPUT_LAYOUT` by name, each (N + 1, width); ``residual`` is (N + 1,).
    """

    states: np.ndarray
    outputs: dict[str, np.ndarray]


@dataclass(frozen=True)
class RunOutput:
    """What one run of a call produced.

    Attributes
    ----------
    failure : str or None
        `divergence_message` when the state became non-finite.
    metrics : Metrics or None
        None when the run failed.
    traces : RunTraces or None
        When asked for (and the run did not fail).
    engine : str
        What ran it (`ENGINES`; ``generated`` falls back to ``casadi`` where it
        does not build).
    """

    failure: str | None
    metrics: Metrics | None
    traces: RunTraces | None
    engine: str


def divergence_message(t: float) -> str:
    """How a run whose state became non-finite at ``t`` (s) is reported."""
    return (
        f"diverged at t = {t:.4f} s (non-finite state): the gains, the controller rate or the "
        "step may be unstable for this robot"
    )


def execute(
    runs: Sequence[PreparedRun],
    engine: str = "generated",
    threads: int = 1,
    traces: bool | Sequence[bool] = True,
) -> list[RunOutput]:
    """Run ``runs`` (one loop structure, one number of steps); their outputs in order.

    Parameters
    ----------
    runs : sequence of PreparedRun
    engine : {"generated", "casadi", "casadi-vm"}
    threads : int
        Threads over the runs (lane groups, or CasADi's map).
    traces : bool or sequence of bool
        Which runs' traces to return (all, none, or per run).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r}; valid: {', '.join(ENGINES)}")
    if not runs:
        return []
    first = runs[0].reference
    if any(
        r.reference.structure != first.structure or r.reference.steps != first.steps for r in runs
    ):
        raise ValueError("one call runs one loop structure and one number of steps")
    wanted = [traces] * len(runs) if isinstance(traces, bool) else list(traces)
    if engine == "generated":
        library = load_run_library(1 if len(runs) <= threads else batch_lanes())
        if library is not None:
            return _execute_generated(library, runs, threads, wanted)
        engine = "casadi"  # load_run_library has warned
    return _execute_casadi(runs, engine, threads, wanted)


def _execute_generated(
    library: RunLibrary, runs: Sequence[PreparedRun], threads: int, wanted: list[bool]
) -> list[RunOutput]:
    lanes, count = library.lanes, len(runs)
    groups = [list(range(start, min(start + lanes, count))) for start in range(0, count, lanes)]

    def run_group(group: list[int]) -> tuple[np.ndarray, np.ndarray | None, float]:
        members = [runs[i] for i in group]
        reference = members[0].reference
        shared = all(m.reference is reference for m in members)
        u = reference.u if shared else np.stack([m.reference.u for m in members])
        start = time.perf_counter()
        metrics, trace = library.run(
            reference.structure, reference.steps, np.stack([m.x0 for m in members]), u,
            np.stack([m.params for m in members]), np.stack([m.constants for m in members]),
            traces=any(wanted[i] for i in group),
        )  # fmt: skip
        return metrics, trace, (time.perf_counter() - start) / len(group)

    if threads > 1 and len(groups) > 1:
        results = list(_thread_pool(threads).map(run_group, groups))
    else:
        results = [run_group(group) for group in groups]
    n_x = 3 * len(runs[0].reference.structure.state_names)
    outputs: list[RunOutput] = []
    for group, (metrics, trace, wall_time) in zip(groups, results, strict=True):
        for slot, index in enumerate(group):
            run = runs[index]
            row = dict(zip(RUN_METRICS, metrics[slot], strict=True))
            diverged = int(row["diverged_step"])
            if diverged >= 0:
                failure = divergence_message(run.reference.t[diverged])
                outputs.append(RunOutput(failure, None, None, "generated"))
                continue
            steps = run.reference.steps
            traces = None
            if wanted[index] and trace is not None:
                traces = _split(trace[slot, :, :n_x].copy(), trace[slot, :, n_x:])
            metric = Metrics.of_run_row(metrics[slot], steps, wall_time)
            outputs.append(RunOutput(None, metric, traces, "generated"))
    return outputs


@functools.cache
def _thread_pool(threads: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=threads, thread_name_prefix="maryland-run")


@functools.cache
def compiled_chunk(structure: LoopStructure, backend: str) -> ca.Function:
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
    return chunk if backend == "casadi-vm" else compile_cached(chunk)


@functools.lru_cache(maxsize=4)
def _group_call(
    structure: LoopStructure, backend: str, chunks: int, size: int, threads: int
) -> BufferedFunction:
    """``size`` runs of ``chunks`` chunks as one function, with bound buffers.

    Cached (the buffers hold whole runs): CasADi takes 0.1-0.5 s to build a
    mapaccum over a long run, the call itself tens of ms, so repeated runs of
    one length reuse it. Not thread-safe: the buffers are shared; use one
    process per concurrent caller.
    """
    run = compiled_chunk(structure, backend).mapaccum("closed_loop_run", chunks)
    if size > 1:
        run = run.map(size, "thread", max(1, min(size, threads)))
    return BufferedFunction(run)


def _execute_casadi(
    runs: Sequence[PreparedRun], backend: str, threads: int, wanted: list[bool]
) -> list[RunOutput]:
    first = runs[0].reference
    structure, steps = first.structure, first.steps
    chunks = -(-(steps + 1) // STEPS_PER_CHUNK)
    total = chunks * STEPS_PER_CHUNK
    size = len(runs)
    call = _group_call(structure, backend, chunks, size, threads)
    n_x = 3 * len(structure.state_names)
    # Mapped inputs are run-major: run k owns rows k*total .. (k+1)*total of u
    # (per step) and rows k*chunks .. (k+1)*chunks of params and constants.
    x_in = call.inputs["x"].reshape(size, n_x)
    u_in = call.inputs["u"].reshape(size, total, -1)
    params_in = call.inputs["params"].reshape(size, chunks, -1)
    constants_in = call.inputs["constants"].reshape(size, chunks, -1)
    for slot, run in enumerate(runs):
        x_in[slot] = run.x0
        u_in[slot, : steps + 1] = run.reference.u
        u_in[slot, steps + 1 :] = run.reference.u[-1]  # padding: the reference held
        params_in[slot] = run.params
        constants_in[slot] = run.constants
    start = time.perf_counter()
    call()
    wall_time = (time.perf_counter() - start) / size
    x_out = call.outputs["x_next"].reshape(size, total, n_x)
    y_out = call.outputs["y"].reshape(size, total, -1)
    outputs = []
    for slot, run in enumerate(runs):
        states = np.vstack([run.x0[None, :], x_out[slot, :steps]])
        finite = np.isfinite(states).all(axis=1)
        if not finite.all():
            failure = divergence_message(run.reference.t[np.argmin(finite)])
            outputs.append(RunOutput(failure, None, None, backend))
            continue
        traces = _split(states, y_out[slot, : steps + 1])
        metrics = Metrics.of_traces(
            traces.outputs["error"], traces.outputs["voltage"], traces.outputs["tau"],
            traces.outputs["residual"], wall_time,
        )  # fmt: skip
        outputs.append(RunOutput(None, metrics, traces if wanted[slot] else None, backend))
    return outputs


def _split(states: np.ndarray, y: np.ndarray) -> RunTraces:
    """The traces of one run: ``y`` (N + 1, n_y) split by `OUTPUT_LAYOUT`."""
    outputs, column = {}, 0
    for name, width in OUTPUT_LAYOUT:
        block = y[:, column : column + width]
        outputs[name] = block[:, 0].copy() if width == 1 else block.copy()
        column += width
    return RunTraces(states, outputs)
