"""Tsai's point-mass model of the Maryland manipulator in the six coordinates q.

Sketch (CONVENTIONS.md section 4). Each limb has two parallelogram rods of mass m_b,
each split half at B_i and half at C_i; the input link is a uniform rod m_a
with rotor inertia I_m. With m_P = m_p + 3 m_b and I_eq_i = I_m + m_a a_i^2/3 + m_b a_i^2
(limb i's input link a_i):

    T = 1/2 m_P |p_dot|^2 + 1/2 sum_i I_eq_i theta1_i_dot^2
    V = -m_P g_vec . p - sum_i (m_a/2 + m_b) g_vec . (A_iB_i in the base frame)

which for g_vec = (0, 0, -g) is the paper's V = m_P g p_z + sum (m_a/2 + m_b) g a
sin theta1_i. Generalised forces Q = (f_ext on the platform, tau - tau_f on the inputs):
the actuators' torque tau less the joints' friction tau_f(theta1_dot) (`joint_friction`).
"""

from __future__ import annotations

import sympy as sp

from ..runtime.model.params import FRICTION_KEYS
from . import kinematics
from .lagrange import ConstrainedLagrangian, constrained_lagrangian
from .symbols import (
    P,
    gravity,
    limb_directions,
    p,
    p_dot,
    q,
    q_dot,
    theta1,
    theta1_dot,
)


def platform_mass() -> sp.Expr:
    """m_P = m_p + 3 m_b, kg: the platform plus the C_i halves of the rods."""
    return P.m_p + 3 * P.m_b


def equivalent_inertia(limb: int) -> sp.Expr:
    """I_eq_i = I_m + m_a a_i^2/3 + m_b a_i^2, kg m^2, about limb ``limb``'s (0, 1 or 2)
    actuator axis."""
    a = getattr(P, f"a_{limb + 1}")
    return P.I_m + P.m_a * a**2 / 3 + P.m_b * a**2


def kinetic_energy() -> sp.Expr:
    """T(q_dot), J."""
    return platform_mass() * (p_dot.T * p_dot)[0] / 2 + sum(
        equivalent_inertia(i) * rate**2 / 2 for i, rate in enumerate(theta1_dot)
    )


def potential_energy() -> sp.Expr:
    """V(q), J, for the gravity vector (g_x, g_y, g_z) of the parameters."""
    link_mass = P.m_a / 2 + P.m_b  # input link's centre (a/2) plus the B_i halves
    V = -platform_mass() * (gravity.T * p)[0]
    for i in range(3):
        base_link = kinematics.rotation_z(*limb_directions[i]) * kinematics.input_link_vector(
            theta1[i], i
        )
        V -= link_mass * (gravity.T * base_link)[0]
    return V


def joint_friction() -> sp.Matrix:
    """tau_f(theta1_dot), (3, 1) N m: the friction torque at each actuated joint, opposing
    it (CONVENTIONS.md section 4): viscous w + tanh(w / smoothing_velocity) (coulomb +
    (static - coulomb) exp(-(w / stribeck_velocity)^2)), w = theta1_dot_i."""
    torques = []
    for i, w in enumerate(theta1_dot, start=1):
        viscous, coulomb, static, stribeck, smoothing = (
            getattr(P, f"{key}_{i}") for key in FRICTION_KEYS
        )
        dry = coulomb + (static - coulomb) * stribeck_hump(w / stribeck)
        torques.append(viscous * w + smooth_sign(w / smoothing) * dry)
    return sp.Matrix(torques)


#: The bound of the friction's exp arguments, both laws' (+-40): beyond it tanh is +-1 to
#: double precision (1 - tanh(20) = 8.5e-18) and the hump exp(-40) = 4.2e-18 of its height,
#: below half an ulp of the static friction.
EXP_ARGUMENT_LIMIT = 40


def smooth_sign(x: sp.Expr) -> sp.Expr:
    """tanh(x), as 1 - 2 / (exp(2 x) + 1) with 2 x clamped to +-`EXP_ARGUMENT_LIMIT`: one
    exp (the project's own in the generated C: `..runtime.model.c_printer.OWN_MATHS`), no
    overflow, and a derivative that stays finite (zero beyond the clamp, where
    tanh's is below 1e-16). Equal to tanh within an absolute 2e-16."""
    half = sp.Rational(EXP_ARGUMENT_LIMIT, 2)
    clamped = sp.Min(sp.Max(x, -half), half)
    return 1 - 2 / (sp.exp(2 * clamped) + 1)


def stribeck_hump(x: sp.Expr) -> sp.Expr:
    """exp(-x^2) with x^2 clamped to `EXP_ARGUMENT_LIMIT`: held at exp(-40) = 4.2e-18
    beyond |x| = 6.3 (so the friction law is exact to below half an ulp of the static
    friction) and never near exp's underflow."""
    return sp.exp(-sp.Min(x**2, EXP_ARGUMENT_LIMIT))


def equations_of_motion() -> ConstrainedLagrangian:
    """Lagrange's equations with multipliers for the torus constraints.

    The constraints are differentiated through w_i = B_iC_i (chain rule in
    `.lagrange`): Gamma_i is a small function of w_i, and w_i a
    small function of (p, theta1_i).
    """
    lagrangian = kinetic_energy() - potential_energy()
    return constrained_lagrangian(
        lagrangian,
        q,
        q_dot,
        kinematics.constraints_of_w(),
        kinematics.constraint_intermediates(),
    )
