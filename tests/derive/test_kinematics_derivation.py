"""The SymPy IK derivation against CONVENTIONS.md's equations, symbolically and numerically."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from maryland.derive import kinematics
from maryland.derive.symbols import G, P

T1, T2, T3 = sp.symbols("t1 t2 t3", real=True)
CX, CY, CZ = sp.symbols("c_x c_y c_z", real=True)
MARYLAND = {G.a: 0.2032, G.b: 0.254, G.d: 0.0159, G.e: 0.0159}


def test_theta3_is_acos_of_cy_over_b():
    ik = kinematics.limb_inverse_kinematics()
    assert sp.simplify(ik.theta3 - sp.acos(CY / G.b)) == 0


def test_cos_theta2_is_the_law_of_cosines_with_squares():
    ik = kinematics.limb_inverse_kinematics()
    L = G.d + G.e + G.b * sp.sqrt(1 - CY**2 / G.b**2)
    model_md = (CX**2 + CZ**2 - G.a**2 - L**2) / (2 * G.a * L)
    assert sp.simplify(ik.cos_theta2 - model_md) == 0


def test_theta1_equals_model_md_atan2_difference():
    ik = kinematics.limb_inverse_kinematics()
    L = G.d + G.e + G.b * sp.sqrt(1 - CY**2 / G.b**2)
    t2 = sp.acos(ik.cos_theta2)
    model_md = sp.atan2(CZ, CX) - sp.atan2(L * sp.sin(t2), G.a + L * sp.cos(t2))
    ours = sp.lambdify((CX, CY, CZ), ik.theta1.subs(MARYLAND))
    theirs = sp.lambdify((CX, CY, CZ), model_md.subs(MARYLAND))
    rng = np.random.default_rng(1)
    forward = sp.lambdify((T1, T2, T3), kinematics.position_equations(T1, T2, T3).subs(MARYLAND))
    for _ in range(100):
        c = np.ravel(forward(rng.uniform(-1.2, 1.2), rng.uniform(0.2, 2.9), rng.uniform(0.2, 2.9)))
        assert ours(*c) == pytest.approx(theirs(*c), abs=1e-12)


def test_round_trip_over_the_working_range():
    assert kinematics.check_inverse_kinematics(seed=7, samples=500) < 1e-12


def test_model_md_check_values_from_the_closed_form():
    """p = (0, 0, 0.35) m: theta1 = 35.258, theta2 = 90.233, theta3 = 90 deg on every limb."""
    lengths = {"a": 0.2032, "b": 0.254, "d": 0.0159, "e": 0.0159, "r": 0.127, "h": 0.127,
               "s": 0.0, "f": 0.0}  # fmt: skip
    values = {getattr(P, f"{key}_{i}"): v for key, v in lengths.items() for i in (1, 2, 3)}
    p = sp.Matrix([0, 0, sp.Rational(35, 100)])
    for limb, angle in enumerate((0, 120, 240)):
        c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        values |= {getattr(P, f"cos_phi_{limb + 1}"): c, getattr(P, f"sin_phi_{limb + 1}"): s}
    for limb_ik in kinematics.inverse_kinematics():
        angles = [float(e.subs({**values, **dict(zip(kinematics.p, p, strict=True))})) for e in (
            limb_ik.theta1, limb_ik.theta2, limb_ik.theta3)]  # fmt: skip
        assert np.degrees(angles) == pytest.approx([35.258, 90.233, 90.0], abs=5e-4)


def test_torus_constraint_vanishes_on_the_position_equations():
    w = kinematics.position_equations(T1, T2, T3) - G.a * sp.Matrix([sp.cos(T1), 0, sp.sin(T1)])
    rho = sp.sqrt(w[0] ** 2 + w[2] ** 2)
    gamma = (rho - (G.d + G.e)) ** 2 + w[1] ** 2 - G.b**2
    f = sp.lambdify((T1, T2, T3), gamma.subs(MARYLAND))
    rng = np.random.default_rng(2)
    for _ in range(100):
        assert abs(f(rng.uniform(-1.5, 1.5), rng.uniform(0.1, 3.0), rng.uniform(0.1, 3.0))) < 1e-15
