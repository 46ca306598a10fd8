"""A run's summary for people: what ran, how well it tracked, what was written.

`run_summary` is what ``maryland simulate`` prints: the robot and trajectory,
the steps and the controller, how the step was chosen and the gains were
designed, the joint and platform errors per limb and axis, the largest
voltage, torque and constraint residual, and the files.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..loop.settings import CoupledGains, PIDGains, Sampling
from ..model.robot import without_round_off
from ..sim.execution.result import SimulationResult
from ..sim.run_spec import Run
from ..sim.setup.trajectory import trajectory_label


def sensing_text(sampling: Sampling, seed: int) -> str:
    """What the discrete controller's measurement adds to a run's description ("" when
    it reads the exact angle at once)."""
    parts = []
    if sampling.encoder_counts is not None:
        parts.append(f"encoders of {sampling.encoder_counts} counts/rev")
    if sampling.noise_std:
        parts.append(f"noise {sampling.noise_std:.4g} rad (seed {seed})")
    if sampling.delay_samples:
        delay = sampling.delay_samples
        parts.append(f"delay {delay} period{'' if delay == 1 else 's'}")
    return "".join(f", {part}" for part in parts)


def run_summary(
    run: Run, result: SimulationResult, files: list[Path], out: Path, total: float
) -> list[str]:
    """The lines ``maryland simulate`` prints for ``result`` of ``run``; ``total`` is the
    command's time with its outputs, s."""
    settings, metrics = run.settings, result.metrics
    gains = settings.controller.gains
    trajectory = trajectory_label(settings.trajectory.name)
    lines = [f"maryland simulate: {run.robot.params.name}, {trajectory}"]
    rate, sampling = settings.controller_rate, settings.controller.sampling
    law = "coupled PID" if isinstance(gains, CoupledGains) else "PID"
    pid_text = f"continuous {law}" if rate is None else f"discrete {law} at {rate:.12g} Hz"
    if sampling is not None:
        pid_text += f" (every {settings.period_steps} steps)"
        pid_text += sensing_text(sampling, settings.seed)
    lines.append(
        f"  {metrics.steps} RK4 steps of {settings.dt * 1e3:g} ms ({result.t[-1]:.3f} s), "
        f"{pid_text}, model {run.robot.backend}, run {result.engine}"
    )
    if run.step_choice is not None:
        lines.append(f"  {run.step_choice.summary()}")
    held = result.t[-1] - settings.trajectory.duration
    if held > settings.dt / 2:  # --duration past the trajectory: its end point is held
        lines.append(
            f"  the trajectory ends at {settings.trajectory.duration:.3f} s: its last point "
            f"is held for the run's last {held:.3f} s"
        )
    if isinstance(gains, CoupledGains):
        design = run.design
        pose = ", ".join(f"{v:.4g}" for v in design.pose)
        weights = ", ".join(f"{v:g}" for v in design.Q)
        lines.append(
            f"  coupled LQR with integral action on the full model at p = ({pose}) m, "
            f"Q = diag({weights}) per joint, R = {design.R:g}; rows: motors, columns: limbs"
        )
        for name, matrix in zip(("G_i", "G_p", "G_d"), gains.matrices(), strict=True):
            shown = without_round_off(matrix)
            rows = "; ".join(" ".join(f"{v:9.4g}" for v in row) for row in shown)
            lines.append(f"  {name} = [{rows}]")
    elif isinstance(gains, PIDGains):
        lines.append(f"  gains K_i = {gains.K_i:.5g}, K_p = {gains.K_p:.5g}, K_d = {gains.K_d:.5g}")
    lines.append("  limb        RMS error [rad]   max error [rad]")
    for limb in range(3):
        lines.append(
            f"  {limb + 1:>4}        {metrics.rms_error_rad[limb]:14.6g}   "
            f"{metrics.max_error_rad[limb]:14.6g}"
        )
    lines.append("  platform    RMS error [mm]    max error [mm]   (p_ref - p)")
    for axis, rms, worst in zip(
        "xyz", metrics.rms_position_error_m, metrics.max_position_error_m, strict=True
    ):
        lines.append(f"  {axis:>4}        {rms * 1e3:14.4f}   {worst * 1e3:14.4f}")
    lines.append(
        f"  distance    {metrics.rms_position_distance_m * 1e3:14.4f}   "
        f"{metrics.max_position_distance_m * 1e3:14.4f}   (|p_ref - p|)"
    )
    lines.append(
        f"  max |V| = {metrics.max_abs_voltage_V:.4g} V, "
        f"max |tau| = {metrics.max_abs_tau_Nm:.4g} N m, "
        f"max constraint residual = {metrics.max_constraint_residual_m2:.3g} m^2"
    )
    chatter = ", ".join(f"{v:.4g}" for v in metrics.rms_voltage_change_V)
    lines.append(f"  voltage chatter (RMS change per controller sample) = {chatter} V")
    if math.isfinite(limit := settings.controller.voltage_limit):
        lines.append(
            f"  longest stretch at the {limit:g} V limit = {metrics.longest_saturation_s:.4g} s"
        )
    lines.append(
        f"  simulation call {metrics.simulation_call_wall_time_s * 1e3:.1f} ms; "
        f"total with outputs {total:.2f} s"
    )
    lines.append(f"  wrote {len(files)} files to {out}/: " + ", ".join(f.name for f in files))
    return lines
