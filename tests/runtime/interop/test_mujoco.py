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

from helpers import built_params, run_cli
from maryland import Params, Robot
from maryland.runtime.errors import MissingDynamicsError, ParameterError
from maryland.runtime.interop import mjcf

mujoco = pytest.importorskip("mujoco")
from maryland.runtime.interop.mujoco_run import MujocoRobot, compare_open_loop  # noqa: E402

DURATION = 0.5  # s
PATH_BOUND = 3e-4  # m at MuJoCo's default step


@pytest.mark.parametrize("preset", ["maryland", "maryland-zero-offset", "built"])
def test_exported_model_loads_and_closes_the_loops_at_the_ik_pose(preset):
    """(built: every limb's lengths and angle its own, `helpers.built_params`.)"""
    params = built_params() if preset == "built" else Params.preset(preset)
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


@pytest.mark.parametrize("robot_name", ["maryland", "zero_offset"])
def test_mujoco_platform_path_matches_ours_within_constraint_softness(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    dt = mjcf.DEFAULT_TIMESTEP
    stiff = compare_open_loop(robot, DURATION, dt, mjcf.TIME_CONSTANT_STEPS * dt)
    assert stiff.travel > 0.02  # the test moves the robot, it does not hold it still
    assert stiff.difference < PATH_BOUND
    assert stiff.loop_gap < 1e-4
    softer = compare_open_loop(robot, DURATION, dt, 2 * mjcf.TIME_CONSTANT_STEPS * dt)
    assert softer.difference > 3 * stiff.difference  # the difference is MuJoCo's softness


def test_viscous_friction_is_mujocos_joint_damping(maryland):
    """Viscous joint friction exported as the input hinges' damping: MuJoCo's path under
    the same torques stays within the bound while friction moves ours by 30 times it
    (measured: 0.10 mm against an 11 mm effect at 0.04-0.05 N m s/rad)."""
    from maryland.runtime.interop.mujoco_run import open_loop_torques, rigid_path
    from maryland.runtime.model.params import Friction

    rough = Robot(maryland.params.replace(friction=Friction(viscous=[0.05, 0.04, 0.05])))
    model = mujoco.MjModel.from_xml_string(mjcf.mjcf(rough.params))
    hinges = [model.joint(f"theta1_{i}").id for i in (1, 2, 3)]
    assert model.dof_damping[model.jnt_dofadr[hinges]].tolist() == [0.05, 0.04, 0.05]
    dt = mjcf.DEFAULT_TIMESTEP
    compared = compare_open_loop(rough, DURATION, dt, mjcf.TIME_CONSTANT_STEPS * dt)
    assert compared.difference < PATH_BOUND
    torques = open_loop_torques(rough, round(DURATION / dt), dt)
    effect = rigid_path(rough, torques, dt) - rigid_path(maryland, torques, dt)
    assert np.linalg.norm(effect, axis=1).max() > 30 * PATH_BOUND
    assert mjcf.unexported_friction(rough.params) is None
    dry = maryland.params.replace(friction=Friction(coulomb=0.02))
    assert "not exported" in mjcf.unexported_friction(dry)
    assert "not exported" in mjcf.mjcf(dry) and "damping=" not in mjcf.mjcf(dry)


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
