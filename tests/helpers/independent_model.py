"""An independent NumPy model of the Maryland manipulator's closed loop, for tests.

Shares nothing with the generated code: the IK is the closed form of derive/CONVENTIONS.md
written out here, J and the J-dot terms come from finite differences of that
IK, and the dynamics is d'Alembert's principle in task space,

    (m_P I + I_eq J^T J) p_ddot = J^T (tau - G_theta - I_eq Jdot p_dot) + m_P g_vec,

with G_theta_i = dV/dtheta1_i of the input links and rod halves at B_i.
"""

from __future__ import annotations

import numpy as np

from maryland import Params


class IndependentModel:
    """Closed-form IK and task-space dynamics of one parameter set (NumPy)."""

    def __init__(self, params: Params) -> None:
        self.P = params
        m_a, m_b, m_p, I_m = params.masses()
        self.m_P = m_p + 3 * m_b
        self.a, self.b, self.d, self.e, self.r, self.h, self.s, self.f = (
            np.array(getattr(params, key)) for key in "abderhsf"
        )  # each limb's, (3,)
        self.I_eq = I_m + m_a * self.a**2 / 3 + m_b * self.a**2  # per limb
        self.link_mass = m_a / 2 + m_b
        self.gravity = np.array(params.gravity)
        self.cos_phi, self.sin_phi = np.cos(params.phi), np.sin(params.phi)

    def theta1(self, p: np.ndarray) -> np.ndarray:
        """IK theta1 for points p (..., 3) -> (..., 3), CONVENTIONS.md section 2."""
        a, b, d, e = self.a, self.b, self.d, self.e
        x, y, z = p[..., 0:1], p[..., 1:2], p[..., 2:3]
        c_x = self.cos_phi * x + self.sin_phi * y + (self.h - self.r)
        c_y = -self.sin_phi * x + self.cos_phi * y + (self.f - self.s)
        c_z = np.broadcast_to(z, c_x.shape)
        theta3 = np.arccos(c_y / b)
        L = d + e + b * np.sin(theta3)
        theta2 = np.arccos((c_x**2 + c_z**2 - a**2 - L**2) / (2 * a * L))
        return np.arctan2(c_z, c_x) - np.arctan2(L * np.sin(theta2), a + L * np.cos(theta2))

    def jacobian_terms(self, p: np.ndarray, p_dot: np.ndarray, step: float = 1e-5):
        """theta1, J (3, 3) and Jdot p_dot (3,) from one batch of IK evaluations."""
        eye = np.eye(3) * step
        direction = p_dot * (step / max(np.linalg.norm(p_dot), 1e-12))
        points = np.vstack([p, p + eye, p - eye, p + direction, p - direction])
        theta = self.theta1(points)
        J = ((theta[1:4] - theta[4:7]) / (2 * step)).T
        scale = (np.linalg.norm(p_dot) / step) ** 2 if np.linalg.norm(p_dot) > 1e-12 else 0.0
        jdot_p_dot = (theta[7] - 2 * theta[0] + theta[8]) * scale
        return theta[0], J, jdot_p_dot

    def acceleration(self, p: np.ndarray, p_dot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """p_ddot (3,) under actuator torques tau (3,)."""
        theta1, J, jdot_p_dot = self.jacobian_terms(p, p_dot)
        link_direction = np.stack(
            [-np.sin(theta1) * self.cos_phi, -np.sin(theta1) * self.sin_phi, np.cos(theta1)], axis=1
        )
        g_theta = -self.link_mass * self.a * (link_direction @ self.gravity)
        mass = self.m_P * np.eye(3) + J.T @ (self.I_eq[:, None] * J)
        rhs = J.T @ (tau - g_theta - self.I_eq * jdot_p_dot) + self.m_P * self.gravity
        return np.linalg.solve(mass, rhs)
