"""The paper's single-link linear model, its LQR-tuned PID gains and its linear response.

Sketch (the paper's sections 4-5; derive/CONVENTIONS.md section 5). One input
link, linearised about 45 deg:

    theta / tau = 1 / (alpha s^2 + c_d s + beta sin(pi/4))
    alpha = I_m + m_a a^2/3 + m_eq a^2,  beta = a g (m_a/2 + m_eq),  m_eq = 2 m_b + m_c/3

with m_c taken as the platform mass m_p (the paper never defines it: erratum
5). With the motor tau = K_m V and V the controller output: K = K_m / alpha,
omega_n^2 = beta sin(pi/4) / alpha, 2 zeta omega_n = c_d / alpha.

LQR on the error state x = (integral of e, e, e_dot), e = q_ref - q_act:

    A = [[0, 1, 0], [0, 0, 1], [0, -omega_n^2, -2 zeta omega_n]],  B = (0, 0, -K)

u = -K_lqr x, so (K_i, K_p, K_d) = -K_lqr = R^-1 K (P13, P23, P33): a PID law
V = K_i int(e) + K_p e + K_d e_dot. Solved by python-control's ``lqr`` with
its SciPy backend (no slycot needed). python-control takes over a second to
import, so the functions that use it import it: the command line and
``import maryland`` do not pay for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..model.params import Params
from .settings import (
    DEFAULT_DAMPING,
    PAPER_MOTOR_CONSTANT,
    PAPER_Q,
    PAPER_R,
    PIDGains,
    require_nonnegative,
    require_positive,
)

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class SingleLinkModel:
    """The paper's linear model of one input link with its motor.

    Attributes
    ----------
    alpha : float, kg m^2
    beta : float, N m
    c_d : float, N m s/rad
        Viscous damping (the paper gives none: default 0).
    motor_constant : float, N m/V
    """

    alpha: float
    beta: float
    c_d: float
    motor_constant: float

    @classmethod
    def from_params(
        cls,
        params: Params,
        c_d: float = DEFAULT_DAMPING,
        motor_constant: float = PAPER_MOTOR_CONSTANT,
    ) -> SingleLinkModel:
        """The model of ``params`` (masses needed; gravity magnitude from the vector)."""
        m_a, m_b, m_p, I_m = params.masses()
        require_nonnegative("c_d", c_d, "N m s/rad")
        require_positive("K_m", motor_constant, "N m/V")
        m_eq = 2 * m_b + m_p / 3  # m_c of the paper taken as m_p (erratum 5)
        alpha = I_m + m_a * params.a**2 / 3 + m_eq * params.a**2
        g = math.hypot(*params.gravity)
        beta = params.a * g * (m_a / 2 + m_eq)
        return cls(alpha, beta, c_d, motor_constant)

    @property
    def gain(self) -> float:
        """K = K_m / alpha, rad/(V s^2)."""
        return self.motor_constant / self.alpha

    @property
    def omega_n(self) -> float:
        """Natural frequency sqrt(beta sin(pi/4) / alpha), rad/s."""
        return math.sqrt(self.beta * math.sin(math.pi / 4) / self.alpha)

    @property
    def zeta(self) -> float:
        """Damping ratio c_d / (2 alpha omega_n)."""
        return self.c_d / (2 * self.alpha * self.omega_n)

    def error_state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the paper's eq. 14 for x = (int e, e, e_dot), shapes (3, 3), (3, 1)."""
        w, z = self.omega_n, self.zeta
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(w**2), -2 * z * w]])
        B = np.array([[0.0], [0.0], [-self.gain]])
        return A, B

    def transfer_function(self) -> control.TransferFunction:
        """theta / V = K_m / (alpha s^2 + c_d s + beta sin(pi/4)), rad/V."""
        import control

        return control.tf(
            [self.motor_constant], [self.alpha, self.c_d, self.beta * math.sin(math.pi / 4)]
        )


@dataclass(frozen=True)
class LQRTuning:
    """The result of `lqr_pid`: gains, the Riccati solution and closed-loop poles."""

    gains: PIDGains
    riccati: np.ndarray  # P, shape (3, 3)
    poles: np.ndarray  # eig(A - B K), shape (3,), complex, 1/s
    model: SingleLinkModel
    Q: np.ndarray
    R: float


