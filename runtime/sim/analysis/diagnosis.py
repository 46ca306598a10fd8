"""Why a run diverged: the likely cause, named in the run's error.

A run whose state became non-finite has usually done one of a few things,
checked here in order of how plainly they explain it:

1. nothing held the platform up: no proportional and no integral gain; or
   the discrete controller's measurement did it: the same run without its
   delay, encoder or noise (each alone, then all) does not diverge by then;
2. the motors could not: the voltage that holds the platform still on its
   reference (the generated inverse dynamics at rest, through the motor's
   static inverse) exceeds the voltage limit somewhere, or the voltage that
   follows it (the full inverse dynamics) does;
3. the linearised closed loop is unstable where the run starts (an
   eigenvalue with a positive real part: `.linearisation.loop_eigenvalues`;
   along a moving reference frozen-time eigenvalues prove little, and the
   paper's own loop has a few positive ones there);
4. the step is beyond RK4's stability limit for the loop's fastest
   eigenvalue (`.linearisation.rk4_limit`), or a discrete controller's
   sampled loop is unstable somewhere on the trajectory
   (`.linearisation.sampled_loop_radius`, which also finds the slowest rate
   that is stable);
5. the platform had left the workspace (where its last finite position, if
   known, has no inverse kinematics) or fallen far from its reference.

Each check that applies adds a clause; none applying leaves the generic
advice. The checks cost a few milliseconds and run only for a failed run.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...errors import MarylandError, UnreachableError
from ...loop.settings import SENSING_NAMES, CoupledGains, Sampling, declared
from ...model.robot import Robot
from ..setup.settings import RunSettings
from .linearisation import loop_eigenvalues, rk4_limit, sample_times, sampled_loop_radius

#: A platform this far from its reference (m) has fallen, not drifted.
FALLEN = 0.05


def diagnose_divergence(
    robot: Robot, settings: RunSettings, t_diverged: float, p_rows: np.ndarray | None = None
) -> str:
    """The likely causes of a divergence at ``t_diverged`` (s), as one clause list.

    Parameters
    ----------
    p_rows : ndarray, shape (k, 3), m, optional
        The platform positions of the run's rows before it diverged (t_0 ..),
        for the workspace check.
    """
    causes = [
        *_control_causes(robot, settings),
        *_sensing_causes(robot, settings, t_diverged),
        *_stability_causes(robot, settings),
    ]
    causes += _workspace_causes(robot, settings, p_rows)
    if not causes:
        return "the gains, the controller rate or the step may be unstable for this robot"
    return "likely cause: " + "; ".join(causes)


def _control_causes(robot: Robot, settings: RunSettings) -> list[str]:
    controller, motor = settings.controller, settings.motor
    G_i, G_p, _ = CoupledGains.of(controller.gains).matrices()
    if not G_p.any() and not G_i.any():
        return ["K_p = K_i = 0: nothing holds the platform up against gravity, so it falls"]
    armature = motor.armature
    torque_limit = motor.torque_limit if armature is None else armature.K_t * motor.current_limit
    limit = controller.voltage_limit
    if not (np.isfinite(limit) or np.isfinite(torque_limit)):
        return []
    t = sample_times(settings)
    p, p_dot, p_ddot = settings.trajectory.evaluate(t)
    zero = np.zeros_like(p)
    tau_hold, _ = robot.inverse_dynamics(p, zero, zero)
    theta_dot = np.einsum("nij,nj->ni", robot.jacobian(p), p_dot)
    driver = (
        f"the driver's torque limit {torque_limit:g} N m" if armature is None
        else f"the driver's current limit {motor.current_limit:g} A (K_t i = {torque_limit:g} N m)"
    )  # fmt: skip
    for what, tau, speed in (
        ("hold the platform still on its reference", tau_hold, zero),
        ("follow the trajectory", robot.inverse_dynamics(p, p_dot, p_ddot)[0], theta_dot),
    ):
        volts = np.abs(motor.static_voltage(tau, speed))
        for needed, bound, name, unit in (
            (np.abs(tau), torque_limit, driver, "N m"),
            (volts, limit, f"the voltage limit {limit:g} V", "V"),
        ):
            over = needed.max(axis=1) > bound
            if over.any():
                row = int(np.argmax(over))  # the first time it is not enough
                limb = int(np.argmax(needed[row]))
                return [
                    f"{name} is below what it takes to {what}: {needed[row, limb]:.3g} {unit} "
                    f"on motor {limb + 1} at t = {t[row]:.3g} s (up to {needed.max():.3g} {unit} "
                    "along the run)"
                ]
    return []


#: How a cause names each of the discrete controller's measurement effects
#: (`...loop.settings.SENSING_NAMES`), in the order the causes list them.
_SENSING = {
    "delay_samples": "the delay of {} controller period(s) (it costs the loop phase: lower "
    "K_d, filter the derivative or raise the rate)",
    "encoder_counts": "the encoders' {} counts per revolution (their steps reach the "
    "derivative as jumps: filter it)",
    "noise_std": "the measurement noise of {} rad",
}
#: Each measurement effect left out: the sampling's default (`...loop.settings.Sampling`).
_LEFT_OUT = {d.field: d.default for d in declared(Sampling) if d.field in SENSING_NAMES}


def _sensing_causes(robot: Robot, settings: RunSettings, t_diverged: float) -> list[str]:
    """The measurement effects the divergence needs: the run up to just after it without
    each (alone, then all together) stays finite."""
    controller, sampling = settings.controller, settings.controller.sampling
    if sampling is None:
        return []
    present = [name for name in _SENSING if getattr(sampling, name) != _LEFT_OUT[name]]
    if not present:
        return []
    duration = min(settings.steps * settings.dt, t_diverged + 10 * settings.dt)

    def finite_without(names) -> bool:
        left = dataclasses.replace(sampling, **{name: _LEFT_OUT[name] for name in names})
        run = dataclasses.replace(
            settings, controller=dataclasses.replace(controller, sampling=left), duration=duration
        )
        return _finite(robot, run)

    alone = [
        f"{_SENSING[name].format(getattr(sampling, name))}: without it the same run does not "
        "diverge"
        for name in present
        if finite_without([name])
    ]
    if alone:
        return alone
    if len(present) > 1 and finite_without(present):
        named = ", ".join(present)
        return [f"the measurement's {named} together: the same run without them does not diverge"]
    return []


def _finite(robot: Robot, settings: RunSettings) -> bool:
    """Whether ``settings``' run stays finite (the whole-run C, one lane)."""
    from ..execution.executor import execute
    from ..execution.inputs import prepare_run, reference_inputs

    batch = prepare_run(reference_inputs(robot, settings), robot.params, settings)
    return execute(batch, lanes=1, traces=False).failures[0] is None


