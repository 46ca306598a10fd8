"""The closed loop linearised along its trajectory: eigenvalues and RK4's stable step.

The continuous loop (`..loop.graph.build_rhs`, the right-hand side the runs
integrate) is linearised at `SAMPLES` points of the trajectory, the platform
on its reference with the controller's integrator empty: exact Jacobians
(CasADi) of the state derivative with respect to the state. `rk4_limit` is the
largest step RK4 is stable at for a set of eigenvalues; `sampled_loop_radius`
tells whether a discrete controller's sampled loop is stable. Used by the step
choice (`.step_choice`) and by the diagnosis of a run that diverged
(`.diagnosis`).
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
from scipy.linalg import expm

from ..choices import ControllerMode
from ..loop.graph import build_rhs
from ..loop.structure import STAGE_REFERENCE, LoopStructure
from ..model.linear_plant import plant_jacobians
from ..model.robot import Robot
from .run_inputs import constants_vector, feedforward_voltage
from .settings import NO_DERIVATIVE_FILTER, CoupledGains, PIDGains, RunSettings

#: Points along the trajectory where the loop is linearised.
SAMPLES = 200


def sample_times(settings: RunSettings) -> np.ndarray:
    """The `SAMPLES` times (s) the loop is linearised at, over the trajectory."""
    return np.linspace(0.0, settings.trajectory.duration, SAMPLES)


def rk4_limit(eigenvalues: np.ndarray) -> tuple[float, complex]:
    """The largest h with |R(h lambda)| <= 1 for every stable eigenvalue, and the one that sets it.

    Eigenvalues with a non-negative real part (the loop itself not decaying
    there) or |lambda| below 1e-9 1/s do not limit the step.
    """
    candidates = [
        lam for lam in np.ravel(eigenvalues) if abs(lam) > 1e-9 and lam.real < -1e-9 * abs(lam)
    ]
    best, which = math.inf, complex(0.0)
    for lam in candidates:
        h = np.linspace(0.0, 3.0 / abs(lam), 3001)[1:]
        z = h * lam
        growth = np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
        unstable = growth > 1.0 + 1e-12
        if unstable.any():
            limit = float(h[np.argmax(unstable)] - h[0])
            if limit < best:
                best, which = limit, complex(lam)
    return best, which


def loop_eigenvalues(
    robot: Robot, settings: RunSettings, plant_only: bool | None = None
) -> np.ndarray:
    """Eigenvalues of the linearised loop at `SAMPLES` points along the trajectory.

    Parameters
    ----------
    plant_only : bool, optional
        The plant's own eigenvalues (gains zero): default for a discrete
        controller, which holds its voltage over a step.

    Returns
    -------
    ndarray, shape (SAMPLES, n_x), complex, 1/s
        Per point (at `sample_times`) the eigenvalues of the continuous loop's
        Jacobian with respect to its state.
    """
    discrete = (
        settings.controller.mode is ControllerMode.DISCRETE if plant_only is None else plant_only
    )
    structure = LoopStructure(
        ControllerMode.CONTINUOUS, settings.motor.armature is not None, settings.controller.coupled
    )
    rhs = build_rhs(structure)
    symbols = [ca.SX.sym(name, rhs.sparsity_in(i)) for i, name in enumerate(rhs.name_in())]
    jacobian = ca.Function("A", symbols, [ca.jacobian(rhs(*symbols), symbols[0])])
    trajectory = settings.trajectory
    t = sample_times(settings)
    p, p_dot, p_ddot = trajectory.evaluate(t)
    theta = robot.ik(p)[:, :, 0]
    theta_dot = np.einsum("nij,nj->ni", robot.jacobian(p), p_dot)
    motor, feedforward = settings.motor, settings.controller.feedforward
    v_ff = feedforward_voltage(robot, motor, feedforward, p, p_dot, p_ddot, theta_dot)
    state = {"p": p, "p_dot": p_dot, "integral": np.zeros_like(p)}
    if motor.armature is not None:  # the current that gives the holding torque
        tau_hold, _ = robot.inverse_dynamics(p, np.zeros_like(p), np.zeros_like(p))
        state["current"] = tau_hold / motor.armature.K_t
    x = structure.state.join(state)
    r = STAGE_REFERENCE.join({"theta_ref": theta, "theta_dot_ref": theta_dot, "v_ff": v_ff})
    controller = settings.controller
    if discrete:  # the voltage is held over a step: the plant alone
        zero = CoupledGains.of(PIDGains(0.0, 0.0, 0.0)) if controller.coupled else PIDGains(0, 0, 0)
        controller = dataclasses.replace(controller, gains=zero)
    constants = constants_vector(structure, dataclasses.replace(settings, controller=controller))
    matrices = np.array(
        jacobian.map(SAMPLES)(x.T, r.T, robot.params.vector(), constants)
    )  # (n, n * SAMPLES), column-major per point
    n = x.shape[1]
    return np.linalg.eigvals(matrices.reshape(n, SAMPLES, n).transpose(1, 0, 2))


def sampled_loop_radius(
    robot: Robot, settings: RunSettings, period_steps: int | None = None
) -> tuple[float, float] | None:
    """The largest spectral radius of the discrete controller's sampled loop along the run.

    At each of the `SAMPLES` points (`sample_times`) the plant (p, p_dot) is
    linearised exactly (CasADi Jacobians of the generated forward dynamics)
    with the platform held still on its reference by the holding torque,
    discretised over the controller period T with the voltage held
    (zero-order hold: the matrix exponential of the augmented system), and
    closed with the sampled PID of `..loop.graph` (integral z += T e, filtered
    difference D = (T_f D + K_d (e - e_prev)) / (T_f + T),
    V = K_i z + K_p e + D), anti-windup and limits aside. A radius above 1
    somewhere: the sampled loop is unstable there, whatever the step. (On the
    paper's run this frozen-pose test calls every rate right: 200, 250 and
    333 Hz are above 1 and their nonlinear runs diverge, 500 Hz is below.)

    Parameters
    ----------
    period_steps : int, optional
        T in steps of ``settings.dt`` (default the settings' own).

    Returns
    -------
    (float, float) or None
        The largest radius and the time (s) of the point where it is largest;
        None for a continuous controller or an armature motor (not modelled here).
    """
    controller = settings.controller
    if controller.mode is not ControllerMode.DISCRETE or settings.motor.armature is not None:
        return None
    t = sample_times(settings)
    p = settings.trajectory.evaluate(t)[0]
    zero = np.zeros_like(p)
    tau_hold, _ = robot.inverse_dynamics(p, zero, zero)
    jacobians = plant_jacobians().map(SAMPLES)
    A, B, T = (
        np.array(m).reshape(-1, SAMPLES, m.size2() // SAMPLES).transpose(1, 0, 2)
        for m in jacobians(np.hstack([p, zero]).T, tau_hold.T, robot.params.vector())
    )  # each (SAMPLES, rows, columns)
    C = T[:, :3, :]  # d theta1 / d x
    B = B * settings.motor.K_m  # input: the motor voltage
    period = (period_steps or settings.period_steps) * settings.dt
    augmented = np.zeros((SAMPLES, 9, 9))
    augmented[:, :6, :6], augmented[:, :6, 6:] = A * period, B * period
    exponential = expm(augmented)
    Ad, Bd = exponential[:, :6, :6], exponential[:, :6, 6:]
    G_i, G_p, G_d = CoupledGains.of(controller.gains).matrices()
    T_f = controller.derivative_filter or NO_DERIVATIVE_FILTER
    # state (x_k, z_{k-1}, e_{k-1}, D_{k-1}) -> (x_{k+1}, z_k, e_k, D_k), e_k = -C x_k
    eye, zeros = np.broadcast_to(np.eye(3), (SAMPLES, 3, 3)), np.zeros((SAMPLES, 3, 3))
    e_row = np.concatenate([-C, zeros, zeros, zeros], axis=2)
    z_row = np.concatenate([-period * C, eye, zeros, zeros], axis=2)
    d_row = np.concatenate([-G_d @ C, zeros, -G_d @ eye, T_f * eye], axis=2) / (T_f + period)
    v_row = G_i @ z_row + G_p @ e_row + d_row
    x_row = np.concatenate([Ad, np.zeros((SAMPLES, 6, 9))], axis=2) + Bd @ v_row
    closed = np.concatenate([x_row, z_row, e_row, d_row], axis=1)
    radius = np.abs(np.linalg.eigvals(closed)).max(axis=1)
    worst = int(np.argmax(radius))
    return float(radius[worst]), float(t[worst])
