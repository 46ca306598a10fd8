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
