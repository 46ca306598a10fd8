"""The closed loop linearised along its trajectory: eigenvalues and RK4's stable step.

The continuous loop (`...loop.graph.build_rhs`, the right-hand side the runs
integrate) is linearised at `SAMPLES` points of the trajectory, the platform
on its reference with the controller's integrator empty: exact Jacobians of
the state derivative with respect to the state (`.loop_jacobians`, compiled). `rk4_limit` is the
largest step RK4 is stable at for a set of eigenvalues; `sampled_loop_radius`
tells whether a discrete controller's sampled loop is stable. Used by the step
choice (`.step_choice`) and by the diagnosis of a run that diverged
(`.diagnosis`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...choices import ControllerMode
from ...loop.settings import CoupledGains, PIDGains
from ...loop.structure import STAGE_REFERENCE, LoopStructure
from ...model.linear_plant import plant_jacobians
from ...model.robot import Robot
from ..execution.inputs import constants_vector, feedforward_voltage
from ..setup.settings import RunSettings
from .loop_jacobians import loop_jacobians

#: Points along the trajectory where the loop is linearised.
SAMPLES = 200


def sample_times(settings: RunSettings) -> np.ndarray:
    """The `SAMPLES` times (s) the loop is linearised at, over the trajectory."""
    return np.linspace(0.0, settings.trajectory.duration, SAMPLES)


#: Steps of the grid `rk4_limit` searches each eigenvalue's ray on, up to 3 / |lambda|.
_RAY_POINTS = 3000
#: The coarse grid's step in fine steps: a ray is scanned coarsely, then finely within the
#: first coarse step that leaves the stability region.
_COARSE = 30
#: RK4 is stable for every h lambda in the left half-plane with |h lambda| below this (the
#: least first exit from the stability region over the left half-plane's directions,
#: at 122.65 deg; 2.785 on the negative real axis).
LEFT_HALF_DISC = 2.6156
#: No ray in the left half-plane leaves RK4's stability region later than this (at 97.75 deg).
FARTHEST_EXIT = 2.961


def _rk4_growth(z: np.ndarray) -> np.ndarray:
    """|R(z)| of classical RK4, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24."""
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def _ray_limits(candidates: np.ndarray) -> np.ndarray:
    """Per stable eigenvalue (1/s, 1-D) the last stable step of its ray's grid, s (inf if the
    ray does not leave the region within 3 / |lambda|)."""
    direction = candidates / np.abs(candidates)
    step = 3.0 / _RAY_POINTS  # of |h lambda|
    coarse = np.arange(_COARSE, _RAY_POINTS + 1, _COARSE)  # grid indices, 1-based
    outside = _rk4_growth(coarse[None, :] * step * direction[:, None]) > 1.0 + 1e-12
    rows = np.flatnonzero(outside.any(axis=1))
    first = coarse[np.argmax(outside[rows], axis=1)]  # the first coarse point outside
    fine = first[:, None] - _COARSE + 1 + np.arange(_COARSE)[None, :]  # its coarse step, finely
    outside = _rk4_growth(fine * step * direction[rows, None]) > 1.0 + 1e-12
    index = fine[np.arange(rows.size), np.argmax(outside, axis=1)]  # first fine point outside
    limits = np.full(candidates.shape, math.inf)
    limits[rows] = (index - 1) * step / np.abs(candidates[rows])
    return limits


def rk4_row_limits(eigenvalues: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``eigenvalues`` (k, m), 1/s, the largest h (s) with |R(h lambda)| <= 1 for
    each of its eigenvalues, and the eigenvalue that sets it (inf and 0 where none does).

    Each eigenvalue's ray is searched on a grid of `_RAY_POINTS` steps up to
    3 / |lambda| (the last stable grid step counts), coarsely first and then
    finely within the first coarse step that leaves the region; only those
    whose ray can exit first (|lambda| within `LEFT_HALF_DISC` / `FARTHEST_EXIT`
    of the row's largest) are searched. Eigenvalues with a non-negative real
    part (the loop itself not decaying there) or |lambda| below 1e-9 1/s do not
    limit the step.
    """
    values = np.asarray(eigenvalues, dtype=complex)
    k = len(values)
    if values.shape[1] == 0:
        return np.full(k, math.inf), np.zeros(k, dtype=complex)
    size = np.abs(values)
    stable = (size > 1e-9) & (values.real < -1e-9 * size)
    largest = np.where(stable, size, 0.0).max(axis=1)
    grid = 3.0 / _RAY_POINTS  # a grid limit is within one step of the exit
    searched = stable & (size * FARTHEST_EXIT >= largest[:, None] * (LEFT_HALF_DISC - grid))
    limits = np.full(values.shape, math.inf)
    limits[searched] = _ray_limits(values[searched])
    which = np.argmin(limits, axis=1)
    least = limits[np.arange(k), which]
    return least, np.where(np.isinf(least), 0.0, values[np.arange(k), which])


