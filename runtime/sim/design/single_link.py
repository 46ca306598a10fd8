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

from ...errors import ParameterError
from ...loop.settings import PAPER_MOTOR_CONSTANT, PIDGains
from ...model.params import Params
from ..setup.settings import DEFAULT_DAMPING, PAPER_Q, PAPER_R, SETTINGS

if TYPE_CHECKING:
    import control


#: sin(pi/4): the paper linearises the input link about 45 deg.
SIN_45 = math.sin(math.pi / 4)


def design_link(a: Any) -> Any:
    """The input link the single-link design models, m, of the limbs' ``a`` (3 floats, or
    (n, 3) rows): the paper designs one link for three alike, so the limbs' mean (their
    common length to the bit where they agree)."""
    a = np.asarray(a, dtype=float)
    same = (a == a[..., :1]).all(axis=-1)
    return np.where(same, a[..., 0], a.mean(axis=-1))


def inertia_and_gravity(a, m_a, m_b, m_p, I_m, g):
    """The single-link model's alpha (kg m^2) and beta (N m) of its parameters (floats or
    arrays alike): m_eq = 2 m_b + m_c/3 with m_c taken as m_p (erratum 5)."""
    m_eq = 2 * m_b + m_p / 3
    alpha = I_m + m_a * a**2 / 3 + m_eq * a**2
    beta = a * g * (m_a / 2 + m_eq)
    return alpha, beta


def error_state_space_many(
    alpha: Any, beta: Any, c_d: Any, motor_constant: Any
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the paper's eq. 14 for many models at once (floats or arrays of one shape,
    SI), shapes (n, 3, 3) and (n, 3, 1)."""
    alpha, beta, c_d, motor_constant = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (alpha, beta, c_d, motor_constant))
    )
    omega = np.sqrt(beta * SIN_45 / alpha)
    zeta = c_d / (2 * alpha * omega)
    A = np.zeros((alpha.size, 3, 3))
    A[:, 0, 1] = A[:, 1, 2] = 1.0
    A[:, 2, 1], A[:, 2, 2] = -(omega.ravel() ** 2), (-2 * zeta * omega).ravel()
    B = np.zeros((alpha.size, 3, 1))
    B[:, 2, 0] = -(motor_constant / alpha).ravel()
    return A, B


#: Newton-Kleinman steps that polish the Hamiltonian's solution (quadratic convergence).
REFINEMENTS = 3


def lqr_pid_many(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """`lqr_pid`'s gains for many models and weights at once, in NumPy (no Python loop).

    The stabilising solution of each CARE A'P + PA - P B B'P / R + Q = 0 from the
    stable eigenvectors of its Hamiltonian, polished by `REFINEMENTS` Newton-Kleinman
    steps (each a Lyapunov equation, solved as a 9 x 9 system); agrees with
    python-control's ``lqr`` to its own accuracy (1e-12 relative for extreme weights,
    round-off for the paper's), at a small fraction of its cost per model.

    Parameters
    ----------
    A, B : ndarray, shapes (n, 3, 3), (n, 3, 1)
        `error_state_space_many`.
    Q : ndarray, shape (n, 3)
        diag(Q) per row, each >= 0.
    R : ndarray, shape (n,)
        > 0.

    Returns
    -------
    ndarray, shape (n, 3)
        (K_i, K_p, K_d) per row.
    """
    n = A.shape[0]
    R3 = np.asarray(R, dtype=float).reshape(n, 1, 1)
    Qm = np.zeros((n, 3, 3))
    Qm[:, [0, 1, 2], [0, 1, 2]] = Q
    At = A.transpose(0, 2, 1)
    hamiltonian = np.block([[A, -B @ B.transpose(0, 2, 1) / R3], [-Qm, -At]])
    values, vectors = np.linalg.eig(hamiltonian)
    stable = np.take_along_axis(vectors, np.argsort(values.real, axis=1)[:, None, :3], axis=2)
    P = np.real(stable[:, 3:] @ np.linalg.inv(stable[:, :3]))
    eye = np.eye(3)
    for _ in range(REFINEMENTS):
        P = (P + P.transpose(0, 2, 1)) / 2
        K = B.transpose(0, 2, 1) @ P / R3  # (n, 1, 3)
        closed = (A - B @ K).transpose(0, 2, 1)
        # closed P + P closed' = -(Q + K' R K), vectorised row-major: (I x C + C x I) vec P
        operator = np.einsum("ij,nkl->nikjl", eye, closed) + np.einsum("nij,kl->nikjl", closed, eye)
        right = -(Qm + K.transpose(0, 2, 1) @ K * R3)
        P = np.linalg.solve(operator.reshape(n, 9, 9), right.reshape(n, 9, 1)).reshape(n, 3, 3)
    return -(B.transpose(0, 2, 1) @ P / R3)[:, 0, :]


def gravity_of(params: Params) -> float:
    """|g| of ``params``, m/s^2 (the single-link model needs only its magnitude)."""
    return math.hypot(*params.gravity)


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
        c_d = SETTINGS["c_d"].check(c_d)
        motor_constant = SETTINGS["K_m"].check(motor_constant)
        link = float(design_link(params.a))
        alpha, beta = inertia_and_gravity(link, m_a, m_b, m_p, I_m, gravity_of(params))
        return cls(alpha, beta, c_d, motor_constant)

    @property
    def gain(self) -> float:
        """K = K_m / alpha, rad/(V s^2)."""
        return self.motor_constant / self.alpha

    @property
    def omega_n(self) -> float:
        """Natural frequency sqrt(beta sin(pi/4) / alpha), rad/s."""
        return math.sqrt(self.beta * SIN_45 / self.alpha)

    @property
    def zeta(self) -> float:
        """Damping ratio c_d / (2 alpha omega_n)."""
        return self.c_d / (2 * self.alpha * self.omega_n)

    def error_state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the paper's eq. 14 for x = (int e, e, e_dot), shapes (3, 3), (3, 1)."""
        A, B = error_state_space_many(self.alpha, self.beta, self.c_d, self.motor_constant)
        return A[0], B[0]

    def transfer_function(self) -> control.TransferFunction:
        """theta / V = K_m / (alpha s^2 + c_d s + beta sin(pi/4)), rad/V."""
        import control

        return control.tf([self.motor_constant], [self.alpha, self.c_d, self.beta * SIN_45])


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
    R = SETTINGS["R"].check(R)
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
