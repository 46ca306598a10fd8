"""Lagrange's equations with multipliers for holonomic constraints (generic).

For coordinates q, velocities q_dot (plain symbols, not functions of time),
a Lagrangian L(q, q_dot) and constraints Gamma(q) = 0:

    d/dt dL/dq_dot - dL/dq + Gamma_q^T lam = Q

is written M(q) q_ddot + bias(q, q_dot) + Gamma_q^T lam = Q with

    M    = d^2 L / dq_dot^2
    bias = (d^2 L / dq_dot dq) q_dot - dL/dq,

and the constraint at acceleration level Gamma_q q_ddot + gamma = 0 with
gamma = d(Gamma_q q_dot)/dq q_dot. SymPy does the differentiation only; the
linear solves for q_ddot and lam are left to the numeric code (CasADi).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp


@dataclass(frozen=True)
class ConstrainedLagrangian:
    """The pieces of M q_ddot + bias + Gamma_q^T lam = Q, Gamma_q q_ddot + gamma = 0.

    Shapes: ``mass_matrix`` (n, n), ``bias`` (n, 1), ``constraint_jacobian``
    (m, n), ``constraint_bias`` (m, 1) for n coordinates and m constraints.
    """

    mass_matrix: sp.Matrix
    bias: sp.Matrix
    constraint_jacobian: sp.Matrix
    constraint_bias: sp.Matrix


def constrained_lagrangian(
    lagrangian: sp.Expr, q: sp.Matrix, q_dot: sp.Matrix, constraints: sp.Matrix
) -> ConstrainedLagrangian:
    """Differentiate a Lagrangian and its constraints into `ConstrainedLagrangian` form.

    Parameters
    ----------
    lagrangian : sympy expression
        L = T - V in terms of ``q`` and ``q_dot``.
    q, q_dot : sympy Matrix, shape (n, 1)
        Coordinates and their velocities, as symbols.
    constraints : sympy Matrix, shape (m, 1)
        Holonomic constraints Gamma(q) = 0.
    """
    dL_dq_dot = sp.Matrix([sp.diff(lagrangian, v) for v in q_dot])
    mass_matrix = dL_dq_dot.jacobian(q_dot)
    bias = dL_dq_dot.jacobian(q) * q_dot - sp.Matrix([sp.diff(lagrangian, x) for x in q])
    constraint_jacobian = constraints.jacobian(q)
    constraint_bias = (constraint_jacobian * q_dot).jacobian(q) * q_dot
    return ConstrainedLagrangian(mass_matrix, bias, constraint_jacobian, constraint_bias)