def rk4_limit(eigenvalues: np.ndarray) -> tuple[float, complex]:
    """The largest h (s) with |R(h lambda)| <= 1 for every eigenvalue (1/s, any shape), and
    the one that sets it (`rk4_row_limits`)."""
    least, fastest = rk4_row_limits(np.ravel(eigenvalues)[None, :])
    return float(least[0]), complex(fastest[0])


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
    return np.linalg.eigvals(loop_matrices(robot, settings, sample_times(settings), plant_only))


def loop_matrices(
    robot: Robot, settings: RunSettings, t: np.ndarray, plant_only: bool | None = None
) -> np.ndarray:
    """The continuous loop's Jacobians d(x_dot)/dx at times ``t`` (n,) of the trajectory,
    the platform on its reference, the integrator empty (`plant_only` as in
    `loop_eigenvalues`), the robot without its dry friction (`...model.robot.Robot.linearised`:
    the step check, ``--dt auto`` and the diagnosis follow the rule too); shape (n, n_x,
    n_x)."""
    discrete = settings.controller.sampling is not None if plant_only is None else plant_only
    structure = LoopStructure(
        ControllerMode.CONTINUOUS, settings.motor.armature is not None, settings.controller.coupled
    )
    p, p_dot, p_ddot = settings.trajectory.evaluate(t)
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
    linear_model = robot.linearised()  # without dry friction, as every linearisation
    return loop_jacobians(structure)(x, r, linear_model.params.vector()[None], constants[None])


