"""Limb geometry, position equations, inverse kinematics and the torus constraint.

Sketch (CONVENTIONS.md sections 1-3). In limb frame i (base frame turned by phi_i
about z; x_i along OA_i, y_i along the actuator axis at A_i) the point C_i
relative to A_i is

    c_i = Rz(phi_i)^T p + (h - r, f - s, 0).

Angles: theta1 from x_i to A_iB_i, positive toward +z; theta3 in (0, pi) from
y_i to B_iC_i; theta2 from the extension of A_iB_i to the parallelogram's
in-plane line, knee out: theta2 in (0, pi). With L = d + e + b sin(theta3):

    c = (a cos t1 + L cos(t1 + t2),  b cos t3,  a sin t1 + L sin(t1 + t2)).

The inverse kinematics is solved from these equations here, with SymPy, and
checked (symbolically where SymPy can, numerically everywhere). The holonomic
constraint with offsets is the torus Gamma_i = (rho_i - (d + e))^2 + w_y^2 - b^2,
w_i = c_i - a (cos t1, 0, sin t1) = B_iC_i, rho_i = sqrt(w_x^2 + w_z^2). Every length is
limb i's own (a_i, b_i, ...): one limb's equations are written in `symbols.G` and
turned into limb i's by `symbols.limb_geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import sympy as sp

from .symbols import G, P, limb_directions, limb_geometry, p, theta1
from .symbols import w as w_symbols

# Limb-frame unknowns of the single-limb problem.
_t1, _t2, _t3 = sp.symbols("t1 t2 t3", real=True)
_cx, _cy, _cz = sp.symbols("c_x c_y c_z", real=True)


def rotation_z(c: sp.Expr, s: sp.Expr) -> sp.Matrix:
    """Rz(phi) from c = cos phi, s = sin phi: base frame -> limb frame is its transpose."""
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _of_limb(limb: int, key: str) -> sp.Symbol:
    """Limb ``limb``'s (0, 1 or 2) length ``key``: the parameter ``<key>_<limb + 1>``."""
    return getattr(P, f"{key}_{limb + 1}")


def limb_point(limb: int, base_p: sp.Matrix = p) -> sp.Matrix:
    """c_i: C_i relative to A_i in limb frame ``limb`` (0, 1 or 2), shape (3, 1), m."""
    h, r, f, s = (_of_limb(limb, key) for key in "hrfs")
    return rotation_z(*limb_directions[limb]).T * base_p + sp.Matrix([h - r, f - s, 0])


def position_equations(t1: sp.Expr, t2: sp.Expr, t3: sp.Expr) -> sp.Matrix:
    """c (limb frame, m) as a function of the three joint angles of one limb (`G`'s)."""
    L = G.d + G.e + G.b * sp.sin(t3)
    return sp.Matrix(
        [
            G.a * sp.cos(t1) + L * sp.cos(t1 + t2),
            G.b * sp.cos(t3),
            G.a * sp.sin(t1) + L * sp.sin(t1 + t2),
        ]
    )


@dataclass(frozen=True)
class LimbInverseKinematics:
    """Closed-form IK of one limb in terms of c = (c_x, c_y, c_z).

    ``cos_theta3`` and ``cos_theta2`` are the arguments of the two acos: the
    pose is reachable by the limb when both lie in [-1, 1].
    """

    theta1: sp.Expr
    theta2: sp.Expr
    theta3: sp.Expr
    cos_theta3: sp.Expr
    cos_theta2: sp.Expr

    def at(self, c: sp.Matrix, limb: int) -> LimbInverseKinematics:
        """The same closed forms for limb ``limb`` (its lengths), c replaced by an
        expression (e.g. of p)."""
        sub = {_cx: c[0], _cy: c[1], _cz: c[2], **limb_geometry(limb)}
        return LimbInverseKinematics(*(getattr(self, k).xreplace(sub) for k in _IK_FIELDS))


_IK_FIELDS = ("theta1", "theta2", "theta3", "cos_theta3", "cos_theta2")


