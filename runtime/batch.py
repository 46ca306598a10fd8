"""Many closed-loop runs at once: variants of parameters, gains and initial errors.

`simulate_batch` runs variants in groups through the whole-run function mapped
over the group (CasADi ``map`` with threads, parallel over the cores), keeps
per-variant metrics and drops the traces unless asked for, so memory stays
bounded by one group. A variant whose trajectory leaves its workspace, or
whose run diverges, is reported as failed with the reason; it never stops the
batch.

The desired joint motion depends on the geometry only (and on the masses when
feedforward is on): it is computed once per distinct geometry, so Monte Carlo
over masses and gains pays for the IK once.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from maryland.runtime.closed_loop import LoopStructure
from maryland.runtime.errors import ParameterError, UnreachableError
from maryland.runtime.fastcall import BufferedFunction
from maryland.runtime.params import Params
from maryland.runtime.robot import Robot
from maryland.runtime.simulate import (
    STEPS_PER_CHUNK,
    Controller,
    Motor,
    RunInputs,
    compiled_chunk,
    constants_vector,
    initial_state,
    run_inputs,
    run_metrics,
)
from maryland.runtime.trajectory import Scaled, Trajectory
from maryland.runtime.tuning import PIDGains


@dataclass(frozen=True)
class Variant:
    """One run of a batch.

    Parameters
    ----------
    params : Params
        Plant parameters (masses needed).
    gains : PIDGains, optional
        Default: the controller template's gains.
    initial_offset : tuple of 3 float, m
        Platform position error at t = 0 (the robot starts at rest there).
    trajectory_scale : float
        The trajectory's excursion from its start scaled by this factor
        (`maryland.runtime.trajectory.Scaled`); 1 leaves it as it is.
    """

    params: Params
    gains: PIDGains | None = None
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trajectory_scale: float = 1.0


@dataclass
class Outcome:
    """Result of one variant: metrics, or the reason it failed; traces if kept."""

    index: int
    metrics: dict[str, object] | None = None
    failure: str | None = None
    traces: dict[str, np.ndarray] | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.failure is None


@dataclass(frozen=True)
class _Prepared:
    """One variant's run, ready for a group call."""

    inputs: RunInputs
    x0: np.ndarray
    params: np.ndarray
    constants: np.ndarray


@functools.lru_cache(maxsize=4)
def _group_call(
    structure: LoopStructure, backend: str, chunks: int, size: int, threads: int
) -> BufferedFunction:
    run = compiled_chunk(structure, backend).mapaccum("closed_loop_run", chunks)
    return BufferedFunction(run.map(size, "thread", max(1, min(size, threads))))


def _groups(items: list[int], size: int) -> Iterator[list[int]]:
    for start in range(0, len(items), size):
        yield items[start : start + size]


def simulate_batch(
    variants: Iterable[Variant],
    trajectory: Trajectory,
    controller: Controller,
    motor: Motor | None = None,
    dt: float = 1e-3,
    duration: float | None = None,
    group_size: int = 8,
    keep: Iterable[int] = (),
    threads: int | None = None,
) -> list[Outcome]:
    """Run every variant of ``variants``; return one `Outcome` per variant, in order.

    Parameters
    ----------
    controller : Controller
        The template: mode, rate, limits and feedforward are shared; gains
        come from each variant when it has them.
    group_size : int
        Variants per compiled call (memory grows with it).
    keep : iterable of int
        Indices of variants whose full traces (``t``, ``p``, ``theta1``,
        ``error``, ``voltage``, ``tau``) are returned.
    threads : int, optional
        Threads per group call; default one per core.
    """
    variants = list(variants)
    motor = motor or Motor()
    if not (isinstance(group_size, int) and group_size > 0):
        raise ParameterError(f"group_size = {group_size!r} must be a positive integer")
    keep = set(keep)
    outcomes = [Outcome(index=i) for i in range(len(variants))]
    prepared: dict[int, _Prepared] = {}
    references: dict[tuple[float, ...], RunInputs] = {}
    for i, variant in enumerate(variants):
        try:
            prepared[i] = _prepare(variant, trajectory, controller, motor, dt, duration, references)
        except (UnreachableError, ParameterError, ValueError) as exc:
            outcomes[i].failure = str(exc)
    ready = sorted(prepared)
    threads = threads or os.cpu_count() or 1
    for group in _groups(ready, group_size):
        _run_group(group, prepared, outcomes, keep, threads)
    return outcomes


