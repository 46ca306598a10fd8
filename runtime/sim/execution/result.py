"""What a run gives back: its traces and metrics (`SimulationResult`).

Built from the executor's `.executor.BatchOutput` in one place, so a single
run and a batch variant kept whole carry the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...choices import Engine
from ...loop.graph import controller_reading
from ...loop.metrics import Metrics
from ...model.params import Params
from ..setup.settings import RunSettings
from .executor import BatchOutput
from .inputs import RunBatch
from .noise import loop_draws


@dataclass(frozen=True)
class SimulationResult:
    """Per-step traces of a run (rows: t_0 = 0, ..., t_N = duration), SI units.

    Arrays (N + 1, 3) unless noted: ``p``, ``p_dot``, ``p_ref``,
    ``position_error`` (p_ref - p, m), ``theta_ref``, ``theta1``, ``error``
    (theta_ref - theta1, rad), ``voltage`` (V), ``tau`` (N m), ``lam`` (N/m);
    ``t`` and ``residual`` (max |Gamma_i|, m^2) are
    (N + 1,). ``metrics``, the ``settings`` it ran with, the robot's
    ``params`` and the ``engine`` that ran it (`...choices.Engine`) come along.
    The traces are views of the buffer the run wrote.
    """

    t: np.ndarray
    p: np.ndarray
    p_dot: np.ndarray
    p_ref: np.ndarray
    position_error: np.ndarray
    theta_ref: np.ndarray
    theta1: np.ndarray
    error: np.ndarray
    voltage: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    residual: np.ndarray
    metrics: Metrics
    settings: RunSettings
    params: Params
    engine: Engine

    @classmethod
    def of(
        cls,
        batch: RunBatch,
        output: BatchOutput,
        run: int,
        settings: RunSettings,
        params: Params,
    ) -> SimulationResult:
        """Run ``run`` of an executed batch, which succeeded with its traces."""
        metrics, traces = output.metrics_of(run), output.traces.get(run)
        if metrics is None or traces is None:
            raise ValueError(f"run {run} has no traces: it failed or they were not asked for")
        out, states, reference = traces.outputs, traces.states, batch.reference(run)
        return cls(
            t=reference.t,
            p=states["p"],
            p_dot=states["p_dot"],
            p_ref=reference.p_ref,
            position_error=out["position_error"],
            theta_ref=reference.theta_ref,
            theta1=out["theta1"],
            error=out["error"],
            voltage=out["voltage"],
            tau=out["tau"],
            lam=out["lam"],
            residual=out["residual"],
            metrics=metrics,
            settings=settings,
            params=params,
            engine=output.engine,
        )

    def measured_theta1(self) -> np.ndarray:
        """The angles the controller read, rad, (N + 1, 3): the discrete controller's
        reading at each sample (theta1 plus its noise draw, then the encoder's count of it
        less the robot's zero, plus the zero; derive/CONVENTIONS.md section 5), held to the
        next sample; the continuous PID
        reads theta1 itself."""
        sampling = self.settings.controller.sampling
        if sampling is None:
            return self.theta1
        samples = np.arange(0, len(self.t), self.settings.period_steps)
        angle = self.theta1[samples]
        if sampling.noise_std:
            angle = angle + sampling.noise_std * loop_draws(self.settings.seed, len(samples))
        if sampling.encoder_counts:
            zero = np.array(self.params.zero_offset)
            angle = controller_reading(angle, sampling.encoder_counts, zero)
        return np.repeat(angle, self.settings.period_steps, axis=0)[: len(self.t)]

    def settings_record(self) -> dict[str, object]:
        """What ran, as plain JSON values: the robot's name, the settings, the engine."""
        return {"params": self.params.name, **self.settings.record(), "engine": self.engine}
