"""A run's reference inputs: one geometry's (the point map W points a call, writing the
inputs as it maps) against a batch's and against the robot's own functions."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import short_trajectory
from maryland import Controller, RunSettings, UnreachableError, paper_gains
from maryland.runtime.sim.run_inputs import (
    REFERENCES,
    _robot_reference,
    reference_inputs,
    reference_inputs_many,
)
from maryland.runtime.sim.run_library import batch_lanes
from maryland.runtime.sim.trajectory import Sequence, hold, line

#: The IK, J and inverse dynamics of the robot's model against the point map's C: the same
#: graphs, other code (libmvec's atan2 within 4 ulp of libm's), rad and rad/s and V.
AGREEMENT = 1e-12


def _settings(params, feedforward: str, mode: str, trajectory=None) -> RunSettings:
    rate = 500.0 if mode == "discrete" else None
    controller = Controller(paper_gains(params), feedforward=feedforward, mode=mode, rate=rate)
    return RunSettings(trajectory or short_trajectory(), controller)


@pytest.mark.parametrize("mode", ["continuous", "discrete"])
@pytest.mark.parametrize("feedforward", ["none", "gravity", "computed-torque"])
def test_one_geometry_gets_a_batch_reference_bit_for_bit(maryland, feedforward, mode):
    settings = _settings(maryland.params, feedforward, mode)
    REFERENCES.clear()
    single = reference_inputs(maryland, settings)
    (batch,) = reference_inputs_many([maryland.params], settings, lanes=batch_lanes())
    for name in ("t", "u", "p_ref", "theta_ref"):
        assert np.array_equal(getattr(single, name), getattr(batch, name)), name
    robot = _robot_reference(maryland, settings)
    assert np.abs(single.u - robot.u).max() < AGREEMENT
    assert np.array_equal(single.p_ref, robot.p_ref)  # the trajectory's, as it is
    assert np.abs(single.theta_ref - robot.theta_ref).max() < AGREEMENT


def test_an_unreachable_point_is_the_robots_own_first(maryland):
    """The stretches of the map (over the threads) report the earliest bad time, as the
    robot's functions do."""
    trajectory = Sequence([hold([0, 0, 0.3], 1.0), line([0, 0, 0.3], [0, 0, 0.6], 1.0)])
    settings = _settings(maryland.params, "none", "continuous", trajectory)
    REFERENCES.clear()
    with pytest.raises(UnreachableError) as generated:
        reference_inputs(maryland, settings)
    with pytest.raises(UnreachableError) as robot:
        _robot_reference(maryland, settings)
    assert str(generated.value) == str(robot.value)
    assert generated.value.limb == robot.value.limb == 1
