"""A baked (constant-folded) variant is picked for matching parameters and agrees."""

from __future__ import annotations

import numpy as np

from helpers import random_states
from maryland import Params, Robot
from maryland.runtime.model import baked


def test_baked_variant_is_used_and_agrees(maryland_params):
    library = baked.build(maryland_params)
    assert library.exists()
    robot, generic = Robot(maryland_params), Robot(maryland_params, backend="compiled")
    assert robot.backend == "baked" and generic.backend == "compiled"
    s = random_states(seed=31, count=300)
    for method, args in (
        ("forward_dynamics", (s["p"], s["p_dot"], s["tau"], s["f_ext"])),
        ("inverse_dynamics", (s["p"], s["p_dot"], s["p_ddot"])),
        ("ik", (s["p"],)),
        ("jacobian", (s["p"],)),
    ):
        ours, theirs = getattr(robot, method)(*args), getattr(generic, method)(*args)
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12)
    other = Params.preset("maryland").replace(m_p=0.5)
    assert Robot(other).backend == "compiled"  # not baked for these values