@cache
def limb_inverse_kinematics() -> LimbInverseKinematics:
    """Solve one limb's position equations (in `G`) for (theta1, theta2, theta3), knee out.

    1. c_y = b cos t3 gives t3; of SymPy's solutions keep the one in (0, pi).
    2. c_x^2 + c_z^2 is (after trigsimp) linear in cos t2: solve for it
       (the law of cosines; the paper's eq. 4 lost its squares).
    3. (c_x, c_z) is the vector (a + L cos t2, L sin t2) turned by t1: solve
       the linear system for (cos t1, sin t1) and take atan2 (the paper's
       +-acos is ambiguous).
    """
    eqs = position_equations(_t1, _t2, _t3)
    L = sp.Symbol("L", positive=True)
    eqs_L = eqs.subs(G.d + G.e + G.b * sp.sin(_t3), L)

    theta3_candidates = sp.solve(sp.Eq(_cy, eqs[1]), _t3)
    theta3 = _the_solution_in_open_interval(theta3_candidates, _cy / G.b, 0.0, np.pi)

    radius_sq = sp.trigsimp(sp.expand(eqs_L[0] ** 2 + eqs_L[2] ** 2))
    k = sp.Symbol("k", real=True)
    (cos_theta2_of_L,) = sp.solve(sp.Eq(_cx**2 + _cz**2, radius_sq.subs(sp.cos(_t2), k)), k)
    if radius_sq.subs(sp.cos(_t2), k).has(_t2):
        raise AssertionError("c_x^2 + c_z^2 is not a function of cos(theta2) alone")

    C, S = sp.symbols("C S", real=True)
    u, v = G.a + L * sp.cos(_t2), L * sp.sin(_t2)
    rotated = sp.Matrix([C * u - S * v, S * u + C * v])
    expanded = sp.Matrix([sp.expand_trig(eqs_L[0]), sp.expand_trig(eqs_L[2])])
    if sp.simplify(expanded - rotated.subs({C: sp.cos(_t1), S: sp.sin(_t1)})) != sp.zeros(2, 1):
        raise AssertionError("(c_x, c_z) is not (a + L cos t2, L sin t2) turned by t1")
    turn = sp.solve([_cx - rotated[0], _cz - rotated[1]], [C, S], dict=True)[0]
    # cos t1 and sin t1 share the positive denominator u^2 + v^2: drop it.
    denominator = sp.factor(u**2 + v**2)
    theta1_of_t2 = sp.atan2(sp.cancel(turn[S] * denominator), sp.cancel(turn[C] * denominator))

    L_of_c = G.d + G.e + G.b * sp.sin(theta3)
    cos_theta2 = cos_theta2_of_L.subs(L, L_of_c)
    theta2 = sp.acos(cos_theta2)  # knee out: the principal value, in (0, pi)
    theta1_expr = theta1_of_t2.subs(
        {sp.cos(_t2): cos_theta2, sp.sin(_t2): sp.sqrt(1 - cos_theta2**2)}
    ).subs(L, L_of_c)
    return LimbInverseKinematics(theta1_expr, theta2, theta3, _cy / G.b, cos_theta2)


def _the_solution_in_open_interval(
    candidates: list[sp.Expr], cos_value: sp.Expr, low: float, high: float
) -> sp.Expr:
    """Pick the branch of SymPy's solutions that lies in (low, high) for all |cos| < 1."""
    ratio = sp.Symbol("ratio")
    chosen = []
    for candidate in candidates:
        as_ratio = candidate.subs(cos_value, ratio) if candidate.has(cos_value) else candidate
        values = [float(as_ratio.subs(ratio, x)) for x in (-0.9, -0.3, 0.0, 0.4, 0.95)]
        if all(low < value < high for value in values):
            chosen.append(candidate)
    if len(chosen) != 1:
        raise AssertionError(f"expected one solution in ({low}, {high}), got {chosen}")
    return chosen[0]


def inverse_kinematics() -> list[LimbInverseKinematics]:
    """The limb IK closed forms as functions of the platform position p and params."""
    limb_ik = limb_inverse_kinematics()
    return [limb_ik.at(limb_point(i), i) for i in range(3)]


