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

#: The whole-run C's ``metrics`` rows, per lane: joint errors (rad) per limb,
#: then the platform's position error p_ref - p (m) per axis and as a distance
#: |p_ref - p|. ``diverged_step`` is the first row whose state is not finite, or -1.
RUN_METRICS = (
    "rms_error_1", "rms_error_2", "rms_error_3", "max_error_1", "max_error_2", "max_error_3",
    "max_abs_voltage_V", "max_abs_tau_Nm", "max_constraint_residual_m2", "diverged_step",
    "rms_position_error_x", "rms_position_error_y", "rms_position_error_z",
    "max_position_error_x", "max_position_error_y", "max_position_error_z",
    "rms_position_distance_m", "max_position_distance_m",
)  # fmt: skip


def run_row(
    error: np.ndarray,
    voltage: np.ndarray,
    tau: np.ndarray,
    residual: np.ndarray,
    position_error: np.ndarray,
) -> np.ndarray:
    """A run's metrics from its traces (each (N + 1, 3), the residual (N + 1,)), as the
    whole-run C gives them: `RUN_METRICS` order, not diverged."""
    distance = np.linalg.norm(position_error, axis=1)
    return np.concatenate(
        [
            np.sqrt(np.mean(error**2, axis=0)),
            np.abs(error).max(axis=0),
            [np.abs(voltage).max(), np.abs(tau).max(), residual.max(), -1.0],
            np.sqrt(np.mean(position_error**2, axis=0)),
            np.abs(position_error).max(axis=0),
            [np.sqrt(np.mean(distance**2)), distance.max()],
        ]
    )


@dataclass(frozen=True)
class Metrics:
    """How well a run tracked, and what it cost (``metrics.json``, sweep rows, reports).

    Attributes
    ----------
    rms_error_rad, max_error_rad : tuple of 3 float, rad
        RMS and largest |theta_ref - theta1| per limb over the run.
    rms_position_error_m, max_position_error_m : tuple of 3 float, m
        RMS and largest |p_ref - p| per axis (x, y, z): the platform's error.
    rms_position_distance_m, max_position_distance_m : float, m
        RMS and largest distance |p_ref - p| between the desired and the
        actual platform position.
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
    rms_position_error_m: tuple[float, float, float]
    max_position_error_m: tuple[float, float, float]
    rms_position_distance_m: float
    max_position_distance_m: float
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
            rms_position_error_m=tuple(value[f"rms_position_error_{a}"] for a in "xyz"),  # type: ignore[arg-type]
            max_position_error_m=tuple(value[f"max_position_error_{a}"] for a in "xyz"),  # type: ignore[arg-type]
            rms_position_distance_m=value["rms_position_distance_m"],
            max_position_distance_m=value["max_position_distance_m"],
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
        record["rms_position_error_m"] = list(self.rms_position_error_m)
        record["max_position_error_m"] = list(self.max_position_error_m)
        return record
