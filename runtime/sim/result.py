"""What a run gives back: its traces (`SimulationResult`) and its `Metrics`.

Both are built from the executor's `.executor.RunOutput` in one place, so a
single run, a batch variant and a sweep row carry the same numbers.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..model.params import Params
from .executor import RunOutput
from .run_inputs import PreparedRun
from .settings import RunSettings


@dataclass(frozen=True)
class Metrics:
    """How well a run tracked, and what it cost (``metrics.json``, sweep rows, reports).

    Attributes
    ----------
    rms_error_rad, max_error_rad : tuple of 3 float, rad
        RMS and largest |theta_ref - theta1| per limb over the run.
    max_abs_voltage_V : float, V
    max_abs_tau_Nm : float, N m
    max_constraint_residual_m2 : float, m^2
        Largest |Gamma_i| along the run (0 up to rounding: the IK closes the loop).
    simulation_call_wall_time_s : float, s
        This run's share of the compiled call.
    steps : int
    """

    rms_error_rad: tuple[float, float, float]
    max_error_rad: tuple[float, float, float]
    max_abs_voltage_V: float
    max_abs_tau_Nm: float
    max_constraint_residual_m2: float
    simulation_call_wall_time_s: float
    steps: int

    @classmethod
    def of(cls, output: RunOutput) -> Metrics:
        """The metrics of one executed run."""
        error, out = output.outputs["error"], output.outputs
        rms = np.sqrt(np.mean(error**2, axis=0))
        worst = np.abs(error).max(axis=0)
        return cls(
            rms_error_rad=(float(rms[0]), float(rms[1]), float(rms[2])),
            max_error_rad=(float(worst[0]), float(worst[1]), float(worst[2])),
            max_abs_voltage_V=float(np.abs(out["voltage"]).max()),
            max_abs_tau_Nm=float(np.abs(out["tau"]).max()),
            max_constraint_residual_m2=float(out["residual"].max()),
            simulation_call_wall_time_s=output.wall_time,
            steps=int(error.shape[0] - 1),
        )

    @property
    def worst_rms_error_rad(self) -> float:
        """The largest of the three limbs' RMS errors, rad (what tuning minimises)."""
        return max(self.rms_error_rad)

    def record(self) -> dict[str, object]:
        """Plain JSON values, keyed by the field names (units in the names)."""
        record = dataclasses.asdict(self)
        record["rms_error_rad"] = list(self.rms_error_rad)
        record["max_error_rad"] = list(self.max_error_rad)
        return record


@dataclass(frozen=True)
class SimulationResult:
    """Per-step traces of a run (rows: t_0 = 0, ..., t_N = duration), SI units.

    Arrays (N + 1, 3) unless noted: ``p``, ``p_dot``, ``p_ref``, ``theta_ref``,
    ``theta1``, ``error`` (theta_ref - theta1, rad), ``voltage`` (V), ``tau``
    (N m), ``lam`` (N/m); ``t`` and ``residual`` (max |Gamma_i|, m^2) are
    (N + 1,). ``metrics``, the ``settings`` it ran with, the robot's
    ``params`` and the ``backend`` that evaluated it come along.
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
    backend: str

    @classmethod
    def of(
        cls,
        run: PreparedRun,
        output: RunOutput,
        settings: RunSettings,
        params: Params,
        backend: str,
    ) -> SimulationResult:
        """The result of one executed run."""
        out = output.outputs
        return cls(
            t=run.reference.t,
            p=output.states[:, 0:3].copy(),
            p_dot=output.states[:, 3:6].copy(),
            p_ref=run.reference.p_ref,
            theta_ref=run.reference.theta_ref,
            theta1=out["theta1"],
            error=out["error"],
            voltage=out["voltage"],
            tau=out["tau"],
            lam=out["lam"],
            residual=out["residual"],
            metrics=Metrics.of(output),
            settings=settings,
            params=params,
            backend=backend,
        )

    def settings_record(self) -> dict[str, object]:
        """What ran, as plain JSON values: the robot's name, the settings, the backend."""
        return {"params": self.params.name, **self.settings.record(), "backend": self.backend}