def _stability_causes(robot: Robot, settings: RunSettings) -> list[str]:
    try:
        eigenvalues = loop_eigenvalues(robot, settings, plant_only=False)
    except MarylandError:  # the trajectory itself was checked before the run
        return []
    start = eigenvalues[0]  # frozen along a moving reference the test says little; at rest
    lam = start[np.argmax(start.real)]
    if lam.real > 1e-6 * max(float(np.abs(start).max()), 1.0):
        return [
            f"the linearised closed loop is unstable where the run starts (eigenvalue "
            f"{lam.real:.3g}{lam.imag:+.3g}j 1/s): change the gains"
        ]
    limit, fastest = rk4_limit(eigenvalues)
    causes = []
    if settings.dt > limit:
        causes.append(
            f"the step dt = {settings.dt * 1e3:.4g} ms is beyond RK4's stability limit "
            f"{limit * 1e3:.4g} ms for the loop's fastest eigenvalue "
            f"{fastest.real:.4g}{fastest.imag:+.4g}j 1/s: use a smaller step, "
            "or dt = 'auto' (--dt auto)"
        )
    sampled = sampled_loop_radius(robot, settings)
    if sampled is not None and sampled[0] > 1.0:
        radius, where = sampled
        stable = next(
            (k for k in range(settings.period_steps - 1, 0, -1)
             if (sampled_loop_radius(robot, settings, k) or (0.0,))[0] <= 1.0),
            None,
        )  # fmt: skip
        advice = (
            f"raise the controller rate to {1 / (stable * settings.dt):.6g} Hz or more "
            f"(every {stable} steps)"
            if stable
            else "no rate on this step stabilises it: change the gains"
        )
        causes.append(
            f"the sampled loop at {settings.controller_rate:.6g} Hz is unstable on the "
            f"trajectory (spectral radius {radius:.4g} > 1 over one period, held at the "
            f"reference of t = {where:.3g} s): {advice}"
        )
    return causes


def _workspace_causes(robot: Robot, settings: RunSettings, p_rows: np.ndarray | None) -> list[str]:
    if p_rows is None or len(p_rows) == 0:
        return []
    finite = np.isfinite(p_rows).all(axis=1)
    if not finite.any():
        return []
    last = int(np.flatnonzero(finite)[-1])
    p = p_rows[last]
    t = last * settings.dt
    point = ", ".join(f"{v:.4g}" for v in p)
    try:
        robot.ik(p)
    except UnreachableError as exc:
        return [
            f"the platform had left the workspace by t = {t:.4g} s (p = ({point}) m: {exc.reason})"
        ]
    reference = settings.trajectory.evaluate(np.array([t]))[0][0]
    away = float(np.linalg.norm(p - reference))
    if away > FALLEN:
        return [f"the platform was {away * 1e2:.3g} cm from its reference at t = {t:.4g} s"]
    return []
