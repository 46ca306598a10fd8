"""The one run executor: prepared runs through compiled whole-run calls.

A single run and a batch take this path alike (a single run is a group of
one). The step of `.loop_graph` is wrapped in a ``mapaccum`` of
`STEPS_PER_CHUNK` steps and compiled into the per-user cache; a run of N steps
is a ``mapaccum`` of whole chunks over that (padded with the last reference
row, the extra steps dropped), and a group of runs is that function mapped
over the group with threads. The outputs come back split by the loop's own
`.loop_graph.OUTPUT_LAYOUT`; a run whose state became non-finite is marked
with `divergence_message`, and only that run.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model.compiled import compile_cached
from ..model.fastcall import BufferedFunction
from .loop_graph import OUTPUT_LAYOUT, LoopStructure, build_step
from .run_inputs import PreparedRun

#: Steps per compiled chunk: the chunk's loop runs in C (CasADi's VM loop over
#: single steps cost about 30 % more on the paper run); runs are padded to whole
#: chunks (at most STEPS_PER_CHUNK - 1 extra steps, dropped from the results).
STEPS_PER_CHUNK = 256

#: How the executor evaluates: the compiled chunk, or CasADi's VM (no compiler).
BACKENDS = ("compiled", "casadi-vm")


@dataclass(frozen=True)
class RunOutput:
    """What one run of a call produced (rows t_0 .. t_N).

    Attributes
    ----------
    states : ndarray, shape (N + 1, n_x)
        In `LoopStructure.state_names` order, the initial state first.
    outputs : dict of str to ndarray
        `OUTPUT_LAYOUT` by name, each (N + 1, width); ``residual`` is (N + 1,).
    failure : str or None
        `divergence_message` when the state became non-finite.
    wall_time : float, s
        This run's share of the compiled call.
    """

    states: np.ndarray
    outputs: dict[str, np.ndarray]
    failure: str | None
    wall_time: float


def divergence_message(t: float) -> str:
    """How a run whose state became non-finite at ``t`` (s) is reported."""
    return (
        f"diverged at t = {t:.4f} s (non-finite state): the gains, the controller rate or the "
        "step may be unstable for this robot"
    )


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


def execute(
    runs: Sequence[PreparedRun], backend: str = "compiled", threads: int = 1
) -> list[RunOutput]:
    """Run ``runs`` (one structure and length) in one compiled call; their outputs in order.

    Parameters
    ----------
    runs : sequence of PreparedRun
        Sharing the loop structure and the number of steps.
    backend : {"compiled", "casadi-vm"}
    threads : int
        Threads over the runs of the call.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}; valid: {', '.join(BACKENDS)}")
    first = runs[0].reference
    structure, steps = first.structure, first.steps
    if any(r.reference.structure != structure or r.reference.steps != steps for r in runs):
        raise ValueError("one call runs one loop structure and one number of steps")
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
    return [
        _output(run, x_out[slot, :steps], y_out[slot, : steps + 1], wall_time)
        for slot, run in enumerate(runs)
    ]


def _output(run: PreparedRun, x_next: np.ndarray, y: np.ndarray, wall_time: float) -> RunOutput:
    states = np.vstack([run.x0[None, :], x_next])
    outputs, column = {}, 0
    for name, width in OUTPUT_LAYOUT:
        block = y[:, column : column + width]
        outputs[name] = block[:, 0].copy() if width == 1 else block.copy()
        column += width
    finite = np.isfinite(states).all(axis=1)
    failure = None if finite.all() else divergence_message(run.reference.t[np.argmin(finite)])
    return RunOutput(states, outputs, failure, wall_time)
