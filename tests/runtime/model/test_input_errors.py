"""Bad input raises the documented errors with the bad value in the message."""

from __future__ import annotations

import numpy as np
import pytest

from maryland import ForwardKinematicsError, InputError, Robot, UnreachableError


@pytest.mark.parametrize(
    ("p", "message"),
    [
        (np.zeros(4), r"p must have shape \(3,\) or \(N, 3\), got shape \(4,\)"),
        (np.zeros((2, 2)), r"got shape \(2, 2\)"),
        (0.3, r"got shape \(\)"),
        ("abc", r"p must be numeric, got 'abc'"),
        (np.zeros((0, 3)), r"got shape \(0, 3\)"),
    ],
)
def test_wrong_shapes_are_refused(maryland, p, message):
    with pytest.raises(InputError, match=message):
        maryland.ik(p)


def test_nan_inputs_name_the_argument(maryland):
    with pytest.raises(InputError, match=r"p_dot = \(nan, 0, 0\) is not finite"):
        maryland.forward_dynamics(np.array([0, 0, 0.3]), np.array([np.nan, 0, 0]), np.zeros(3))
    with pytest.raises(InputError, match=r"tau \(row 1\) = \(0, inf, 0\) is not finite"):
        maryland.forward_dynamics(
            np.tile([0, 0, 0.3], (2, 1)), np.zeros((2, 3)), np.array([[0, 0, 0], [0, np.inf, 0]])
        )
    with pytest.raises(InputError, match=r"p = \(nan, 0, 0\.3\) is not finite"):
        maryland.ik(np.array([np.nan, 0, 0.3]))


def test_mixed_batch_sizes_are_refused(maryland):
    with pytest.raises(InputError, match="all be single points or all have the same N"):
        maryland.forward_dynamics(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="all be single points or all have the same N"):
        maryland.forward_dynamics(np.zeros(3), np.zeros((1, 3)), np.zeros(3))


def test_dynamics_at_an_unreachable_pose_says_so(maryland):
    with pytest.raises(UnreachableError, match=r"p = \(0, 0, 0\.6\) m is unreachable: limb 1"):
        maryland.forward_dynamics(np.array([0, 0, 0.6]), np.zeros(3), np.zeros(3))
    with pytest.raises(UnreachableError, match=r"p \(row 2\) = \(0, 0, 0\.6\) m"):
        maryland.inverse_dynamics(
            np.array([[0, 0, 0.3], [0, 0, 0.3], [0, 0, 0.6]]), np.zeros((3, 3)), np.zeros((3, 3))
        )


def test_fk_without_a_solution(maryland, falcon):
    with pytest.raises(
        ForwardKinematicsError,
        match=r"theta1 = \(0\.8, -1\.4, -2\.75\) rad: no platform position",
    ):
        falcon.fk(np.array([0.8, -1.4, -2.75]))
    with pytest.raises(
        ForwardKinematicsError,
        match=r"\(3, 3, 3\) rad: the constraints are met at .* not the knee-out",
    ):
        maryland.fk(np.array([3.0, 3.0, 3.0]))
    with pytest.raises(
        ForwardKinematicsError,
        match=r"on the workspace boundary there, p = \(0, 0, 0\.489\) m, a singular pose: "
        r"limb 1 is too far from its base joint \(cos theta2 = 1 \+ [\d.]+e-1[56], just outside",
    ):
        maryland.fk(np.full(3, np.pi / 2))
    with pytest.raises(InputError, match=r"theta1 = .* is not finite"):
        maryland.fk(np.array([np.nan, 0.0, 0.0]))
    assert isinstance(ForwardKinematicsError("x"), ValueError)
    assert isinstance(UnreachableError("x"), ValueError)


def test_an_unknown_backend_is_refused_with_the_valid_ones(maryland_params):
    with pytest.raises(
        InputError, match=r"backend = 'gpu'; valid: auto, baked, compiled, casadi-vm"
    ):
        Robot(maryland_params, backend="gpu")
