"""Dynamics against independent formulations, invariants and known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from helpers import random_states
from maryland import MissingDynamicsError, Params, Robot


def _virtual_work_torque(robot: Robot, p, p_dot, p_ddot, f_ext, step=1e-4):
    """tau = I_eq theta1_ddot + G_theta + J^-T (m_P (p_ddot - g_vec) - f_ext).

    No multipliers, and theta1_ddot from central differences of the compiled IK
    along p(t) = p + p_dot t + p_ddot t^2 / 2: independent of the generated
    J-dot terms and of the Lagrange/multiplier derivation.
    """
    P = robot.params
    m_P = P.m_p + 3 * P.m_b
    a = np.array(P.a)  # per limb
    I_eq = P.I_m + P.m_a * a**2 / 3 + P.m_b * a**2
    gravity = np.array(P.gravity)
    theta = [robot.ik(p + p_dot * t + p_ddot * t**2 / 2)[:, 0] for t in (-step, 0.0, step)]
    theta1_ddot = (theta[2] - 2 * theta[1] + theta[0]) / step**2
    g_theta = np.array(
        [
            -(P.m_a / 2 + P.m_b)
            * a_i
            * gravity
            @ np.array([-np.sin(t) * np.cos(f), -np.sin(t) * np.sin(f), np.cos(t)])
            for t, f, a_i in zip(theta[1], P.phi, a, strict=True)
        ]
    )
    J = robot.jacobian(p)
    return I_eq * theta1_ddot + g_theta + np.linalg.solve(J.T, m_P * (p_ddot - gravity) - f_ext)


@pytest.mark.parametrize("name", ["maryland", "built"])
def test_inverse_dynamics_equals_virtual_work(maryland, name):
    """The drawing's robot, and a built one (`helpers.built_params`: each limb's lengths
    and angle its own, so virtual work reads each limb's a_i: I_eq_i, its gravity torque)."""
    from helpers import built_params

    robot = maryland if name == "maryland" else Robot(built_params())
    states = random_states(seed=11, count=40)
    for i in range(40):
        s = {k: v[i] for k, v in states.items()}
        tau, _ = robot.inverse_dynamics(s["p"], s["p_dot"], s["p_ddot"], s["f_ext"])
        expected = _virtual_work_torque(robot, s["p"], s["p_dot"], s["p_ddot"], s["f_ext"])
        # Central second differences with h = 1e-4 s: truncation ~1e-8 relative.
        assert tau == pytest.approx(expected, rel=1e-5, abs=1e-6)


def test_a_built_robots_forward_dynamics_is_the_independent_model():
    """A built robot (`helpers.built_params`) against tests/helpers/independent_model.py's
    d'Alembert form with each limb's lengths (its J by finite differences: 1e-5 relative)."""
    from helpers import built_params
    from helpers.independent_model import IndependentModel

    built = Robot(built_params())
    model = IndependentModel(built.params)
    states = random_states(seed=21, count=20)
    for i in range(20):
        s = {k: v[i] for k, v in states.items()}
        p_ddot = built.forward_dynamics(s["p"], s["p_dot"], s["tau"])
        assert p_ddot == pytest.approx(model.acceleration(s["p"], s["p_dot"], s["tau"]),
                                       rel=1e-5, abs=1e-5)  # fmt: skip


def test_holding_torque_at_home_matches_statics(maryland):
    """At rest: J^T tau = -(m_P g_vec + J^T G_theta) in virtual work; limbs equal by symmetry."""
    tau, lam = maryland.inverse_dynamics(np.array([0, 0, 0.35]), np.zeros(3), np.zeros(3))
    expected = _virtual_work_torque(
        maryland, np.array([0, 0, 0.35]), np.zeros(3), np.zeros(3), np.zeros(3)
    )
    assert tau == pytest.approx(expected, rel=1e-7)
    assert tau == pytest.approx(np.full(3, tau[0]), rel=1e-12)
    assert lam == pytest.approx(np.full(3, lam[0]), rel=1e-12)


