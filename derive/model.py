"""Assemble the named CasADi functions of the model from the SymPy derivation.

SymPy supplies the pieces it is good at (IK closed forms, Gamma and its
gradients, M, bias, gamma, energies); here they become CasADi SX graphs and are
composed: the task-space functions substitute the closed-form IK for theta1,
and every linear solve (lam, q_ddot, p_ddot, Newton steps) is a numeric
``casadi.solve`` inside the generated code, never a symbolic inverse.

Every function takes ``params`` (the `PARAM_NAMES` vector) as its last input,
so a parameter change needs no regeneration. Matrices are CasADi column-major:
output ``theta`` of ``ik`` has one column per limb, which is a C-ordered
(limb, angle) array for NumPy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import sympy as sp

from ..runtime.model.params import PARAM_NAMES
from ..runtime.model.point_maps import batched
from . import dynamics, kinematics, symbols
from .to_casadi import SympyToCasadi

#: Newton iterations of the forward kinematics (quadratic convergence from the
#: three-sphere seed reaches machine precision in 4-6 on the presets).
FK_NEWTON_STEPS = 12

#: Points per call of the batched ``<name>_map`` functions.
BATCH_SIZE = 256


@dataclass(frozen=True)
class Derivation:
    """The SymPy expressions every generated function is built from."""

    ik: list[kinematics.LimbInverseKinematics]
    gamma: sp.Matrix  # Gamma(w), (3, 1); w = eom.intermediates(p, theta1)
    eom: dynamics.ConstrainedLagrangian
    energy: sp.Expr  # T + V in (q, q_dot)
    friction: sp.Matrix  # tau_f(theta1_dot), (3, 1): the joints' friction torques
    sphere_centres: list[sp.Matrix]  # zero-offset FK seed spheres


@cache
def derive() -> Derivation:
    """Run the SymPy derivation once and check its structural assumptions."""
    kinematics.check_inverse_kinematics()
    eom = dynamics.equations_of_motion()
    gamma_theta = eom.constraint_jacobian[:, 3:]
    if any(gamma_theta[i, j] != 0 for i in range(3) for j in range(3) if i != j):
        raise AssertionError("dGamma/dtheta1 is not diagonal: limb i must depend on theta1_i only")
    return Derivation(
        ik=kinematics.inverse_kinematics(),
        gamma=kinematics.constraints_of_w(),
        eom=eom,
        energy=dynamics.kinetic_energy() + dynamics.potential_energy(),
        friction=dynamics.joint_friction(),
        sphere_centres=kinematics.three_sphere_points(),
    )


def _bind(sympy_vector: sp.Matrix, sx_vector: ca.SX) -> dict[sp.Symbol, ca.SX]:
    return {sym: sx_vector[i] for i, sym in enumerate(sympy_vector)}


def _translator(d: Derivation, bindings: dict[sp.Basic, ca.SX]) -> SympyToCasadi:
    """A translator for expressions in q (or p, theta1), with w bound to w(q) once."""
    translate = SympyToCasadi(bindings)
    for symbol, value in d.eom.intermediates.items():
        translate.bind(symbol, translate(value))
    return translate


class _Terms:
    """SX values of the derivation at given q, q_dot and params.

    ``known`` binds SymPy subexpressions to SX values that the caller already
    has: the task-space functions pass sin/cos theta1_i straight from the IK's
    atan2 arguments (no atan2, sin or cos of theta1 is evaluated at all) and,
    on the constraint manifold, w_x_i^2 + w_z_i^2 = L_i^2 from the IK (so
    rho_i = sqrt(...) is L_i without a square root).
    """

    def __init__(
        self,
        d: Derivation,
        q: ca.SX,
        q_dot: ca.SX,
        params: ca.SX,
        known: dict[sp.Basic, ca.SX] | None = None,
    ) -> None:
        bindings = {
            **_bind(symbols.q, q), **_bind(symbols.q_dot, q_dot), **_bind(symbols.params, params)
        }  # fmt: skip
        translate = _translator(d, {**bindings, **(known or {})})
        self.mass_matrix = translate(d.eom.mass_matrix)
        # The joints' friction tau_f(theta1_dot) is a velocity term like the rest of the
        # bias: M q_ddot + bias + (0, tau_f) + Gamma_q^T lam = (f_ext, tau). Added to the
        # bias (not subtracted from tau) so that frictionless joints (tau_f = +0) leave
        # every operation, and the C compiler's contractions of them, as they were.
        friction = translate(d.friction)
        rigid = translate(d.eom.bias)
        self.bias = ca.vertcat(rigid[:3], rigid[3:] + friction)
        self.gamma_q = translate(d.eom.constraint_jacobian)
        self.gamma_bias = translate(d.eom.constraint_bias)
        self.energy = translate(d.energy)
        self.gamma = translate(d.gamma)


def _ik_sx(d: Derivation, p: ca.SX, params: ca.SX) -> tuple[ca.SX, ca.SX]:
    """theta (3 x 3, column per limb) and reach (2 x 3: cos theta3, cos theta2)."""
    translate = SympyToCasadi({**_bind(symbols.p, p), **_bind(symbols.params, params)})
    theta = ca.horzcat(
        *[ca.vertcat(translate(l.theta1), translate(l.theta2), translate(l.theta3)) for l in d.ik]
    )
    reach = ca.horzcat(
        *[ca.vertcat(translate(l.cos_theta3), translate(l.cos_theta2)) for l in d.ik]
    )
    return theta, reach


def _diagonal_solve(diagonal_matrix: ca.SX, rhs: ca.SX) -> ca.SX:
    """Solve D x = rhs for the structurally diagonal dGamma/dtheta1 (row scaling)."""
    return ca.vertcat(*[rhs[i, :] / diagonal_matrix[i, i] for i in range(diagonal_matrix.shape[0])])


class _TaskSpace:
    """The model at a platform state (p, p_dot), theta1 from the closed-form IK.

    q_dot = S p_dot with S = [I; J], and q_ddot = S p_ddot + (0, c_theta), where
    c_theta = -Gamma_theta^-1 gamma is the velocity-product part of theta1_ddot.
    """

    def __init__(self, d: Derivation, p: ca.SX, p_dot: ca.SX, params: ca.SX) -> None:
        translate = SympyToCasadi({**_bind(symbols.p, p), **_bind(symbols.params, params)})
        known: dict[sp.Basic, ca.SX] = {}
        angles = []
        for limb, (angle, w) in enumerate(zip(symbols.theta1, symbols.w, strict=True)):
            ik = d.ik[limb]
            # theta1 = atan2(y, x): sin and cos follow from y, x and one sqrt.
            y, x = (translate(arg) for arg in ik.theta1.args)
            radius = ca.sqrt(x**2 + y**2)
            known[sp.sin(angle)], known[sp.cos(angle)] = y / radius, x / radius
            angles.append(ca.atan2(y, x))
            # On the manifold |(w_x, w_z)| = L = d + e + b sin(theta3).
            b_i, d_i, e_i = (getattr(symbols.P, f"{key}_{limb + 1}") for key in "bde")
            L = translate(d_i + e_i + b_i * sp.sin(ik.theta3))
            known[w[0] ** 2 + w[2] ** 2] = L**2
        self.theta1 = ca.vertcat(*angles)
        q = ca.vertcat(p, self.theta1)
        # Gamma_q depends on q only: evaluate it once to get J, then theta1_dot.
        gamma_q = _Terms(d, q, ca.SX.zeros(6), params, known).gamma_q
        self.jacobian = -_diagonal_solve(gamma_q[:, 3:], gamma_q[:, :3])
        self.theta1_dot = self.jacobian @ p_dot
        self.terms = _Terms(d, q, ca.vertcat(p_dot, self.theta1_dot), params, known)
        self.c_theta = -_diagonal_solve(self.terms.gamma_q[:, 3:], self.terms.gamma_bias)
        self.selection = ca.vertcat(ca.SX.eye(3), self.jacobian)


def _function(name: str, inputs: dict[str, ca.SX], outputs: dict[str, ca.SX]) -> ca.Function:
    # The pieces were translated separately (IK, J, the Lagrangian terms), so
    # equal subexpressions exist as distinct nodes: casadi.cse merges them
    # (about a third fewer instructions in the dynamics).
    return ca.Function(
        name, list(inputs.values()), ca.cse(list(outputs.values())), list(inputs), list(outputs)
    )


def build_functions(d: Derivation | None = None) -> list[ca.Function]:
    """The single-point model functions, in a fixed order."""
    d = d or derive()
    sym = ca.SX.sym
    params = sym("params", len(PARAM_NAMES))
    p, p_dot, p_ddot = sym("p", 3), sym("p_dot", 3), sym("p_ddot", 3)
    theta1, tau, f_ext = sym("theta1", 3), sym("tau", 3), sym("f_ext", 3)
    q, q_dot = sym("q", 6), sym("q_dot", 6)
    functions = []

    theta, reach = _ik_sx(d, p, params)
    functions.append(_function("ik", {"p": p, "params": params}, {"theta": theta, "reach": reach}))

    functions.append(_forward_kinematics(d, theta1, params))

    task = _TaskSpace(d, p, p_dot, params)
    functions.append(_function("jacobian", {"p": p, "params": params}, {"J": task.jacobian}))

    at_q = _Terms(d, ca.vertcat(p, theta1), ca.SX.zeros(6), params)
    functions.append(
        _function("constraint", {"p": p, "theta1": theta1, "params": params}, {"Gamma": at_q.gamma})
    )

    # Inverse dynamics: theta1_ddot from the acceleration-level constraint, then
    # the platform rows give lam (3x3 solve) and the actuator rows give tau (which
    # overcomes the joints' friction too: it is in the bias).
    t = task.terms
    q_ddot = task.selection @ p_ddot + ca.vertcat(ca.SX.zeros(3), task.c_theta)
    generalised = t.mass_matrix @ q_ddot + t.bias
    lam = ca.solve(t.gamma_q[:, :3].T, f_ext - generalised[:3])
    tau_out = generalised[3:] + t.gamma_q[:, 3:].T @ lam
    functions.append(
        _function(
            "inverse_dynamics",
            {"p": p, "p_dot": p_dot, "p_ddot": p_ddot, "f_ext": f_ext, "params": params},
            {"tau": tau_out, "lam": lam},
        )
    )

    # Task-space forward dynamics: project onto q_dot = S p_dot (lam drops out
    # because Gamma_q S = 0), solve for p_ddot, then recover lam.
    velocity_part = ca.vertcat(ca.SX.zeros(3), task.c_theta)
    forces = ca.vertcat(f_ext, tau)
    S = task.selection
    p_ddot_out = ca.solve(
        S.T @ t.mass_matrix @ S, S.T @ (forces - t.bias - t.mass_matrix @ velocity_part)
    )
    q_ddot_task = S @ p_ddot_out + velocity_part
    lam_task = ca.solve(t.gamma_q[:, :3].T, f_ext - (t.mass_matrix @ q_ddot_task + t.bias)[:3])
    functions.append(
        _function(
            "forward_dynamics",
            {"p": p, "p_dot": p_dot, "tau": tau, "f_ext": f_ext, "params": params},
            {"p_ddot": p_ddot_out, "lam": lam_task},
        )
    )

    # Constrained forward dynamics in all six coordinates (KKT system).
    c = _Terms(d, q, q_dot, params)
    kkt = ca.blockcat([[c.mass_matrix, c.gamma_q.T], [c.gamma_q, ca.SX.zeros(3, 3)]])
    solution = ca.solve(kkt, ca.vertcat(ca.vertcat(f_ext, tau) - c.bias, -c.gamma_bias))
    functions.append(
        _function(
            "forward_dynamics_constrained",
            {"q": q, "q_dot": q_dot, "tau": tau, "f_ext": f_ext, "params": params},
            {"q_ddot": solution[:6], "lam": solution[6:]},
        )
    )

    functions.append(
        _function("energy", {"p": p, "p_dot": p_dot, "params": params}, {"E": t.energy})
    )
    return functions


def _forward_kinematics(d: Derivation, theta1: ca.SX, params: ca.SX) -> ca.Function:
    """Newton on Gamma(p, theta1) = 0 for p, seeded by the three-sphere closed form.

    The seed intersects the spheres |p - Q_i| = R_i = b_i + d_i + e_i (exact for d = e = 0):
    the point of the centres' plane with the right powers (the circumcentre where the radii
    are equal), lifted to sphere 1, on the +z side of the plane (where the working mode
    puts the platform). Outputs p and max_i |Gamma_i| after the
    last step, so the caller can tell convergence from failure.
    """
    translate = SympyToCasadi({**_bind(symbols.theta1, theta1), **_bind(symbols.params, params)})
    Q1, Q2, Q3 = (translate(centre) for centre in d.sphere_centres)
    P = dict(zip(PARAM_NAMES, ca.vertsplit(params), strict=True))
    R1, R2, R3 = (P[f"b_{i}"] + P[f"d_{i}"] + P[f"e_{i}"] for i in (1, 2, 3))
    u, v = Q2 - Q1, Q3 - Q1
    n = ca.cross(u, v)
    n_sq = ca.sumsqr(n)
    # 2 u . (c - Q1) = |u|^2 + R1^2 - R2^2 and the same for v: R1^2 - R2^2 is 0 exactly
    # where the radii agree, and c the circumcentre of the equal-radii formula to the bit
    k_u, k_v = ca.sumsqr(u) + (R1**2 - R2**2), ca.sumsqr(v) + (R1**2 - R3**2)
    centre = Q1 + (k_u * ca.cross(v, n) + k_v * ca.cross(n, u)) / (2 * n_sq)
    height = ca.sqrt(ca.fmax(R1**2 - ca.sumsqr(centre - Q1), 0) / n_sq)
    side = ca.if_else(n[2] >= 0, 1, -1)
    p = centre + side * height * n

    p_sym = ca.SX.sym("p", 3)
    at_p = _translator(
        d,
        {
            **_bind(symbols.p, p_sym),
            **_bind(symbols.theta1, theta1),
            **_bind(symbols.params, params),
        },
    )
    residual_and_jacobian = ca.Function(
        "newton_terms",
        [p_sym, theta1, params],
        [at_p(d.gamma), at_p(d.eom.constraint_jacobian[:, :3])],
    )
    for _ in range(FK_NEWTON_STEPS):
        g, g_p = residual_and_jacobian(p, theta1, params)
        p = p - ca.solve(g_p, g)
    g, _ = residual_and_jacobian(p, theta1, params)
    return _function(
        "fk", {"theta1": theta1, "params": params}, {"p": p, "residual": ca.mmax(ca.fabs(g))}
    )


@cache
def all_functions() -> tuple[ca.Function, ...]:
    """Single-point functions followed by their batched versions."""
    singles = build_functions()
    return (*singles, *(batched(f, BATCH_SIZE) for f in singles))