def check_inverse_kinematics(seed: int = 0, samples: int = 200, tol: float = 1e-12) -> float:
    """Numerical round trip angles -> c -> IK -> angles over the working range.

    Uses the Maryland geometry with offsets and random angles (theta1 in
    (-pi/2, pi/2), theta2 and theta3 in (0.1, pi - 0.1)). Returns the largest
    angle error (rad); raises AssertionError above ``tol``.
    """
    limb_ik = limb_inverse_kinematics()
    geometry = {G.a: 0.2032, G.b: 0.254, G.d: 0.0159, G.e: 0.0159}
    forward = sp.lambdify((_t1, _t2, _t3), position_equations(_t1, _t2, _t3).subs(geometry))
    inverse = sp.lambdify(
        (_cx, _cy, _cz),
        [
            limb_ik.theta1.subs(geometry),
            limb_ik.theta2.subs(geometry),
            limb_ik.theta3.subs(geometry),
        ],
    )
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        angles = (
            rng.uniform(-np.pi / 2, np.pi / 2),
            rng.uniform(0.1, np.pi - 0.1),
            rng.uniform(0.1, np.pi - 0.1),
        )
        c = np.asarray(forward(*angles), dtype=float).ravel()
        recovered = np.asarray(inverse(*c), dtype=float)
        worst = max(worst, float(np.max(np.abs(recovered - np.asarray(angles)))))
    if worst > tol:
        raise AssertionError(f"IK round trip error {worst:.3e} rad exceeds {tol:.1e}")
    return worst


def input_link_vector(theta: sp.Expr, limb: int) -> sp.Matrix:
    """A_iB_i in limb frame i: a_i (cos theta1, 0, sin theta1), m."""
    a = _of_limb(limb, "a")
    return sp.Matrix([a * sp.cos(theta), 0, a * sp.sin(theta)])


def limb_vector(limb: int) -> sp.Matrix:
    """w_i = B_iC_i in limb frame i as a function of p and theta1_i, shape (3, 1), m."""
    return limb_point(limb) - input_link_vector(theta1[limb], limb)


def torus(w: sp.Matrix, limb: int) -> sp.Expr:
    """Gamma_i(w) = (rho - (d_i + e_i))^2 + w_y^2 - b_i^2, rho = sqrt(w_x^2 + w_z^2), m^2."""
    b, d, e = (_of_limb(limb, key) for key in "bde")
    rho = sp.sqrt(w[0] ** 2 + w[2] ** 2)
    return (rho - (d + e)) ** 2 + w[1] ** 2 - b**2


def constraint_intermediates() -> dict[sp.Symbol, sp.Expr]:
    """The intermediate symbols w_i (`symbols.w`) and their values w_i(p, theta1_i)."""
    return {
        symbol: value
        for limb in range(3)
        for symbol, value in zip(w_symbols[limb], limb_vector(limb), strict=True)
    }


def constraints_of_w() -> sp.Matrix:
    """The three torus constraints in terms of the w symbols, shape (3, 1), m^2."""
    return sp.Matrix([torus(w_symbols[limb], limb) for limb in range(3)])


def constraints() -> sp.Matrix:
    """The three torus constraints Gamma_i(p, theta1_i), shape (3, 1), m^2.

    The paper's |B_iC_i|^2 - b^2 holds only for d = e = 0 (erratum 4).
    """
    return constraints_of_w().xreplace(constraint_intermediates())


def three_sphere_points() -> list[sp.Matrix]:
    """Centres Q_i (base frame) of the zero-offset FK spheres |p - Q_i| = b_i + d_i + e_i.

    Q_i = A_i + Rz(phi_i) (a_i cos theta1_i, 0, a_i sin theta1_i) - Rz(phi_i) (h_i, f_i, 0):
    the sphere of platform centres that put C_i at b_i + d_i + e_i from B_i, the
    distance at theta3 = pi/2. Exact for d = e = 0 with |B_iC_i| = b; a seed
    for Newton otherwise.
    """
    centres = []
    for i in range(3):
        turn = rotation_z(*limb_directions[i])
        r, s, h, f = (_of_limb(i, key) for key in "rshf")
        a_point = turn * sp.Matrix([r, s, 0])
        centres.append(
            a_point + turn * input_link_vector(theta1[i], i) - turn * sp.Matrix([h, f, 0])
        )
    return centres
