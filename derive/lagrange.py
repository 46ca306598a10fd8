"""Lagrange's equations with multipliers for holonomic constraints (generic).

For coordinates q, velocities q_dot (plain symbols, not functions of time),
a Lagrangian L(q, q_dot) and constraints Gamma = 0:

    d/dt dL/dq_dot - dL/dq + Gamma_q^T lam = Q

is written M(q) q_ddot + bias(q, q_dot) + Gamma_q^T lam = Q with

    M    = d^2 L / dq_dot^2
    bias = (d^2 L / dq_dot dq) q_dot - dL/dq,

and the constraint at acceleration level Gamma_q q_ddot + gamma = 0, gamma the
part of d^2 Gamma / dt^2 without q_ddot.

Constraints may be written through intermediate variables w(q) (Gamma(w)):
SymPy then differentiates Gamma in w and w in q separately and the chain rule
joins them,

    Gamma_q = Gamma_w w_q,   gamma = w_dot^T Gamma_ww w_dot + Gamma_w w_ddot,
    w_dot = w_q q_dot,       w_ddot = d(w_q q_dot)/dq q_dot,

which keeps the expressions (and the generated code) several times smaller
than differentiating Gamma(w(q)) as one expression. The numeric code binds
each w symbol to its value w(q) once. SymPy does the differentiation only;
the linear solves for q_ddot and lam are left to the numeric code (CasADi).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp


@dataclass(frozen=True)
class ConstrainedLagrangian:
    """The pieces of M q_ddot + bias + Gamma_q^T lam = Q, Gamma_q q_ddot + gamma = 0.

    Shapes: ``mass_matrix`` (n, n), ``bias`` (n, 1), ``constraint_jacobian``
    (m, n), ``constraint_bias`` (m, 1) for n coordinates and m constraints.
    ``intermediates`` maps each intermediate symbol w_k to its expression in
    q: the other fields may contain w_k and are evaluated with w = w(q).
    """

    mass_matrix: sp.Matrix
    bias: sp.Matrix
    constraint_jacobian: sp.Matrix
    constraint_bias: sp.Matrix
    intermediates: dict[sp.Symbol, sp.Expr] = field(default_factory=dict)


def constrained_lagrangian(
    lagrangian: sp.Expr,
    q: sp.Matrix,
    q_dot: sp.Matrix,
    constraints: sp.Matrix,
    intermediates: dict[sp.Symbol, sp.Expr] | None = None,
) -> ConstrainedLagrangian:
    """Differentiate a Lagrangian and its constraints into `ConstrainedLagrangian` form.

    Parameters
    ----------
    lagrangian : sympy expression
        L = T - V in terms of ``q`` and ``q_dot``.
    q, q_dot : sympy Matrix, shape (n, 1)
        Coordinates and their velocities, as symbols.
    constraints : sympy Matrix, shape (m, 1)
        Holonomic constraints Gamma = 0, in terms of ``q`` or, when
        ``intermediates`` is given, of the intermediate symbols only.
    intermediates : dict of sympy.Symbol to expression, optional
        w_k -> w_k(q), in a fixed (insertion) order.
    """
    dL_dq_dot = sp.Matrix([sp.diff(lagrangian, v) for v in q_dot])
    mass_matrix = dL_dq_dot.jacobian(q_dot)
    bias = dL_dq_dot.jacobian(q) * q_dot - sp.Matrix([sp.diff(lagrangian, x) for x in q])
    if not intermediates:
        constraint_jacobian = constraints.jacobian(q)
        constraint_bias = (constraint_jacobian * q_dot).jacobian(q) * q_dot
        return ConstrainedLagrangian(mass_matrix, bias, constraint_jacobian, constraint_bias)

    w = sp.Matrix(list(intermediates))
    w_of_q = sp.Matrix(list(intermediates.values()))
    if any(constraints.has(x) for x in q):
        raise ValueError("with intermediates, the constraints must depend on q only through w")
    w_q = w_of_q.jacobian(q)
    w_dot = w_q * q_dot
    w_ddot = w_dot.jacobian(q) * q_dot
    gamma_w = constraints.jacobian(w)
    constraint_jacobian = gamma_w * w_q
    rows = []
    for i in range(constraints.shape[0]):
        hessian = sp.hessian(constraints[i], w)
        rows.append((w_dot.T * hessian * w_dot)[0] + (gamma_w[i, :] * w_ddot)[0])
    return ConstrainedLagrangian(
        mass_matrix, bias, constraint_jacobian, sp.Matrix(rows), dict(intermediates)
    )
