"""The multiplier machinery on a problem with a known answer: the pendulum.

A point mass on a massless rod written in Cartesian coordinates with the
constraint x^2 + y^2 - L^2 = 0 must linearise, about hanging at rest, to
theta_ddot = -(g/L) theta: A = [[0, 1], [-g/L, 0]] in (theta, theta_dot)
(cf. SymPy's test_linearize_pendulum_lagrange_nonminimal).
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from maryland import Params
from maryland.derive import dynamics, kinematics, symbols
from maryland.derive.lagrange import constrained_lagrangian


def test_pendulum_with_a_multiplier_linearises_to_the_analytic_answer():
    m, g, L = sp.symbols("m g L", positive=True)
    x, y, vx, vy = sp.symbols("x y v_x v_y", real=True)
    q, q_dot = sp.Matrix([x, y]), sp.Matrix([vx, vy])
    lagrangian = m * (vx**2 + vy**2) / 2 - m * g * y
    eom = constrained_lagrangian(lagrangian, q, q_dot, sp.Matrix([x**2 + y**2 - L**2]))

    assert eom.mass_matrix == sp.diag(m, m)
    assert eom.constraint_jacobian == sp.Matrix([[2 * x, 2 * y]])
    assert sp.simplify(eom.constraint_bias[0] - 2 * (vx**2 + vy**2)) == 0

    # Forward dynamics from the KKT system, then into the minimal coordinate.
    kkt = sp.BlockMatrix(
        [[eom.mass_matrix, eom.constraint_jacobian.T], [eom.constraint_jacobian, sp.zeros(1, 1)]]
    ).as_explicit()
    solution = kkt.LUsolve(sp.Matrix([*(-eom.bias), -eom.constraint_bias[0]]))
    theta, omega = sp.symbols("theta omega", real=True)
    on_circle = {x: L * sp.sin(theta), y: -L * sp.cos(theta)}
    on_circle |= {vx: L * omega * sp.cos(theta), vy: L * omega * sp.sin(theta)}
    x_ddot, y_ddot = (sp.simplify(solution[i].subs(on_circle)) for i in range(2))
    theta_ddot = sp.simplify((x_ddot * sp.cos(theta) + y_ddot * sp.sin(theta)) / L)

    state = sp.Matrix([theta, omega])
    A = sp.Matrix([omega, theta_ddot]).jacobian(state).subs({theta: 0, omega: 0})
    assert sp.simplify(A - sp.Matrix([[0, 1], [-g / L, 0]])) == sp.zeros(2, 2)

    # The multiplier is the rod tension per 2L: lam = m g / (2 L) hanging at rest.
    lam_at_rest = sp.simplify(solution[2].subs(on_circle).subs({theta: 0, omega: 0}))
    assert sp.simplify(lam_at_rest - m * g / (2 * L)) == 0


def test_chain_rule_through_intermediates_equals_direct_differentiation():
    """The Maryland constraints through w_i = B_iC_i vs Gamma(q) differentiated whole."""
    eom = dynamics.equations_of_motion()
    direct = constrained_lagrangian(
        sp.Integer(0), symbols.q, symbols.q_dot, kinematics.constraints()
    )
    args = (list(symbols.q), list(symbols.q_dot), list(symbols.params))
    in_q = eom.intermediates
    via_w = sp.lambdify(
        args, [eom.constraint_jacobian.xreplace(in_q), eom.constraint_bias.xreplace(in_q)]
    )
    whole = sp.lambdify(args, [direct.constraint_jacobian, direct.constraint_bias])
    params = Params.preset("maryland").vector()
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = np.concatenate(
            [rng.uniform([-0.05, -0.05, 0.25], [0.05, 0.05, 0.35]), rng.uniform(0.3, 0.9, 3)]
        )
        q_dot = rng.normal(0.0, 0.5, 6)
        for ours, reference in zip(via_w(q, q_dot, params), whole(q, q_dot, params), strict=True):
            assert np.allclose(
                np.asarray(ours, float), np.asarray(reference, float), rtol=1e-12, atol=1e-13
            )
