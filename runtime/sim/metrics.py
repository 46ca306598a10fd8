"""`Metrics`: how well a run tracked and what it cost, from traces or from the C loop.

The generated whole-run C accumulates them as it runs (`RUN_METRICS` is the
order of its ``metrics`` output, recorded in ``generated/MANIFEST.json``), so
batches need no traces; runs through CasADi's path compute the same row here
from their traces (`run_row`). `Metrics.of_run_row` reads either.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

#: The whole-run C's ``metrics`` rows, per lane. ``diverged_step`` is the first
#: row whose state is not finite, or -1.
RUN_METRICS = (
    "rms_error_1", "rms_error_2", "rms_error_3", "max_error_1", "max_error_2", "max_error_3",
    "max_abs_voltage_V", "max_abs_tau_Nm", "max_constraint_residual_m2", "diverged_step",
)  # fmt: skip


def run_row(
    error: np.ndarray, voltage: np.ndarray, tau: np.ndarray, residual: np.ndarray
) -> np.ndarray:
    """A run's metrics from its traces (each (N + 1, 3), the residual (N + 1,)), as the
    whole-run C gives them: `RUN_METRICS` order, not diverged."""
    return np.concatenate(
        [
            np.sqrt(np.mean(error**2, axis=0)),
            np.abs(error).max(axis=0),
            [np.abs(voltage).max(), np.abs(tau).max(), residual.max(), -1.0],
        ]
    )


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
    def of_run_row(cls, row: np.ndarray, steps: int, wall_time: float) -> Metrics:
        """From one lane's ``metrics`` output of the whole-run C (`RUN_METRICS` order)."""
        value = dict(zip(RUN_METRICS, (float(v) for v in row), strict=True))
        return cls(
            rms_error_rad=(value["rms_error_1"], value["rms_error_2"], value["rms_error_3"]),
            max_error_rad=(value["max_error_1"], value["max_error_2"], value["max_error_3"]),
            max_abs_voltage_V=value["max_abs_voltage_V"],
            max_abs_tau_Nm=value["max_abs_tau_Nm"],
            max_constraint_residual_m2=value["max_constraint_residual_m2"],
            simulation_call_wall_time_s=wall_time,
            steps=steps,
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