def test_forward_of_inverse_is_the_identity(maryland):
    s = random_states(seed=12, count=500)
    tau, lam = maryland.inverse_dynamics(s["p"], s["p_dot"], s["p_ddot"], s["f_ext"])
    p_ddot, lam_forward = maryland.forward_dynamics_multipliers(s["p"], s["p_dot"], tau, s["f_ext"])
    assert p_ddot == pytest.approx(s["p_ddot"], rel=1e-9, abs=1e-9)
    assert lam_forward == pytest.approx(lam, rel=1e-9, abs=1e-9)


def test_constrained_and_task_space_forward_dynamics_agree(maryland):
    s = random_states(seed=13, count=300)
    theta1 = maryland.ik(s["p"])[:, :, 0]
    theta1_dot = np.einsum("nij,nj->ni", maryland.jacobian(s["p"]), s["p_dot"])
    q = np.hstack([s["p"], theta1])
    q_dot = np.hstack([s["p_dot"], theta1_dot])
    q_ddot, lam = maryland.forward_dynamics_constrained(q, q_dot, s["tau"], s["f_ext"])
    p_ddot, lam_task = maryland.forward_dynamics_multipliers(
        s["p"], s["p_dot"], s["tau"], s["f_ext"]
    )
    assert q_ddot[:, :3] == pytest.approx(p_ddot, rel=1e-9, abs=1e-9)
    assert lam == pytest.approx(lam_task, rel=1e-9, abs=1e-9)
    # The six accelerations satisfy the acceleration-level constraint: d2/dt2 Gamma = 0.
    step = 1e-4
    gamma = [
        maryland.constraint(
            s["p"] + s["p_dot"] * t + q_ddot[:, :3] * t**2 / 2,
            theta1 + theta1_dot * t + q_ddot[:, 3:] * t**2 / 2,
        )
        for t in (-step, 0.0, step)
    ]
    # Each term of d2Gamma/dt2 is O(1) m^2/s^2 here; the central difference is
    # exact to O(h^2) ~ 1e-6, so a wrong q_ddot could not pass 1e-4.
    assert np.abs((gamma[2] - 2 * gamma[1] + gamma[0]) / step**2).max() < 1e-4


