"""A run's reference inputs: one geometry's (the point map W points a call, writing the
inputs as it maps) against a batch's and against the robot's own functions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from helpers import short_trajectory
from maryland import Controller, RunSettings, Sampling, UnreachableError, paper_gains
from maryland.runtime.sim.execution.inputs import (
    REFERENCES,
    _robot_reference,
    reference_inputs,
    reference_inputs_many,
    reference_library,
)
from maryland.runtime.sim.execution.whole_run_c import batch_lanes
from maryland.runtime.sim.setup.trajectory import Sequence, hold, line

#: The IK, J and inverse dynamics of the robot's model against the point map's C: the same
#: graphs, other code (libmvec's atan2 within 4 ulp of libm's), rad and rad/s and V.
AGREEMENT = 1e-12


def _settings(params, feedforward: str, mode: str, trajectory=None) -> RunSettings:
    sampling = Sampling(500.0) if mode == "discrete" else None
    controller = Controller(paper_gains(params), sampling, feedforward=feedforward)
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


@pytest.mark.parametrize("mode", ["continuous", "discrete"])
@pytest.mark.parametrize("feedforward", ["none", "computed-torque"])
def test_stretches_over_threads_fill_every_input(maryland, monkeypatch, feedforward, mode):
    """Many odd stretches on three threads, the inputs NaN before: every entry written but
    the feedforward's when there is none and the noise's (each run's own, `RunBatch.noise`),
    left as `_Filled.empty` makes them: zero; the numbers one pass gives."""
    from maryland.runtime.sim.execution import inputs as run_inputs

    settings = _settings(maryland.params, feedforward, mode)
    (batch,) = reference_inputs_many([maryland.params], settings, lanes=batch_lanes())
    empty = run_inputs._Filled.empty
    monkeypatch.setattr(run_inputs, "POINTS_PER_THREAD", 97)
    monkeypatch.setattr(
        run_inputs._Filled, "empty",
        classmethod(lambda cls, structure, t: dataclasses.replace(
            empty(structure, t), u=np.full((len(t), structure.inputs.width), np.nan))),
    )  # fmt: skip
    library = run_inputs.reference_library(maryland)
    threaded = run_inputs._generated_reference(library, maryland.params, settings, threads=3)
    inputs = settings.structure.inputs
    left = [name for name in inputs.names if np.isnan(threaded.u[:, inputs[name]]).any()]
    unwritten = [name for name in inputs.names if name.startswith("v_ff")]
    assert left == [*(unwritten if feedforward == "none" else []),
                    *(["noise"] if mode == "discrete" else [])]  # fmt: skip
    assert not empty(settings.structure, np.arange(4.0)).u.any()  # what they are left as
    assert np.array_equal(np.nan_to_num(threaded.u, nan=0.0), batch.u)


def test_the_map_refuses_arrays_it_cannot_read(maryland):
    from maryland.runtime.loop.graph import reference_map_name
    from maryland.runtime.loop.structure import REFERENCE_POINT

    library = reference_library(maryland)
    name = reference_map_name(False)
    vector = np.ascontiguousarray(maryland.params.vector())
    point = np.zeros(REFERENCE_POINT.width)
    point[2] = 0.3
    width = library.manifest.data["point_maps"][name]["out"]
    with pytest.raises(ValueError, match="9 float64 rows"):
        library.points_along(name, np.zeros((3, 5)), vector, np.empty((5, width)))
    with pytest.raises(ValueError, match="params must be"):
        library.points_along(name, point[:, None], vector[:-1], np.empty((1, width)))
    frozen = np.empty((1, width))
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="writeable"):
        library.points_along(name, point[:, None], vector, frozen)
    out = np.empty((1, width))  # one point as a column: any stride along the points
    assert library.points_along(name, point[:, None], vector, out) == -1
    assert np.isfinite(out).all()
