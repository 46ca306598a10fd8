"""The plant linearised at a state: exact Jacobians checked three independent ways.

1. Against central finite differences of the compiled forward dynamics.
2. The default torque holds the state (inverse dynamics, zero acceleration).
3. In the limit where the coupling vanishes -- rods and platform massless,
   m_b = m_p -> 0, so each input link carries only itself -- the joint-space
   linearisation is diagonal and equals the paper's single-link model:
   input gain 1/alpha with alpha = I_m + m_a a^2/3, gravity stiffness
   beta sin(theta1)/alpha with beta = a g m_a/2. Its sign is the physical one:
   gravity destabilises a link raised above the horizontal, where the
   paper's transfer function (+beta sin(pi/4) in the denominator) treats it as
   restoring.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import random_states, run_cli
from maryland import InputError, Params, Robot, SingleLinkModel, UnreachableError


@pytest.mark.parametrize("seed", range(4))
def test_task_space_jacobians_match_central_differences(maryland, seed):
    state = {name: value[0] for name, value in random_states(seed, 1).items()}
    p, p_dot, tau = state["p"], state["p_dot"], state["tau"]
    plant = maryland.linearize(p, p_dot, tau)
    h = 1e-6
    x = np.r_[p, p_dot]
    columns = []
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        up = maryland.forward_dynamics((x + step)[:3], (x + step)[3:], tau)
        down = maryland.forward_dynamics((x - step)[:3], (x - step)[3:], tau)
        columns.append((up - down) / (2 * h))
    A_numeric = np.column_stack(columns)
    B_numeric = np.column_stack(
        [
            (maryland.forward_dynamics(p, p_dot, tau + h * e)
             - maryland.forward_dynamics(p, p_dot, tau - h * e)) / (2 * h)
            for e in np.eye(3)
        ]
    )  # fmt: skip
    scale = np.abs(plant.A[3:]).max()
    assert np.allclose(plant.A[3:], A_numeric, rtol=0, atol=1e-6 * scale)
    assert np.allclose(plant.B[3:], B_numeric, rtol=0, atol=1e-6 * np.abs(plant.B).max())
    assert np.array_equal(plant.A[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]))


def test_the_default_torque_holds_the_state(maryland):
    p, p_dot = np.array([0.02, -0.03, 0.3]), np.array([0.05, 0.0, -0.02])
    tau, _ = maryland.inverse_dynamics(p, p_dot, np.zeros(3))
    assert np.allclose(maryland.forward_dynamics(p, p_dot, tau), 0.0, atol=1e-10)
    default, given = maryland.linearize(p, p_dot), maryland.linearize(p, p_dot, tau)
    assert np.array_equal(default.A, given.A) and np.array_equal(default.B, given.B)


def test_names_and_joint_coordinates(maryland):
    task = maryland.linearize([0.0, 0.0, 0.3])
    joint = maryland.linearize([0.0, 0.0, 0.3], coordinates="joint")
    assert task.state_labels == ["p_x", "p_y", "p_z", "p_dot_x", "p_dot_y", "p_dot_z"]
    assert task.input_labels == ["tau_1", "tau_2", "tau_3"]
    assert task.output_labels == ["p_x", "p_y", "p_z"]
    assert joint.output_labels == ["theta1_1", "theta1_2", "theta1_3"]
    same = np.sort_complex(np.linalg.eigvals(task.A)), np.sort_complex(np.linalg.eigvals(joint.A))
    assert np.allclose(*same, atol=1e-9)  # one plant, two coordinate sets


@pytest.mark.parametrize("p", [[0.0, 0.0, 0.3], [0.04, -0.02, 0.25]])
def test_without_coupling_the_joint_plant_is_the_single_link_model(p):
    light = Params.preset("maryland").replace(m_b=1e-9, m_p=1e-9)
    robot = Robot(light)
    plant = robot.linearize(p, coordinates="joint")
    model = SingleLinkModel.from_params(light)
    theta1 = robot.ik(p)[:, 0]
    gain = 1.0 / model.alpha  # 1/(kg m^2)
    assert np.allclose(plant.B[3:], gain * np.eye(3), rtol=0, atol=1e-7 * gain)  # 1e-9 kg left
    stiffness = model.beta * np.sin(theta1) / model.alpha  # 1/s^2, destabilising (> 0)
    assert np.allclose(plant.A[3:, :3], np.diag(stiffness), rtol=0, atol=1e-7 * stiffness.max())
    assert np.allclose(plant.A[3:, 3:], 0.0, atol=1e-9)  # at rest: no velocity terms


def test_bad_states_are_refused_by_name(maryland, falcon):
    with pytest.raises(UnreachableError, match=r"p = \(0, 0, 0\.6\) m is unreachable"):
        maryland.linearize([0.0, 0.0, 0.6])
    with pytest.raises(InputError, match=r"singular pose \(cond\(J\) = 5\.\d+e\+07 > 1e\+06\)"):
        maryland.linearize([0.0, 0.0, 0.0826])
    with pytest.raises(InputError, match=r"coordinates = 'polar'; valid: task, joint"):
        maryland.linearize([0.0, 0.0, 0.3], coordinates="polar")
    with pytest.raises(InputError, match=r"linearize takes one state"):
        maryland.linearize([[0.0, 0.0, 0.3]] * 2)
    with pytest.raises(Exception, match=r"has no masses"):
        falcon.linearize([0.0, 0.0, 0.1])


def test_cli_linearize_prints_the_matrices_poles_and_rank():
    result = run_cli("linearize", "0", "0", "0.3")
    assert result.returncode == 0, result.stderr
    assert "states (p_x, p_y, p_z, p_dot_x, p_dot_y, p_dot_z) in m, m/s" in result.stdout
    assert "controllability rank 6 of 6: controllable" in result.stdout
    assert "-0. " not in result.stdout and "poles (1/s): " in result.stdout
    singular = run_cli("linearize", "0", "0", "0.0826")
    assert singular.returncode == 2 and "singular pose" in singular.stderr


def _dry(params: Params) -> tuple[Robot, Robot]:
    """The paper's robot with scripts/maryland-friction.toml's joint friction, and with its
    viscous part alone."""
    from maryland.runtime.model.params import Friction

    dry = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
    return (Robot(params.replace(friction=dry)),
            Robot(params.replace(friction=Friction(viscous=0.003))))  # fmt: skip


def test_a_linearisation_leaves_dry_friction_out(maryland_params):
    """At rest the smooth sign's slope, coulomb / smoothing_velocity = 2 N m s/rad, would be
    damping no joint has (derive/CONVENTIONS.md): the linearisation with dry friction is the
    one with the viscous part alone, and keeps the open-loop instability the slope hides.
    The slope's version (the generated model's own Jacobian at the full parameter vector)
    is computed here to show what the rule removes."""
    from maryland.runtime.model.linear_plant import linear_matrices

    pose = np.array([0.02, -0.01, 0.30])
    dry, viscous = _dry(maryland_params)
    for coordinates in ("task", "joint"):
        ruled = dry.linearize(pose, coordinates=coordinates)
        alone = viscous.linearize(pose, coordinates=coordinates)
        assert np.array_equal(ruled.A, alone.A) and np.array_equal(ruled.B, alone.B)
    tau, _ = dry.inverse_dynamics(pose, np.zeros(3), np.zeros(3))
    A_slope, _, _ = linear_matrices(pose, np.zeros(3), tau, dry.params.vector(), "joint")
    ruled_poles = np.linalg.eigvals(dry.linearize(pose, coordinates="joint").A)
    slope_poles = np.linalg.eigvals(A_slope)
    # Unstable open loop (gravity on the raised links) in both; the slope shrinks it and
    # adds fast poles (below -40 1/s) that no frictionless or viscous robot has.
    assert ruled_poles.real.max() > 2.0 * slope_poles.real.max() > 0.0
    assert slope_poles.real.min() < -40.0 and ruled_poles.real.min() > -10.0
    assert dry.linearised() is not dry and viscous.linearised() is viscous


def test_python_controls_linearisation_of_the_plant_follows_the_rule(maryland_params):
    import control

    pose = np.array([0.02, -0.01, 0.30])
    dry, _ = _dry(maryland_params)
    tau, _ = dry.inverse_dynamics(pose, np.zeros(3), np.zeros(3))
    linear = control.linearize(dry.nlsys(), np.r_[pose, 0.0, 0.0, 0.0], tau)
    exact = dry.linearize(pose)
    assert np.abs(linear.A - exact.A).max() < 1e-5 * np.abs(exact.A).max()


def test_cli_linearize_says_when_it_leaves_dry_friction_out():
    from pathlib import Path

    friction = Path(__file__).resolve().parents[3] / "scripts" / "maryland-friction.toml"
    dry = run_cli("linearize", "0", "0", "0.3", "--params", str(friction))
    plain = run_cli("linearize", "0", "0", "0.3")
    assert dry.returncode == plain.returncode == 0, dry.stderr
    assert "its dry friction (Coulomb, static) left out, the viscous kept" in dry.stdout
    assert "dry friction" not in plain.stdout