def test_energy_is_conserved_without_input_and_gravity(maryland_params):
    robot = Robot(maryland_params.replace(gravity=(0.0, 0.0, 0.0)))
    x0 = np.array([0.01, -0.02, 0.3, 0.05, 0.04, -0.03])

    def rhs(_t, x):
        return np.concatenate([x[3:], robot.forward_dynamics(x[:3], x[3:], np.zeros(3))])

    solution = solve_ivp(
        rhs, (0.0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=False
    )
    assert solution.success
    energies = robot.energy(solution.y[:3].T.copy(), solution.y[3:].T.copy())
    assert np.abs(energies / energies[0] - 1).max() < 1e-9


def test_energy_with_gravity_is_conserved_too(maryland):
    x0 = np.array([0.0, 0.0, 0.3, 0.02, 0.0, 0.0])

    def rhs(_t, x):
        return np.concatenate([x[3:], maryland.forward_dynamics(x[:3], x[3:], np.zeros(3))])

    solution = solve_ivp(rhs, (0.0, 0.1), x0, method="DOP853", rtol=1e-12, atol=1e-14)
    energies = maryland.energy(solution.y[:3].T.copy(), solution.y[3:].T.copy())
    kinetic_scale = 0.5 * (0.413 + 3 * 0.085) * np.max(np.sum(solution.y[3:] ** 2, axis=0))
    assert np.abs(energies - energies[0]).max() < 1e-9 * max(kinetic_scale, 1.0)


def test_zero_offset_and_offset_models_differ(maryland, zero_offset):
    p = np.array([0.0, 0.0, 0.3])
    tau, _ = maryland.inverse_dynamics(p, np.zeros(3), np.zeros(3))
    tau_zero, _ = zero_offset.inverse_dynamics(p, np.zeros(3), np.zeros(3))
    assert np.abs(tau - tau_zero).min() > 1e-3


def test_gravity_direction_is_a_parameter(maryland_params):
    """Gravity along +x pushes the free platform along +x (at rest, tau = 0)."""
    robot = Robot(maryland_params.replace(gravity=(9.81, 0.0, 0.0)))
    p_ddot = robot.forward_dynamics(np.array([0.0, 0.0, 0.3]), np.zeros(3), np.zeros(3))
    assert p_ddot[0] > 1.0


def test_falcon_dynamics_needs_masses(falcon):
    with pytest.raises(MissingDynamicsError, match=r"'falcon' has no masses .* \[mass\] table"):
        falcon.forward_dynamics(np.array([0, 0, 0.12]), np.zeros(3), np.zeros(3))
    with pytest.raises(MissingDynamicsError):
        falcon.inverse_dynamics(np.array([0, 0, 0.12]), np.zeros(3), np.zeros(3))


def test_the_falcon_with_masses_is_virtual_work_and_the_independent_model():
    """The Falcon's geometry (its own offsets) given masses: the inverse dynamics is virtual
    work's at 20 random states near its home (1e-5 relative), and the forward dynamics the
    independent d'Alembert model's (tests/helpers/independent_model.py; 1e-5), where the
    test checked only that the torques were finite."""
    from helpers.independent_model import IndependentModel

    with_masses = Params.preset("falcon").replace(m_a=0.02, m_b=0.01, m_p=0.05, I_m=1e-5)
    robot, model = Robot(with_masses), IndependentModel(with_masses)
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = np.array([0.0, 0.0, 0.12]) + rng.uniform(-0.01, 0.01, 3)
        p_dot, p_ddot = rng.uniform(-0.1, 0.1, 3), rng.uniform(-1.0, 1.0, 3)
        tau, _ = robot.inverse_dynamics(p, p_dot, p_ddot)
        expected = _virtual_work_torque(robot, p, p_dot, p_ddot, np.zeros(3))
        assert tau == pytest.approx(expected, rel=1e-5, abs=1e-8)
        applied = rng.uniform(-0.05, 0.05, 3)
        assert robot.forward_dynamics(p, p_dot, applied) == pytest.approx(
            model.acceleration(p, p_dot, applied), rel=1e-5, abs=1e-5
        )


def test_the_length_pairs_the_model_sees_only_together(maryland_params):
    """`LENGTH_COMBINATIONS`, as identification refuses them: moving a limb's pair along
    its combination's level set (d_2 + 3 mm, e_2 - 3 mm; r_1 and h_1 both + 3 mm; s_3 and
    f_3 both + 3 mm) leaves the joint angles and the dynamics as they were (to 1e-12),
    while moving one of them alone does not."""
    from maryland.runtime.model.params import LENGTH_COMBINATIONS, PARAM_NAMES

    def moved(changes):
        vector = maryland_params.vector()
        for name, delta in changes.items():
            vector[PARAM_NAMES.index(name)] += delta
        return Robot(Params.from_vector(vector))

    p, p_dot, tau = (
        np.array([0.02, -0.01, 0.3]),
        np.array([0.1, 0.2, -0.1]),
        np.array([0.3, -0.2, 0.5]),
    )
    nominal = Robot(maryland_params)
    signs = {"d + e": -1.0, "h - r": 1.0, "f - s": 1.0}
    pairs = zip((2, 1, 3), LENGTH_COMBINATIONS.items(), strict=True)
    for limb, ((first, second), combination) in pairs:
        same = moved({f"{first}_{limb}": 3e-3, f"{second}_{limb}": signs[combination] * 3e-3})
        alone = moved({f"{first}_{limb}": 3e-3})
        for robot, unchanged in ((same, True), (alone, False)):
            theta = np.abs(robot.ik(p)[:, 0] - nominal.ik(p)[:, 0]).max()
            p_ddot = np.abs(robot.forward_dynamics(p, p_dot, tau)
                            - nominal.forward_dynamics(p, p_dot, tau)).max()  # fmt: skip
            assert (max(theta, p_ddot) < 1e-12) == unchanged, combination
