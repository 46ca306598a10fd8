"""Joint friction: the law against the tests' own computation, the dynamics it enters
against a frictionless robot driven by the torque less friction, two formulations,
the energy it takes out, and the parameter file's [friction] table."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from helpers import random_states
from maryland import ParameterError, Params, Robot
from maryland.runtime.model.params import Friction, with_friction

#: A friction with every part of the law at work (the static hump included), per joint.
FRICTION = Friction(
    viscous=[0.004, 0.003, 0.002], coulomb=0.02, static=[0.03, 0.035, 0.02],
    stribeck_velocity=0.05, smoothing_velocity=[0.01, 0.02, 0.01],
)  # fmt: skip


def law(friction: Friction, w: np.ndarray) -> np.ndarray:
    """The friction torque of derive/CONVENTIONS.md section 4, written out again, (N, 3)."""
    v, c, s = (np.array(x) for x in (friction.viscous, friction.coulomb, friction.breakaway))
    st, sm = np.array(friction.stribeck_velocity), np.array(friction.smoothing_velocity)
    return v * w + np.tanh(w / sm) * (c + (s - c) * np.exp(-((w / st) ** 2)))


@pytest.fixture(scope="module")
def rough(maryland_params):
    return Robot(maryland_params.replace(friction=FRICTION))


def _states(count=30):
    states = random_states(seed=5, count=count)
    # rates from rest to well past the Stribeck and smoothing velocities
    states["p_dot"] = states["p_dot"] * np.linspace(0.001, 1.0, count)[:, None]
    return states


def test_friction_is_the_motor_torque_less_the_law(maryland, rough):
    """With friction, forward dynamics under tau = the frictionless robot's under tau - tau_f
    (tau_f from the tests' law at theta1_dot = J p_dot); inverse dynamics adds tau_f."""
    s = _states()
    theta1_dot = np.einsum("nij,nj->ni", maryland.jacobian(s["p"]), s["p_dot"])
    tau_f = law(FRICTION, theta1_dot)
    assert np.abs(tau_f).max() > 0.02  # the test sees the dry part, not only viscous
    got = rough.forward_dynamics(s["p"], s["p_dot"], s["tau"])
    want = maryland.forward_dynamics(s["p"], s["p_dot"], s["tau"] - tau_f)
    assert np.abs(got - want).max() < 1e-9 * np.abs(want).max()
    tau_rough, _ = rough.inverse_dynamics(s["p"], s["p_dot"], s["p_ddot"])
    tau_ideal, _ = maryland.inverse_dynamics(s["p"], s["p_dot"], s["p_ddot"])
    assert tau_rough - tau_ideal == pytest.approx(tau_f, rel=1e-9, abs=1e-12)


def test_the_constrained_form_has_the_same_friction(rough):
    """The KKT form in all six coordinates (its own friction terms at q_dot[3:])."""
    s = _states()
    theta1 = rough.ik(s["p"])[:, :, 0]
    theta1_dot = np.einsum("nij,nj->ni", rough.jacobian(s["p"]), s["p_dot"])
    q, q_dot = np.hstack([s["p"], theta1]), np.hstack([s["p_dot"], theta1_dot])
    q_ddot, _ = rough.forward_dynamics_constrained(q, q_dot, s["tau"])
    p_ddot = rough.forward_dynamics(s["p"], s["p_dot"], s["tau"])
    assert q_ddot[:, :3] == pytest.approx(p_ddot, rel=1e-8, abs=1e-8)


def test_forward_of_inverse_is_the_identity_with_friction(rough):
    s = _states()
    tau, _ = rough.inverse_dynamics(s["p"], s["p_dot"], s["p_ddot"])
    assert rough.forward_dynamics(s["p"], s["p_dot"], tau) == pytest.approx(
        s["p_ddot"], rel=1e-8, abs=1e-8
    )


def _coast(robot: Robot, p0, p_dot0, dt=1e-4, steps=1500):
    """RK4 with no motor torque from (p0, p_dot0): platform states (steps + 1, 6)."""

    def rate(x):
        return np.concatenate([x[3:], robot.forward_dynamics(x[:3], x[3:], np.zeros(3))])

    x, path = np.concatenate([p0, p_dot0]), []
    for _ in range(steps + 1):
        path.append(x)
        k1 = rate(x)
        k2 = rate(x + dt / 2 * k1)
        k3 = rate(x + dt / 2 * k2)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + rate(x + dt * k3))
    return np.array(path)