def frozen_plant(
    robot: Robot, settings: RunSettings, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plant linearised at poses ``p`` (n, 3), m, held still there by the holding
    torque (exact CasADi Jacobians of the generated forward dynamics), from the motor
    voltages. The joints' dry friction (Coulomb and static) is left out, as in every
    linearisation (`...model.robot.Robot.linearised`); the viscous friction stays.

    Returns
    -------
    A : ndarray, shape (n, m, m)
        d x_dot / d x, x = (p, p_dot) (m = 6), with an armature (p, p_dot, i) (m = 9).
    B : ndarray, shape (n, m, 3)
        d x_dot / d V: K_m through the dynamics, or 1 / L into the currents.
    C, R : ndarray, shape (n, 3, m)
        d theta1 / d x and d theta1_dot / d x: what the controller measures.
    """
    count = len(p)
    zero = np.zeros_like(p)
    model = robot.linearised()
    tau_hold, _ = model.inverse_dynamics(p, zero, zero)
    params = model.params.vector()
    jacobians = plant_jacobians().map(count)
    A, B, T = (
        np.array(m).reshape(-1, count, m.size2() // count).transpose(1, 0, 2)
        for m in jacobians(np.hstack([p, zero]).T, tau_hold.T, params)
    )  # each (count, rows, columns)
    C, R = T[:, :3, :], T[:, 3:, :]
    armature = settings.motor.armature
    if armature is None:
        return A, B * settings.motor.K_m, C, R
    # L di/dt = V - R_a i - K_b theta1_dot, tau = K_t i (the current the holding torque's)
    eye, none = np.broadcast_to(np.eye(3), (count, 3, 3)), np.zeros((count, 3, 3))
    A = np.concatenate([
        np.concatenate([A, B * armature.K_t], axis=2),
        np.concatenate([-armature.K_b / armature.L * R, -armature.R / armature.L * eye], axis=2),
    ], axis=1)  # fmt: skip
    B = np.concatenate([np.zeros((count, 6, 3)), eye / armature.L], axis=1)
    C, R = (np.concatenate([M, none], axis=2) for M in (C, R))
    return A, B, C, R


def continuous_loop(
    robot: Robot, settings: RunSettings, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The continuous PID's loop at poses ``p`` (n, 3), frozen (`frozen_plant`): X_dot =
    A X + B V with the voltages V = K X the controller would apply, X = (x, z) with z the
    integral of the error e = -theta1 (the reference held): V = G_i z + G_p e - G_d
    theta1_dot, the derivative on the measured rate (the paper's). Shapes (n, m + 3,
    m + 3), (n, m + 3, 3), (n, 3, m + 3); closed, A + B K."""
    plant, inputs, C, R = frozen_plant(robot, settings, p)
    count, m = plant.shape[0], plant.shape[1]
    G_i, G_p, G_d = CoupledGains.of(settings.controller.gains).matrices()
    A = np.zeros((count, m + 3, m + 3))
    A[:, :m, :m], A[:, m:, :m] = plant, -C
    B = np.concatenate([inputs, np.zeros((count, 3, 3))], axis=1)
    K = np.concatenate([-G_p @ C - G_d @ R, np.broadcast_to(G_i, (count, 3, 3))], axis=2)
    return A, B, K


def sampled_loop(
    robot: Robot, settings: RunSettings, p: np.ndarray, period_steps: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The discrete controller's sampled loop at poses ``p`` (n, 3), frozen
    (`frozen_plant`): X_(k+1) = Phi X_k + Gamma V_k with the voltages V_k = K X_k that
    reach the motor at sample k.

    The plant is discretised over the controller period T with the voltage held
    (zero-order hold: the matrix exponential of the augmented system) and closed with
    the sampled PID of `...loop.graph` (integral z += T e, filtered difference D =
    (T_f D + K_d (e - e_prev)) / (T_f + T), V = K_i z + K_p e + D, reaching the motor
    ``delay_samples`` periods later), anti-windup, limits and the encoder's rounding
    aside. X = (x_k, z_(k-1), e_(k-1), D_(k-1), the delay line P_1 .. P_K); closed,
    Phi + Gamma K.

    Parameters
    ----------
    period_steps : int, optional
        T in steps of ``settings.dt`` (default the settings' own).
    """
    controller, sampling = settings.controller, settings.controller.sampling
    if sampling is None:
        raise ValueError("a sampled loop needs a discrete controller (a Sampling)")
    A, B, C, _ = frozen_plant(robot, settings, p)
    count, m = A.shape[0], A.shape[1]
    period = (period_steps or settings.period_steps) * settings.dt
    augmented = np.zeros((count, m + 3, m + 3))
    augmented[:, :m, :m], augmented[:, :m, m:] = A * period, B * period
    from scipy.linalg import expm  # on use: SciPy's linalg is half a second of every import

    exponential = expm(augmented)
    Ad, Bd = exponential[:, :m, :m], exponential[:, :m, m:]
    G_i, G_p, G_d = CoupledGains.of(controller.gains).matrices()
    T_f = sampling.derivative_filter
    # (x_k, z_{k-1}, e_{k-1}, D_{k-1}, P_1 .. P_K) -> (x_{k+1}, z_k, e_k, D_k, P'),
    # e_k = -C x_k, V_k the PID's: x_{k+1} = Ad x_k + Bd (V_k, or P_1 with a delay),
    # P'_j = P_{j+1}, P'_K = V_k
    delay = sampling.delay_samples
    eye, zeros = np.broadcast_to(np.eye(3), (count, 3, 3)), np.zeros((count, 3, 3))
    line = [zeros] * delay

    def row(*blocks: np.ndarray) -> np.ndarray:
        return np.concatenate([*blocks, *line], axis=2)

    e_row = row(-C, zeros, zeros, zeros)
    z_row = row(-period * C, eye, zeros, zeros)
    d_row = row(-G_d @ C, zeros, -G_d @ eye, T_f * eye) / (T_f + period)
    v_row = G_i @ z_row + G_p @ e_row + d_row
    size, first = v_row.shape[2], m + 9  # P_1 sits after the entries of (x, z, e, D)
    pending = [np.zeros((count, 3, size)) for _ in range(delay)]
    for j in range(delay):
        if j + 1 < delay:
            pending[j][:, :, first + 3 * (j + 1) : first + 3 * (j + 2)] = np.eye(3)
        else:
            pending[j] = v_row
    applied = v_row if delay == 0 else np.zeros((count, 3, size))
    if delay:
        applied[:, :, first : first + 3] = np.eye(3)
    x_row = np.concatenate([Ad, np.zeros((count, m, size - m))], axis=2)
    Phi = np.concatenate([x_row, z_row, e_row, d_row, *pending], axis=1)
    Gamma = np.concatenate([Bd, np.zeros((count, size - m, 3))], axis=1)
    return Phi, Gamma, applied


def sampled_loop_radius(
    robot: Robot, settings: RunSettings, period_steps: int | None = None
) -> tuple[float, float] | None:
    """The largest spectral radius of the discrete controller's sampled loop along the run.

    At each of the `SAMPLES` points (`sample_times`) the sampled loop of `sampled_loop`
    (the plant frozen at the reference, the sampled PID, the delay line). A radius
    above 1 somewhere: the sampled loop is unstable there, whatever the step. (On the
    paper's run this frozen-pose test calls every rate right: 200, 250 and 333 Hz are
    above 1 and their nonlinear runs diverge, 500 Hz is below.)

    Parameters
    ----------
    period_steps : int, optional
        T in steps of ``settings.dt`` (default the settings' own).

    Returns
    -------
    (float, float) or None
        The largest radius and the time (s) of the point where it is largest;
        None for a continuous controller or an armature motor (the divergence diagnosis
        has not been checked on the armature's sampled loop).
    """
    if settings.controller.sampling is None or settings.motor.armature is not None:
        return None
    t = sample_times(settings)
    Phi, Gamma, K = sampled_loop(robot, settings, settings.trajectory.evaluate(t)[0], period_steps)
    radius = np.abs(np.linalg.eigvals(Phi + Gamma @ K)).max(axis=1)
    worst = int(np.argmax(radius))
    return float(radius[worst]), float(t[worst])
