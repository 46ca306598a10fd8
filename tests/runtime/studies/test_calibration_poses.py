"""The poses chosen to measure: kept off the workspace's edge, and better than random
ones where it counts, in the calibrations they give against the tests' own truth."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import run_cli
from helpers.calibration_truth import measured, positioning_rms, random_poses, true_robot
from maryland import Params, Robot
from maryland.runtime.studies.calibration import calibrate
from maryland.runtime.studies.calibration_poses import choose_poses
from maryland.runtime.studies.workspace import MIN_CONDITIONING

#: Poses per calibration here: enough for the 21 unknowns, few enough to show the choice.
COUNT = 30


@pytest.fixture(scope="module")
def region():
    """The region the robot works in (the positioning check's box), as candidates."""
    return random_poses(3000, np.random.default_rng(11))


@pytest.fixture(scope="module")
def chosen(region):
    return choose_poses(Params.preset("maryland"), COUNT, candidates=region)


def test_chosen_poses_calibrate_a_robot_better_than_random_ones(region, chosen):
    """Over four seeded calibrations (the issue's noise, a robot 0.1-1 mm and 0.2-0.8 deg
    off its drawing): the positions sent through the calibrated IK are off by less after
    the chosen poses than after as many random ones of the same region (by a third or
    more), and by about what the index predicted (within 40 %)."""
    drawing, truth, identity = Params.preset("maryland"), true_robot(), (np.eye(3), np.zeros(3))
    errors = {"chosen": [], "random": []}
    for seed in range(4):
        picked = np.random.default_rng(100 + seed).choice(len(region), COUNT, replace=False)
        for label, poses in (("chosen", chosen.positions), ("random", region[picked])):
            rng = np.random.default_rng(seed)
            result = calibrate(measured(truth, poses, rng), drawing)
            errors[label].append(
                positioning_rms(result.params, identity, truth, identity, np.random.default_rng(5))
            )
    chosen_error, random_error = np.mean(errors["chosen"]), np.mean(errors["random"])
    assert chosen_error < 0.75 * random_error, errors
    assert chosen.positioning < chosen.random_positioning
    assert chosen_error == pytest.approx(chosen.positioning, rel=0.4)
    ratios = [chosen.standard_errors[n] / chosen.random_standard_errors[n] for n in chosen.unknowns]
    assert np.median(ratios) < 1.0


def test_chosen_poses_keep_off_the_edge_and_singularities():
    robot, margin = Robot.preset("maryland"), 0.02
    choice = choose_poses(robot.params, 12, "a,b,zero_offset", margin=margin)
    p = choice.positions
    assert len(p) == 12 and (p[:, 2] >= margin).all()
    for axis in range(3):
        for sign in (-1, 1):
            assert robot.reachable(p + sign * margin * np.eye(3)[axis]).all()
    assert (1 / np.linalg.cond(robot.jacobian(p)) >= MIN_CONDITIONING).all()
    assert np.allclose(choice.readings, robot.ik(p)[..., 0], rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("args", "candidates", "message"),
    [
        (("--count", "5"), None, "--count 5: 21 unknowns need at least 8 poses"),
        (("--count", "8"), "x,y,z\n0,0,0.3\n0,0,0.9\n", "line 3: p = [0.0, 0.0, 0.9] m is not"),
        (("--count", "8"), "x,y\n0,0\n", "no column z"),
        (("--count", "8"), "x,y,z\n0,0,0.3\n0.01,0,0.3\n", "--count 8: only 2 candidates"),
        (("--count", "8", "--margin", "-1"), None, "--margin -1.0 must be a distance >= 0"),
        (("--count", "8", "--estimate", "d,e"), None, "the model sees limb 1's d and e"),
    ],
)
def test_bad_requests_are_one_line_and_write_nothing(tmp_path, args, candidates, message):
    extra = []
    if candidates is not None:
        (tmp_path / "candidates.csv").write_text(candidates)
        extra = ["--candidates", str(tmp_path / "candidates.csv")]
    out = tmp_path / "poses.csv"
    done = run_cli("calibration-poses", *args, *extra, "--out", str(out))
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not out.exists()


def test_the_pose_list_is_what_calibrate_is_then_given(tmp_path):
    """The command's list: targets and the readings there; measured (here, simulated) and
    handed to calibrate as theta1_1..3, x, y, z."""
    out = tmp_path / "poses.csv"
    done = run_cli("calibration-poses", "--count", "24", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "predicted positioning error after the fit" in done.stdout
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (24, 6)
    assert out.read_text().startswith("target_x,target_y,target_z,theta1_1,theta1_2,theta1_3\n")
    assert np.allclose(table[:, 3:], Robot.preset("maryland").ik(table[:, :3])[..., 0])
