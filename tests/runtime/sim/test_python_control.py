"""The plant and the paper's closed loop as python-control nonlinear systems
(runtime/model/nonlinear_plant.py, runtime/sim/python_control.py): python-control's own
linearisation of the plant against `Robot.linearize`'s exact one, and its
input_output_response of the loop against ``simulate``."""

from __future__ import annotations

import control
import numpy as np
import pytest

from maryland import InputError, MarylandError, Robot, RunSpec, simulate
from maryland.runtime.sim.python_control import closed_loop_nlsys, initial_state

POSE = np.array([0.02, -0.01, 0.30])


def test_control_linearize_of_the_plant_is_robot_linearize(maryland):
    """python-control differentiates by finite differences (its step 1e-6): A within
    1e-5 of the exact Jacobians relative to its largest entry, B (linear in tau) 1e-8;
    with voltage inputs B scales by K_m."""
    tau, _ = maryland.inverse_dynamics(POSE, np.zeros(3), np.zeros(3))
    exact = maryland.linearize(POSE)
    for inputs, u, scale in (("tau", tau, 1.0), ("voltage", tau / 0.99, 0.99)):
        plant = maryland.nlsys(inputs, K_m=None if inputs == "tau" else 0.99)
        assert plant.state_labels == exact.state_labels
        linear = control.linearize(plant, np.r_[POSE, 0.0, 0.0, 0.0], u)
        assert np.abs(linear.A - exact.A).max() < 1e-5 * np.abs(exact.A).max()
        assert np.abs(linear.B - scale * exact.B).max() < 1e-8 * np.abs(exact.B).max()
    assert plant.output_labels[:3] == ["theta1_1", "theta1_2", "theta1_3"]


def test_the_plants_outputs_are_the_kinematics(maryland):
    plant = maryland.nlsys()
    p_dot = np.array([0.1, -0.05, 0.02])
    y = plant.output(0.0, np.r_[POSE, p_dot], np.zeros(3))
    assert np.allclose(y[:3], maryland.ik(POSE)[:, 0], rtol=0, atol=1e-14)
    assert np.allclose(y[3:6], maryland.jacobian(POSE) @ p_dot, rtol=0, atol=1e-14)
    assert np.array_equal(y[6:], POSE)


@pytest.mark.parametrize(
    ("motor", "tolerance"),
    [({}, 1e-7), ({"armature": (1.0, 1e-3, 1.0, 1.0)}, 5e-7)],
    ids=["K_m", "armature"],
)
def test_the_closed_loop_response_is_simulates_run(motor, tolerance):
    """DOP853 at rtol 1e-10 against simulate's RK4 at 1 ms over the paper run's first
    0.5 s: the joint angles within 1e-7 rad (RK4's own error at 1 ms is 2.4e-8 rad, the
    integrators' difference), the platform within 1e-7 m; with an armature whose
    electrical time constant L/R is the step itself (1 ms), RK4's error in the first
    steps is 1.2e-7 rad (held to 5e-7), decaying to 1e-13 by the end."""
    run = RunSpec(duration=0.5, **motor).resolve()
    result = simulate(run.robot, run.settings)
    loop = closed_loop_nlsys(run.robot, run.settings)
    response = control.input_output_response(
        loop, result.t, 0, initial_state(run.robot, run.settings), solve_ivp_method="DOP853",
        solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12},
    )  # fmt: skip
    outputs = dict(zip(loop.output_labels, response.outputs, strict=True))
    theta = np.column_stack([outputs[f"theta1_{i}"] for i in (1, 2, 3)])
    p = np.column_stack([outputs[f"p_{axis}"] for axis in "xyz"])
    assert np.abs(theta - result.theta1).max() < tolerance
    assert np.abs(p - result.p).max() < tolerance


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"mode": "discrete", "rate": 1000.0}, "not the discrete controller"),
        ({"feedforward": "gravity"}, "not feedforward"),
        ({"torque_limit": 2.0}, "not a driver's limit"),
        ({"controller": "lqr-coupled"}, "not a coupled controller"),
    ],
)
def test_a_loop_it_does_not_model_is_refused(options, message):
    run = RunSpec(duration=0.2, **options).resolve()
    with pytest.raises(InputError, match=message):
        closed_loop_nlsys(run.robot, run.settings)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"inputs": "current"}, "inputs = 'current'; valid: tau, voltage"),
        ({"inputs": "tau", "K_m": 1.0}, "takes neither K_m nor an armature"),
        ({"inputs": "voltage"}, "takes K_m .* or an armature, one"),
    ],
)
def test_bad_plant_requests_are_refused(maryland, kwargs, message):
    with pytest.raises(InputError, match=message):
        maryland.nlsys(**kwargs)


def test_a_robot_without_masses_has_no_plant():
    with pytest.raises(MarylandError, match="no masses"):
        Robot.preset("falcon").nlsys()