def test_energy_falls_by_the_work_friction_does(maryland, rough):
    """No input, gravity on: frictionless, T + V holds; with friction it falls at every step,
    by the integral of theta1_dot . tau_f (the power friction takes out)."""
    p0, p_dot0, dt = np.array([0.02, -0.01, 0.30]), np.array([0.3, -0.2, 0.4]), 1e-4
    for robot in (maryland, rough):
        path = _coast(robot, p0, p_dot0, dt)
        energy = robot.energy(path[:, :3], path[:, 3:])
        if robot is maryland:
            assert np.abs(energy - energy[0]).max() < 1e-9
            continue
        assert (np.diff(energy) < 0).all()
        theta1_dot = np.einsum("nij,nj->ni", robot.jacobian(path[:, :3]), path[:, 3:])
        power = (theta1_dot * law(FRICTION, theta1_dot)).sum(axis=1)
        work = np.sum((power[1:] + power[:-1]) / 2) * dt  # trapezoids
        assert energy[0] - energy[-1] == pytest.approx(work, rel=1e-4)
        assert work > 1e-3 * abs(energy[0])  # friction took out something measurable


def test_friction_table_round_trip_and_defaults(tmp_path, maryland_params):
    params = maryland_params.replace(friction=FRICTION)
    path = tmp_path / "rough.toml"
    path.write_text(params.to_toml())
    assert Params.from_toml(path) == params
    plain = Params.from_toml_string(
        maryland_params.to_toml() + "\n[friction]\nviscous = 0.003\ncoulomb = 0.02\n"
    )
    friction = plain.friction
    assert friction.viscous == (0.003,) * 3 and friction.breakaway == (0.02,) * 3
    assert friction.stribeck_velocity == (0.1,) * 3
    assert friction.smoothing_velocity == (0.01,) * 3
    assert not maryland_params.friction.entries()["viscous_1"]
    assert with_friction(np.stack([maryland_params.vector(), plain.vector()])).tolist() == [
        False, True
    ]  # fmt: skip
    assert Params.from_vector(plain.vector(), plain.name).friction == friction
    assert "[friction]" not in maryland_params.to_toml()


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("viscous = -0.1", "friction.viscous = -0.1 N m s/rad must be zero or positive"),
        ("coulomb = 0.02\nstatic = 0.01", "friction.static = 0.01 N m at joint 1 must be >="),
        ("smoothing_velocity = 0", "friction.smoothing_velocity = 0 rad/s must be positive"),
        (
            "stribeck_velocity = [0.1, 0.0, 0.1]",
            "friction.stribeck_velocity at joint 2 = 0.0 rad/s",
        ),
        ("coulomb = [0.1, 0.2]", "friction.coulomb = [0.1, 0.2] must be a list of three"),
        ("viscous = nan", "friction.viscous = nan must be finite"),
        ("damping = 0.1", "unknown key friction.damping; valid keys here: viscous, coulomb"),
    ],
)
def test_bad_friction_names_the_key_value_and_what_is_valid(maryland_params, table, message):
    with pytest.raises(ParameterError, match=_escaped(message)):
        Params.from_toml_string(maryland_params.to_toml() + f"\n[friction]\n{table}\n")


def _escaped(text: str) -> str:
    import re

    return re.escape(text)


def test_the_frictionless_specialisation_is_the_loop_with_zero_friction(maryland):
    """The whole-run C's ideal step (`LoopStructure.ideal`: frictionless) has no friction
    term left, and gives the friction step's numbers at zero friction bit for bit (CasADi's
    VM: the graphs' own arithmetic); with friction the numbers move."""
    from maryland import Controller, RunSettings, paper_gains, paper_trajectory
    from maryland.runtime.loop.graph import build_step
    from maryland.runtime.sim.execution.inputs import prepare_run, reference_inputs

    settings = RunSettings(paper_trajectory(), Controller(paper_gains(maryland.params)))
    structure = settings.structure
    rough, ideal = (build_step(dataclasses.replace(structure, ideal=i)) for i in (False, True))
    ops = [{f.instruction_id(k) for k in range(f.n_instructions())} for f in (rough, ideal)]
    assert ca.OP_EXP in ops[0] and ca.OP_EXP not in ops[1]
    reference = reference_inputs(maryland, settings)
    batch = prepare_run(reference, maryland.params, settings)
    x, u, c = batch.x0[0], reference.u[len(reference.u) // 2], batch.constants[0]
    x = x + 0.05 * np.r_[np.zeros(3), np.ones(3), np.zeros(x.size - 6)]  # moving joints
    zero, frictional = maryland.params.vector(), maryland.params.replace(friction=FRICTION)
    for a, b in zip(rough(x, u, zero, c), ideal(x, u, zero, c), strict=True):
        assert np.array_equal(np.array(a), np.array(b))
    moved = np.array(rough(x, u, frictional.vector(), c)[0]) - np.array(ideal(x, u, zero, c)[0])
    assert np.abs(moved).max() > 1e-9
