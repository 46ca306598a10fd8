"""A coupled LQR with integral action, designed on the linearised full model.

Where the paper designs each joint's PID on a decoupled single-link model,
this designs one 3-input law on the full coupled plant linearised at a pose
(`...model.robot.Robot.linearize`, joint coordinates, at rest with the
holding torque). With e = theta_ref - theta1 and the reference held, the
linearised error dynamics are

    e_ddot = A21 e + A22 e_dot - B2 K_m V,

so on x = (int e, e, e_dot) (9 states, per joint)

    A = [[0, I, 0], [0, 0, I], [0, A21, A22]],  B = [0; 0; -B2 K_m],

and u = -K x (python-control's ``lqr``, Q = diag(Q1, Q2, Q3) applied to each
joint's three states, R times the identity) gives the coupled PID
V = G_i int(e) + G_p e + G_d e_dot with (G_i, G_p, G_d) = -K: a
`..setup.settings.CoupledGains`. It runs on the full nonlinear loop exactly as
the PID does (same motors, limits, anti-windup, discrete options). For an
armature motor the design takes its static gain K_t / R for K_m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...loop.settings import CoupledGains, Motor
from ...model.robot import Robot
from ..setup.settings import PAPER_Q, PAPER_R, require_positive


@dataclass(frozen=True)
class CoupledTuning:
    """The result of `coupled_lqr`: the gains, the closed loop's poles and what made them.

    Attributes
    ----------
    gains : CoupledGains
    poles : ndarray, shape (9,), complex, 1/s
        Eigenvalues of the linearised closed loop A - B K.
    pose : ndarray, shape (3,), m
        Where the plant was linearised.
    Q : tuple of 3 float
    R : float
    """

    gains: CoupledGains
    poles: np.ndarray
    pose: np.ndarray
    Q: tuple[float, float, float]
    R: float


def coupled_lqr(
    robot: Robot, pose: Any, Q: Any = PAPER_Q, R: float = PAPER_R, motor: Motor | None = None
) -> CoupledTuning:
    """The coupled LQR-PID of ``robot`` linearised at ``pose`` (m), weights Q (3) and R.

    Raises
    ------
    ParameterError
        Weights that are not 3 numbers >= 0, R <= 0, or a linearisation that is not
        controllable (said so with its rank, rather than the Riccati solver's error).
    UnreachableError, InputError
        A pose outside the workspace or singular (from `Robot.linearize`).
    """
    import control

    weights = np.asarray(Q, dtype=float)
    if weights.shape != (3,) or not np.isfinite(weights).all() or (weights < 0).any():
        raise ParameterError(f"Q = {Q!r} must be 3 finite numbers >= 0 (int e, e, e_dot)")
    require_positive("R", R, "(weight)")
    motor = motor or Motor()
    gain = motor.K_m if motor.armature is None else motor.armature.K_t / motor.armature.R
    plant = robot.linearize(pose, coordinates="joint")
    A21, A22, B2 = plant.A[3:, :3], plant.A[3:, 3:], plant.B[3:]
    zero, eye = np.zeros((3, 3)), np.eye(3)
    A = np.block([[zero, eye, zero], [zero, zero, eye], [zero, A21, A22]])
    B = np.vstack([zero, zero, -B2 * gain])
    rank = int(np.linalg.matrix_rank(control.ctrb(A, B)))
    if rank < A.shape[0]:
        raise ParameterError(
            f"the plant linearised at p = {tuple(float(v) for v in pose)} m is not controllable "
            f"(controllability rank {rank} of {A.shape[0]}): no LQR design exists there"
        )
    K, _, poles = control.lqr(A, B, np.kron(np.diag(weights), eye), R * eye, method="scipy")
    G = -np.asarray(K)
    gains = CoupledGains(G[:, 0:3], G[:, 3:6], G[:, 6:9])  # type: ignore[arg-type]
    Q_tuple = (float(weights[0]), float(weights[1]), float(weights[2]))
    return CoupledTuning(gains, np.asarray(poles), np.asarray(pose, dtype=float), Q_tuple, float(R))
