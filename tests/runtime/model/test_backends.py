"""Compiled C, CasADi's VM and SymPy lambdify agree at seeded points.

The SymPy side lambdifies the derivation's own pieces (IK, Gamma, M, bias,
Gamma_q, gamma, energy) and does every composition and linear solve in NumPy,
so it checks the CasADi translation, composition and code generation.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from helpers import random_states
from maryland import Params, Robot
from maryland.derive import model, symbols

TOL = 1e-12  # relative to each quantity's scale (values are O(1) in SI here)


@pytest.fixture(scope="module")
def lambdified():
    d = model.derive()
    in_q = d.eom.intermediates  # w symbols -> w(q): lambdify the plain q expressions

    def plain(expr):
        return expr.xreplace(in_q)

    args_p = (list(symbols.p), list(symbols.params))
    args_q = (list(symbols.q), list(symbols.q_dot), list(symbols.params))
    return {
        "ik": sp.lambdify(args_p, [[limb.theta1, limb.theta2, limb.theta3] for limb in d.ik]),
        "gamma": sp.lambdify(
            (list(symbols.p), list(symbols.theta1), list(symbols.params)), plain(d.gamma)
        ),
        "M": sp.lambdify(args_q, d.eom.mass_matrix),
        "bias": sp.lambdify(args_q, d.eom.bias),
        "Gq": sp.lambdify(args_q, plain(d.eom.constraint_jacobian)),
        "gamma_bias": sp.lambdify(args_q, plain(d.eom.constraint_bias)),
        "energy": sp.lambdify(args_q, d.energy),
    }


def _sympy_model(f, p, p_dot, tau, f_ext, params):
    """IK, J, fd (task space via KKT), id and energy from the lambdified pieces."""
    theta = np.array(f["ik"](p, params), dtype=float)
    q = np.concatenate([p, theta[:, 0]])
    Gq = np.array(f["Gq"](q, np.zeros(6), params), dtype=float)
    J = -np.linalg.solve(Gq[:, 3:], Gq[:, :3])
    q_dot = np.concatenate([p_dot, J @ p_dot])
    M = np.array(f["M"](q, q_dot, params), dtype=float)
    bias = np.array(f["bias"](q, q_dot, params), dtype=float).ravel()
    gamma_bias = np.array(f["gamma_bias"](q, q_dot, params), dtype=float).ravel()
    kkt = np.block([[M, Gq.T], [Gq, np.zeros((3, 3))]])
    solution = np.linalg.solve(
        kkt, np.concatenate([np.concatenate([f_ext, tau]) - bias, -gamma_bias])
    )
    energy = float(f["energy"](q, q_dot, params))
    return {"theta": theta, "J": J, "p_ddot": solution[:3], "lam": solution[6:], "E": energy}


def _close(a, b, scale=1.0):
    assert np.max(np.abs(np.asarray(a) - np.asarray(b))) <= TOL * max(scale, np.max(np.abs(b)))


@pytest.mark.parametrize("preset", ["maryland", "maryland-zero-offset"])
def test_compiled_vm_and_sympy_agree(lambdified, preset):
    params = Params.preset(preset)
    compiled, vm = Robot(params, backend="compiled"), Robot(params, backend="casadi-vm")
    assert (compiled.backend, vm.backend) == ("compiled", "casadi-vm")
    s = random_states(seed=21, count=25)
    vector = params.vector()
    for i in range(25):
        p, p_dot, tau, f_ext = s["p"][i], s["p_dot"][i], s["tau"][i], s["f_ext"][i]
        ref = _sympy_model(lambdified, p, p_dot, tau, f_ext, vector)
        for robot in (compiled, vm):
            _close(robot.ik(p), ref["theta"])
            _close(robot.jacobian(p), ref["J"])
            p_ddot, lam = robot.forward_dynamics_multipliers(p, p_dot, tau, f_ext)
            _close(p_ddot, ref["p_ddot"])
            _close(lam, ref["lam"])
            _close(robot.energy(p, p_dot), ref["E"])
            tau_back, _ = robot.inverse_dynamics(p, p_dot, ref["p_ddot"], f_ext)
            _close(tau_back, tau, scale=1.0)
            gamma_ref = np.array(
                lambdified["gamma"](p, ref["theta"][:, 0], vector), dtype=float
            ).ravel()
            _close(robot.constraint(p, ref["theta"][:, 0]), gamma_ref)


def test_batched_equals_single_point_calls(maryland):
    """N = 300 spans two chunks of the generated map (256) with padding."""
    s = random_states(seed=22, count=300)
    batch_tau, batch_lam = maryland.inverse_dynamics(s["p"], s["p_dot"], s["p_ddot"], s["f_ext"])
    batch_theta = maryland.ik(s["p"])
    batch_J = maryland.jacobian(s["p"])
    batch_E = maryland.energy(s["p"], s["p_dot"])
    batch_fd = maryland.forward_dynamics(s["p"], s["p_dot"], s["tau"])
    for i in (0, 1, 255, 256, 299):
        tau, lam = maryland.inverse_dynamics(
            s["p"][i], s["p_dot"][i], s["p_ddot"][i], s["f_ext"][i]
        )
        assert np.array_equal(batch_tau[i], tau) and np.array_equal(batch_lam[i], lam)
        assert np.array_equal(batch_theta[i], maryland.ik(s["p"][i]))
        assert np.array_equal(batch_J[i], maryland.jacobian(s["p"][i]))
        assert batch_E[i] == maryland.energy(s["p"][i], s["p_dot"][i])
        assert np.array_equal(
            batch_fd[i], maryland.forward_dynamics(s["p"][i], s["p_dot"][i], s["tau"][i])
        )
    assert (
        batch_theta.shape == (300, 3, 3)
        and batch_J.shape == (300, 3, 3)
        and batch_E.shape == (300,)
    )
    one = maryland.ik(s["p"][:1])
    assert one.shape == (1, 3, 3)


def test_lists_and_arrays_give_the_same_answer(maryland):
    p, p_dot, tau = [0.01, 0.02, 0.3], [0.1, 0.0, -0.1], [0.5, 0.6, 0.7]
    as_arrays = maryland.forward_dynamics(np.array(p), np.array(p_dot), np.array(tau))
    assert np.array_equal(maryland.forward_dynamics(p, p_dot, tau), as_arrays)
    with_force = maryland.forward_dynamics(
        np.array(p), np.array(p_dot), np.array(tau), np.array([0, 0, -1.0])
    )
    assert not np.array_equal(with_force, as_arrays)
    # The hot path resets the external force it cached.
    assert np.array_equal(
        maryland.forward_dynamics(np.array(p), np.array(p_dot), np.array(tau)), as_arrays
    )