def lqr_pid(model: SingleLinkModel, Q: Any = PAPER_Q, R: float = PAPER_R) -> LQRTuning:
    """LQR-tuned PID gains for ``model`` (default: the paper's weights, Q = I, R = 0.01).

    Parameters
    ----------
    Q : array_like, shape (3,) or (3, 3)
        State weight (a diagonal given as 3 numbers, or a full symmetric
        positive semi-definite matrix) for (int e, e, e_dot).
    R : float
        Input weight, > 0.
    """
    Q_matrix = np.asarray(Q, dtype=float)
    if Q_matrix.shape == (3,):
        Q_matrix = np.diag(Q_matrix)
    if Q_matrix.shape != (3, 3) or not np.isfinite(Q_matrix).all():
        raise ParameterError(f"Q = {Q!r} must be 3 finite numbers (diagonal) or a 3x3 matrix")
    if not np.allclose(Q_matrix, Q_matrix.T) or np.linalg.eigvalsh(Q_matrix).min() < -1e-12:
        raise ParameterError(f"Q = {Q_matrix.tolist()} must be symmetric positive semi-definite")
    require_positive("R", R, "(weight)")
    import control

    A, B = model.error_state_space()
    K, P, poles = control.lqr(A, B, Q_matrix, np.array([[R]]), method="scipy")
    K_i, K_p, K_d = (float(k) for k in -np.asarray(K).ravel())
    return LQRTuning(PIDGains(K_i, K_p, K_d), np.asarray(P), np.asarray(poles), model, Q_matrix, R)


def lqr_pid_jacobian(model: SingleLinkModel, Q: Any = PAPER_Q, R: float = PAPER_R) -> np.ndarray:
    """d (K_i, K_p, K_d) / d (Q1, Q2, Q3, R) of `lqr_pid` with Q = diag(Q1, Q2, Q3), exact.

    Implicit differentiation of the Riccati equation A'P + PA - P B B'P / R + Q = 0:
    a change dQ, dR moves P by the solution dP of the Lyapunov equation
    A_cl' dP + dP A_cl = -(dQ + dR (P B)(P B)' / R^2), A_cl = A - B K, and the
    gains -K = -B'P / R by -(B' dP / R - dR B'P / R^2).

    Returns
    -------
    ndarray, shape (3, 4)
        Rows K_i, K_p, K_d (their units, `GAIN_UNITS`); columns Q1, Q2, Q3, R.
    """
    from scipy.linalg import solve_continuous_lyapunov

    weights = np.asarray(Q, dtype=float)
    if weights.shape != (3,):
        raise ParameterError(f"Q = {Q!r}: the Jacobian is for a diagonal Q, 3 numbers")
    tuning = lqr_pid(model, weights, R)
    A, B = model.error_state_space()
    P = tuning.riccati
    K = B.T @ P / R
    closed = A - B @ K
    PB = P @ B
    columns = []
    for k in range(4):
        dQ = np.zeros((3, 3))
        dR = 1.0 if k == 3 else 0.0
        if k < 3:
            dQ[k, k] = 1.0
        dP = solve_continuous_lyapunov(closed.T, -(dQ + dR * PB @ PB.T / R**2))
        dK = B.T @ dP / R - dR * B.T @ P / R**2
        columns.append(-dK.ravel())
    return np.column_stack(columns)


def linear_closed_loop(model: SingleLinkModel, gains: PIDGains) -> control.TransferFunction:
    """theta / theta_ref of the paper's linear loop: C G / (1 + C G), C = K_p + K_i/s + K_d s."""
    import control

    controller = control.tf([gains.K_d, gains.K_p, gains.K_i], [1.0, 0.0])
    return control.feedback(controller * model.transfer_function(), 1)


def linear_response(
    model: SingleLinkModel, gains: PIDGains, t: np.ndarray, theta_ref: np.ndarray
) -> np.ndarray:
    """theta(t) of the linear single-link loop following ``theta_ref`` (rad, shape (N,)).

    The model is linear in deviations about the start: it is driven by
    theta_ref - theta_ref[0] from rest and its answer is offset by theta_ref[0].
    """
    import control

    loop = linear_closed_loop(model, gains)
    response = control.forced_response(loop, T=t, U=theta_ref - theta_ref[0])
    return theta_ref[0] + np.asarray(response.outputs).ravel()


def paper_gains(params: Params) -> PIDGains:
    """The paper's PID gains for ``params``: LQR with Q = I, R = 0.01 on its single-link model."""
    return lqr_pid(SingleLinkModel.from_params(params)).gains
