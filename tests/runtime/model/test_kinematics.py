"""Compiled kinematics: CONVENTIONS.md check values, round trips, Falcon, the erratum guard."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from helpers import WORKSPACE_HIGH, WORKSPACE_LOW
from maryland import UnreachableError
from maryland.runtime.model import robot as robot_module


def test_model_md_check_values(maryland):
    theta = maryland.ik(np.array([0.0, 0.0, 0.35]))
    assert theta.shape == (3, 3)
    for row in np.degrees(theta):
        assert row == pytest.approx([35.258, 90.233, 90.0], abs=5e-4)


def test_reach_along_the_axis_matches_model_md(maryland):
    """CONVENTIONS.md section 2: on p = (0, 0, z), z is reachable from about 0.0826 m to 0.489 m."""
    z = np.linspace(0.05, 0.55, 50001)
    reachable = []
    for chunk in np.array_split(z, 50):
        for value in chunk:
            try:
                maryland.ik(np.array([0.0, 0.0, value]))
                reachable.append(value)
            except UnreachableError:
                pass
    assert min(reachable) == pytest.approx(0.0826, abs=1e-4)
    assert max(reachable) == pytest.approx(0.489, abs=1e-4)


points_in_workspace = st.tuples(
    *(
        st.floats(lo, hi, allow_nan=False)
        for lo, hi in zip(WORKSPACE_LOW, WORKSPACE_HIGH, strict=True)
    )
)


@given(points_in_workspace)
def test_fk_inverts_ik(p):
    from maryland import Robot

    robot = Robot.preset("maryland")
    try:
        theta = robot.ik(np.array(p))
    except UnreachableError:
        assume(False)
    assert robot.fk(theta[:, 0]) == pytest.approx(np.array(p), abs=1e-10)


@given(points_in_workspace)
def test_ik_satisfies_the_torus_constraints(p):
    from maryland import Robot

    robot = Robot.preset("maryland")
    theta = robot.ik(np.array(p))
    assert np.abs(robot.constraint(np.array(p), theta[:, 0])).max() < 1e-12


def test_a_built_robots_ik_is_the_independent_closed_forms_limb_by_limb():
    """Every limb with its own lengths and base angle (`helpers.built_params`): the IK equals
    the NumPy closed forms of tests/helpers/independent_model.py (CONVENTIONS.md section 2,
    written out with each limb's values) to 1e-12 rad, FK inverts it, the torus constraints
    vanish, and the built robot's angles differ from the drawing's by millirad."""
    from helpers import built_params
    from helpers.independent_model import IndependentModel
    from maryland import Robot

    built = Robot(built_params())
    rng = np.random.default_rng(5)
    points = rng.uniform([-0.08, -0.08, 0.25], [0.08, 0.08, 0.38], size=(300, 3))
    theta = built.ik(points)
    independent = IndependentModel(built.params).theta1(points)
    assert np.abs(theta[:, :, 0] - independent).max() < 1e-12
    assert built.fk(theta[:, :, 0]) == pytest.approx(points, abs=1e-10)
    assert np.abs(built.constraint(points, theta[:, :, 0])).max() < 1e-12
    drawing = Robot.preset("maryland").ik(points)[:, :, 0]
    assert 1e-3 < np.abs(theta[:, :, 0] - drawing).max() < 0.1


def test_falcon_round_trip(falcon):
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.03, -0.03, 0.09], [0.03, 0.03, 0.15], size=(200, 3))
    theta = falcon.ik(points)
    assert falcon.fk(theta[:, :, 0]) == pytest.approx(points, abs=1e-10)
    assert np.abs(falcon.constraint(points, theta[:, :, 0])).max() < 1e-12


def test_jacobian_matches_finite_differences_of_ik(maryland):
    p = np.array([0.02, -0.03, 0.3])
    step = 1e-6
    columns = [
        (maryland.ik(p + step * e)[:, 0] - maryland.ik(p - step * e)[:, 0]) / (2 * step)
        for e in np.eye(3)
    ]
    assert maryland.jacobian(p) == pytest.approx(np.column_stack(columns), rel=1e-7, abs=1e-7)


def test_papers_constraint_is_violated_with_offsets(maryland, zero_offset):
    """Erratum 4: |B_iC_i|^2 = b^2 holds only for d = e = 0."""

    def papers_gamma(robot, p):
        params = robot.params
        theta1 = robot.ik(p)[:, 0]
        values = []
        for i, (phi, t) in enumerate(zip(params.phi, theta1, strict=True)):
            a, b, r, h, s, f = (getattr(params, key)[i] for key in "abrhsf")
            turn = np.array(
                [[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]]
            )
            b_point = turn @ (np.array([r, s, 0]) + a * np.array([np.cos(t), 0, np.sin(t)]))
            c_point = p + turn @ np.array([h, f, 0])
            values.append(np.sum((c_point - b_point) ** 2) - b**2)
        return np.array(values)

    p = np.array([0.0, 0.0, 0.35])
    # |B_iC_i| is about 0.2855 m with the paper's offsets, not b = 0.254 m.
    assert np.sqrt(papers_gamma(maryland, p) + 0.254**2) == pytest.approx(0.2855, abs=5e-4)
    assert np.abs(papers_gamma(zero_offset, p)).max() < 1e-12


def test_unreachable_names_limb_and_reason(maryland):
    with pytest.raises(UnreachableError, match=r"limb 1 is too far from its base joint"):
        maryland.ik([0.0, 0.0, 0.6])
    with pytest.raises(UnreachableError, match=r"limb 1 is too close to its base joint"):
        maryland.ik([0.0, 0.0, 0.05])
    with pytest.raises(UnreachableError, match=r"limb 1 needs \|c_y\| = 0\.3 m <= b = 0\.254 m"):
        maryland.ik([0.0, 0.3, 0.3])
    with pytest.raises(UnreachableError, match=r"p \(row 1\) = \(0, 0, 0\.6\) m is unreachable"):
        maryland.ik([[0.0, 0.0, 0.3], [0.0, 0.0, 0.6]])


def test_robot_docstring_example():
    failures, tried = doctest.testmod(robot_module, optionflags=doctest.ELLIPSIS)
    assert tried > 0 and failures == 0