def _prepare(
    variant: Variant,
    trajectory: Trajectory,
    template: Controller,
    motor: Motor,
    dt: float,
    duration: float | None,
    references: dict[tuple[float, ...], RunInputs],
) -> _Prepared:
    gains = variant.gains or template.gains
    controller = Controller(
        gains, template.mode, template.rate, template.derivative_filter,
        template.voltage_limit, template.feedforward,
    )  # fmt: skip
    variant.params.masses()  # every variant needs them, reference cached or not
    vector = variant.params.vector()
    # The reference depends on the geometry (the first 14 entries), the
    # scaling, and on everything when feedforward uses the dynamics.
    key = (*(vector[:14] if controller.feedforward == "none" else vector), variant.trajectory_scale)
    inputs = references.get(key)
    if inputs is None:
        scaled = (
            trajectory
            if variant.trajectory_scale == 1.0
            else Scaled(trajectory, variant.trajectory_scale)
        )
        robot = Robot(variant.params, backend="compiled")
        inputs = run_inputs(robot, scaled, controller, motor, dt, duration)
        references[key] = inputs
    offset = np.asarray(variant.initial_offset, dtype=float)
    return _Prepared(
        inputs=inputs,
        x0=initial_state(inputs.structure, inputs.p_ref[0] + offset),
        params=vector,
        constants=constants_vector(inputs.structure, controller, motor, dt, inputs.period_steps),
    )


def _run_group(
    group: list[int],
    prepared: dict[int, _Prepared],
    outcomes: list[Outcome],
    keep: set[int],
    threads: int,
) -> None:
    inputs = prepared[group[0]].inputs
    structure, steps = inputs.structure, inputs.steps
    chunks = -(-(steps + 1) // STEPS_PER_CHUNK)
    total = chunks * STEPS_PER_CHUNK
    call = _group_call(structure, "compiled", chunks, len(group), threads)
    n_x = 3 * len(structure.state_names)
    # Mapped inputs are variant-major: variant k owns rows k*total .. (k+1)*total
    # of u (per step) and rows k*chunks .. (k+1)*chunks of params and constants.
    x_in = call.inputs["x"].reshape(len(group), n_x)
    u_in = call.inputs["u"].reshape(len(group), total, -1)
    params_in = call.inputs["params"].reshape(len(group), chunks, -1)
    constants_in = call.inputs["constants"].reshape(len(group), chunks, -1)
    for slot, index in enumerate(group):
        run = prepared[index]
        x_in[slot] = run.x0
        u_in[slot, : steps + 1] = run.inputs.u
        u_in[slot, steps + 1 :] = run.inputs.u[-1]
        params_in[slot] = run.params
        constants_in[slot] = run.constants
    start = time.perf_counter()
    call()
    wall_time = (time.perf_counter() - start) / len(group)
    x_out = call.outputs["x_next"].reshape(len(group), total, n_x)
    y_out = call.outputs["y"].reshape(len(group), total, -1)
    for slot, index in enumerate(group):
        run = prepared[index]
        y = y_out[slot, : steps + 1]
        states = np.vstack([run.x0[None, :], x_out[slot, :steps]])
        if not np.isfinite(states).all():
            bad = int(np.argmax(~np.isfinite(states).all(axis=1)))
            outcomes[
                index
            ].failure = f"diverged at t = {run.inputs.t[bad]:.4f} s (non-finite state)"
            continue
        error, voltage, tau = y[:, 3:6], y[:, 6:9], y[:, 9:12]
        outcomes[index].metrics = run_metrics(error, voltage, tau, y[:, 15], wall_time)
        if index in keep:
            outcomes[index].traces = {
                "t": run.inputs.t.copy(),
                "p": states[:, 0:3].copy(),
                "theta1": y[:, 0:3].copy(),
                "error": error.copy(),
                "voltage": voltage.copy(),
                "tau": tau.copy(),
            }
