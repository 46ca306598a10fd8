"""MuJoCo is optional: without it the runner says how to install it."""

from __future__ import annotations

import sys

import pytest

from maryland import Params
from maryland.runtime.interop import mujoco_run


def test_missing_mujoco_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(
        mujoco_run.MujocoUnavailableError, match=r"pip install 'maryland\[mujoco\]'"
    ):
        mujoco_run.MujocoRobot(Params.preset("maryland"))
