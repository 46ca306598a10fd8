"""Many closed-loop runs at once: variants of parameters, gains and initial errors.

`simulate_batch` runs variants in groups through the executor that single runs
use (`..sim.executor`: the whole-run function mapped over the group with
threads, parallel over the cores), keeps per-variant metrics and drops the
traces unless asked for, so memory stays bounded by one group. A variant
whose trajectory leaves its workspace, or whose run diverges, is reported as
failed with the reason; it never stops the batch.

The desired joint motion depends on the geometry only (and on the masses when
feedforward is on): it is computed once per distinct geometry, so Monte Carlo
over masses and gains pays for the IK once.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from ..errors import MarylandError, ParameterError
from ..model.params import Params
from ..model.robot import Robot
from ..sim.executor import execute
from ..sim.metrics import Metrics
from ..sim.result import SimulationResult
from ..sim.run_inputs import PreparedRun, ReferenceInputs, prepare_run, reference_inputs
from ..sim.settings import PIDGains, RunSettings
from ..sim.trajectory import Scaled

#: Variants per compiled call unless told otherwise (memory grows with it).
DEFAULT_GROUP_SIZE = 8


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


@dataclass(frozen=True)
class _Prepared:
    run: PreparedRun
    settings: RunSettings


def _groups(items: list[int], size: int) -> Iterator[list[int]]:
    for start in range(0, len(items), size):
        yield items[start : start + size]


def simulate_batch(
    variants: Iterable[Variant],
    settings: RunSettings,
    group_size: int = DEFAULT_GROUP_SIZE,
    keep: Iterable[int] = (),
    threads: int | None = None,
) -> list[Outcome]:
    """Run every variant of ``variants``; return one `Outcome` per variant, in order.

    Parameters
    ----------
    settings : RunSettings
        The template: trajectory, step, duration, motor and the controller's
        mode, rate, limit and feedforward are shared; gains come from each
        variant when it has them.
    group_size : int
        Variants per compiled call (memory grows with it).
    keep : iterable of int
        Indices of variants whose whole run (`Outcome.result`) is returned.
    threads : int, optional
        Threads per group call; default one per core.
    """
    variants = list(variants)
    if not (isinstance(group_size, int) and group_size > 0):
        raise ParameterError(f"group_size = {group_size!r} must be a positive integer")
    keep = set(keep)
    outcomes = [Outcome(index=i) for i in range(len(variants))]
    prepared: dict[int, _Prepared] = {}
    references: dict[tuple[float, ...], ReferenceInputs] = {}
    for i, variant in enumerate(variants):
        try:
            prepared[i] = _prepare(variant, settings, references)
        except MarylandError as exc:  # unreachable, no masses, a bad variant: this one fails
            outcomes[i].failure = str(exc)
    threads = threads or os.cpu_count() or 1
    for group in _groups(sorted(prepared), group_size):
        runs = [prepared[i].run for i in group]
        outputs = execute(runs, threads=threads, traces=[i in keep for i in group])
        for index, output in zip(group, outputs, strict=True):
            outcome = outcomes[index]
            outcome.failure, outcome.metrics = output.failure, output.metrics
            if output.traces is not None:
                run = prepared[index]
                outcome.result = SimulationResult.of(
                    run.run, output, run.settings, variants[index].params
                )
    return outcomes


def _prepare(
    variant: Variant, template: RunSettings, references: dict[tuple[float, ...], ReferenceInputs]
) -> _Prepared:
    controller = template.controller
    if variant.gains is not None:
        controller = dataclasses.replace(controller, gains=variant.gains)
    trajectory = template.trajectory
    if variant.trajectory_scale != 1.0:
        trajectory = Scaled(trajectory, variant.trajectory_scale)
    settings = dataclasses.replace(template, trajectory=trajectory, controller=controller)
    variant.params.masses()  # every variant needs them, reference shared or not
    vector = variant.params.vector()
    # The reference depends on the geometry (the first 14 entries), the
    # scaling, and on everything when feedforward uses the dynamics.
    key = (*(vector[:14] if controller.feedforward == "none" else vector), variant.trajectory_scale)
    reference = references.get(key)
    if reference is None:
        reference = reference_inputs(Robot(variant.params, backend="compiled"), settings)
        references[key] = reference
    offset = np.asarray(variant.initial_offset, dtype=float)
    return _Prepared(prepare_run(reference, variant.params, settings, offset), settings)
