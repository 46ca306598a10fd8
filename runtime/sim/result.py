"""What a run gives back: its traces and metrics (`SimulationResult`).

Built from the executor's `.executor.RunOutput` in one place, so a single
run and a batch variant kept whole carry the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.params import Params
from .executor import RunOutput
from .metrics import Metrics
from .run_inputs import PreparedRun
from .settings import RunSettings


@dataclass(frozen=True)
class SimulationResult:
    """Per-step traces of a run (rows: t_0 = 0, ..., t_N = duration), SI units.

    Arrays (N + 1, 3) unless noted: ``p``, ``p_dot``, ``p_ref``, ``theta_ref``,
    ``theta1``, ``error`` (theta_ref - theta1, rad), ``voltage`` (V), ``tau``
    (N m), ``lam`` (N/m); ``t`` and ``residual`` (max |Gamma_i|, m^2) are
    (N + 1,). ``metrics``, the ``settings`` it ran with, the robot's
    ``params`` and the ``engine`` that ran it (`.executor.ENGINES`) come along.
    """

    t: np.ndarray
    p: np.ndarray
    p_dot: np.ndarray
    p_ref: np.ndarray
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
    engine: str

    @classmethod
    def of(
        cls,
        run: PreparedRun,
        output: RunOutput,
        settings: RunSettings,
        params: Params,
    ) -> SimulationResult:
        """The result of one executed run that succeeded with its traces."""
        if output.traces is None or output.metrics is None:
            raise ValueError("a SimulationResult needs a successful run with its traces")
        out, states = output.traces.outputs, output.traces.states
        return cls(
            t=run.reference.t,
            p=states[:, 0:3].copy(),
            p_dot=states[:, 3:6].copy(),
            p_ref=run.reference.p_ref,
            theta_ref=run.reference.theta_ref,
            theta1=out["theta1"],
            error=out["error"],
            voltage=out["voltage"],
            tau=out["tau"],
            lam=out["lam"],
            residual=out["residual"],
            metrics=output.metrics,
            settings=settings,
            params=params,
            engine=output.engine,
        )

    def settings_record(self) -> dict[str, object]:
        """What ran, as plain JSON values: the robot's name, the settings, the engine."""
        return {"params": self.params.name, **self.settings.record(), "engine": self.engine}
