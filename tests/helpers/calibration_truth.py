"""Synthetic truth for calibration tests: a built robot with encoder zeros, what an
instrument and the encoders would read at poses (the tests' independent NumPy IK), and
where the true robot goes when sent through a calibrated model."""

from __future__ import annotations

import math

import numpy as np

from helpers import built_params
from helpers.independent_model import IndependentModel
from maryland import Params, Robot
from maryland.runtime.studies.calibration import Measurements

#: The issue's measurement: 2e-5 rad on each reading, 20 um on each position coordinate.
READING_SD, POSITION_SD = 2e-5, 20e-6
#: Where the robot is sent after the calibration: positions through the calibrated IK land
#: within this RMS (m, 3-D) of where they were asked for (the drawing: millimetres).
POSITIONING_RMS = 20e-6


def true_robot() -> Params:
    """The built robot (lengths 0.1 to 1 mm, angles 0.2 to 0.8 deg off) with encoder zeros
    0.25 to 0.7 deg off."""
    return built_params().replace(zero_offset=tuple(map(math.radians, (0.4, -0.7, 0.25))))


def random_poses(count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` reachable platform positions of the drawing's robot, m."""
    robot, points = Robot.preset("maryland"), []
    while len(points) < count:
        p = rng.uniform([-0.12, -0.12, 0.22], [0.12, 0.12, 0.40])
        if robot.reachable(p):
            points.append(p)
    return np.array(points)


def measured(truth: Params, poses: np.ndarray, rng, frame=None) -> Measurements:
    """What the encoders read at ``poses`` and where an instrument (in ``frame``: R, t of
    the base in it) sees the platform, each with the issue's noise."""
    readings = truth.readings(IndependentModel(truth).theta1(poses))
    rotation, origin = frame if frame is not None else (np.eye(3), np.zeros(3))
    positions = poses @ rotation.T + origin
    return Measurements(
        readings + rng.normal(0.0, READING_SD, readings.shape),
        positions + rng.normal(0.0, POSITION_SD, positions.shape),
    )


def true_positions(truth: Params, theta1: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Where the true robot is at joint angles ``theta1`` (n, 3): Newton on the independent
    IK, its Jacobian by central differences."""
    model, p = IndependentModel(truth), start.copy()
    for _ in range(12):
        jacobian = np.empty((len(p), 3, 3))
        for j in range(3):
            step = np.zeros(3)
            step[j] = 1e-7
            jacobian[:, :, j] = (model.theta1(p + step) - model.theta1(p - step)) / 2e-7
        p -= np.linalg.solve(jacobian, (model.theta1(p) - theta1)[..., None])[..., 0]
    return p


def positioning_rms(model: Params, frame, truth: Params, true_frame, rng) -> float:
    """Positions commanded in the instrument's frame through ``model``'s IK (servoing each
    encoder to the reading it gives), against where the true robot goes, RMS m."""
    rotation, origin = true_frame
    asked = random_poses(200, rng) @ rotation.T + origin
    base = (asked - frame[1]) @ frame[0]
    readings = model.readings(Robot(model).ik(base)[..., 0])
    reached = true_positions(truth, truth.true_angles(readings), base)
    return float(np.sqrt(np.mean(np.sum((reached @ rotation.T + origin - asked) ** 2, axis=1))))
