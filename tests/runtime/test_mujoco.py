"""The exported MJCF model against ours: kinematics exactly, dynamics within MuJoCo's softness.

MuJoCo closes the three loops with soft equality constraints (time constant
two steps, the stiffest it integrates stably) and needs a small mass on the
massless passive bodies. Measured on the run below (0.5 s, 4 cm of travel
under an open-loop torque history): with the paper's offsets the platform
paths differ by 0.12 mm at MuJoCo's 1e-4 s step and by 1.5 mm at 2e-4 s, and
the same 1.5 mm at 1e-4 s with the time constant doubled; without offsets by
5.5 um, and 21 um with the time constant doubled (the soft parallelogram
equality then moves no offset e). The difference is set by the constraints'
time constant, not by our model. Bounds: 0.3 mm at 1e-4 s (2.5x the largest
measurement, for other MuJoCo builds), and the difference must grow at least
3x when the time constant doubles.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import run_cli
from maryland import Params, Robot
from maryland.runtime import mjcf
from maryland.runtime.errors import MissingDynamicsError, ParameterError

mujoco = pytest.importorskip("mujoco")
from maryland.runtime.mujoco_run import MujocoRobot  # noqa: E402

DURATION = 0.5  # s
PATH_BOUND = 3e-4  # m at MuJoCo's default step


@pytest.mark.parametrize("preset", ["maryland", "maryland-zero-offset"])
def test_exported_model_loads_and_closes_the_loops_at_the_ik_pose(preset):
    params = Params.preset(preset)
    model = mujoco.MjModel.from_xml_string(mjcf.mjcf(params))
    assert (model.nq, model.nu, model.neq) == (15, 3, 6)
    robot = MujocoRobot(params, p0=(0.03, -0.02, 0.30))
    # Our IK angles put every limb's C_i on the platform's C_i (kinematics agree).
    assert robot.loop_gap() < 1e-12
    assert np.allclose(robot.data.qpos[:3], (0.03, -0.02, 0.30), atol=1e-15)


def test_export_names_what_is_missing():
    with pytest.raises(MissingDynamicsError, match="no masses"):
        mjcf.mjcf(Params.preset("falcon"))
    with pytest.raises(ParameterError, match="timestep = -1"):
        mjcf.mjcf(Params.preset("maryland"), timestep=-1)


def _torque_history(robot: Robot, steps: int, dt: float) -> np.ndarray:
    """Holding torque at the start pose plus three sinusoids (N m), per step."""
    hold, _ = robot.inverse_dynamics(np.array(mjcf.HOME), np.zeros(3), np.zeros(3))
    t = np.arange(steps)[:, None] * dt
    return hold + 0.05 * np.sin(2 * np.pi * np.array([1.0, 1.3, 1.7]) * t + np.array([0, 1, 2]))


def _our_path(robot: Robot, torques: np.ndarray, dt: float) -> np.ndarray:
    """RK4 on our task-space forward dynamics, torque held over each step."""
    x = np.concatenate([mjcf.HOME, np.zeros(3)])
    path = [x[:3]]

    def rate(x, tau):
        return np.concatenate([x[3:], robot.forward_dynamics(x[:3], x[3:], tau)])

    for tau in torques:
        k1 = rate(x, tau)
        k2 = rate(x + dt / 2 * k1, tau)
        k3 = rate(x + dt / 2 * k2, tau)
        k4 = rate(x + dt * k3, tau)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        path.append(x[:3])
    return np.array(path)


def _path_difference(maryland: Robot, time_constant_steps: int) -> tuple[float, float]:
    dt = mjcf.DEFAULT_TIMESTEP
    steps = round(DURATION / dt)
    torques = _torque_history(maryland, steps, dt)
    sim = MujocoRobot(maryland.params, time_constant=time_constant_steps * dt)
    run = sim.run(steps, lambda k, theta1, theta1_dot: torques[k])
    ours = _our_path(maryland, torques, dt)
    travel = np.abs(ours - ours[0]).max()
    assert travel > 0.02  # the test moves the robot, it does not hold it still
    return float(np.linalg.norm(run.p - ours, axis=1).max()), run.loop_gap


@pytest.mark.parametrize("robot_name", ["maryland", "zero_offset"])
def test_mujoco_platform_path_matches_ours_within_constraint_softness(robot_name, request):
    maryland = request.getfixturevalue(robot_name)
    difference, gap = _path_difference(maryland, mjcf.TIME_CONSTANT_STEPS)
    assert difference < PATH_BOUND
    assert gap < 1e-4
    softer, _ = _path_difference(maryland, 2 * mjcf.TIME_CONSTANT_STEPS)
    assert softer > 3 * difference  # the difference is MuJoCo's softness


def test_export_mjcf_command_writes_a_loadable_file(tmp_path):
    out = tmp_path / "robot.xml"
    result = run_cli("export-mjcf", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert str(out) in result.stdout
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.opt.timestep == mjcf.DEFAULT_TIMESTEP
    bad = run_cli("export-mjcf", "--preset", "falcon", "--out", str(tmp_path / "f.xml"))
    assert bad.returncode == 2 and "no masses" in bad.stderr
    assert not (tmp_path / "f.xml").exists()
