"""The motor driver's limits: the ideal motor's torque, the armature's current."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import run_cli, short_trajectory
from maryland import Armature, Controller, Motor, ParameterError, RunSettings, paper_gains, simulate
from maryland.runtime.loop.structure import needs_general
from maryland.runtime.sim.execution.executor import execute
from maryland.runtime.sim.execution.inputs import prepare_run, reference_inputs

#: An armature close to the ideal motor (K_t = K_m), fast enough for the 1 ms step.
ARMATURE = Armature(R=1.0, L=1e-3, K_t=0.99, K_b=0.05)


def _run(robot, motor: Motor, engine=None):
    settings = RunSettings(short_trajectory(), Controller(paper_gains(robot.params)), motor)
    return simulate(robot, settings, engine=engine)


def test_the_torque_limit_saturates_the_ideal_motors_torque(maryland):
    free = _run(maryland, Motor())
    limit = 0.8 * np.abs(free.tau).max()
    limited = _run(maryland, Motor(torque_limit=limit))
    assert np.abs(limited.tau).max() == pytest.approx(limit, rel=1e-12)
    assert np.abs(free.tau).max() > limit  # the limit is reached: the run moves
    assert np.abs(limited.theta1 - free.theta1).max() > 1e-4
    # the voltage the controller asks for is not limited by the driver
    assert np.abs(limited.voltage).max() >= np.abs(free.voltage).max()
    casadi = _run(maryland, Motor(torque_limit=limit), engine="casadi")
    assert np.abs(casadi.theta1 - limited.theta1).max() < 1e-9


def test_the_current_limit_holds_the_armatures_current(maryland):
    free = _run(maryland, Motor(armature=ARMATURE))
    limit = 0.7 * np.abs(free.tau).max() / ARMATURE.K_t  # tau = K_t i
    limited = _run(maryland, Motor(armature=ARMATURE, current_limit=limit))
    # the torque K_t i reaches K_t times the limit and never passes it
    assert np.abs(limited.tau).max() == pytest.approx(ARMATURE.K_t * limit, rel=1e-12)
    # and the current itself is held there (its rate stops at the limit; each step's end
    # is projected back onto it, so RK4 cannot carry it past)
    settings = RunSettings(short_trajectory(), Controller(paper_gains(maryland.params)),
                           Motor(armature=ARMATURE, current_limit=limit))  # fmt: skip
    batch = prepare_run(reference_inputs(maryland, settings), maryland.params, settings)
    current = execute(batch, lanes=1).traces[0].states["current"]
    assert np.abs(current).max() == pytest.approx(limit, rel=1e-12)
    assert np.abs(limited.theta1 - free.theta1).max() > 1e-4
    casadi = _run(maryland, Motor(armature=ARMATURE, current_limit=limit), engine="casadi")
    assert np.abs(casadi.theta1 - limited.theta1).max() < 1e-9


def test_no_limit_is_the_ideal_step_and_a_limit_the_general_one(maryland):
    settings = RunSettings(short_trajectory(), Controller(paper_gains(maryland.params)))
    for motor, general in ((Motor(), False), (Motor(torque_limit=2.0), True)):
        run = RunSettings(settings.trajectory, settings.controller, motor)
        batch = prepare_run(reference_inputs(maryland, run), maryland.params, run)
        assert needs_general(batch.structure, batch.params, batch.constants).tolist() == [general]
    unlimited = _run(maryland, Motor(torque_limit=math.inf))
    assert np.array_equal(unlimited.theta1, _run(maryland, Motor()).theta1)


@pytest.mark.parametrize(
    ("motor", "message"),
    [
        (dict(current_limit=2.0), "current_limit = 2 A limits an armature's current, but"),
        (dict(armature=ARMATURE, torque_limit=1.0), "torque_limit = 1 N m is the ideal motor's"),
        (dict(torque_limit=-1.0), "torque_limit = -1 N m must be positive (inf: no limit)"),
        (dict(torque_limit=math.nan), "torque_limit = nan N m must be positive"),
    ],
)
def test_bad_limits_name_the_value_and_what_is_valid(motor, message):
    with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Motor(**motor)


def test_the_command_line_refuses_a_current_limit_without_an_armature(tmp_path):
    out = tmp_path / "out"
    result = run_cli("simulate", "--current-limit", "2", "--duration", "0.1", "--out", str(out))
    assert result.returncode == 2
    assert "current_limit = 2 A limits an armature's current" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()


def test_a_divergence_from_a_driver_too_weak_names_it(maryland):
    from maryland import DivergenceError
    from maryland.runtime.sim.analysis.diagnosis import diagnose_divergence

    named = r"the driver's torque limit 0\.3 N m is below what it takes to hold the platform"
    with pytest.raises(DivergenceError, match=named):
        _run(maryland, Motor(torque_limit=0.3))

    motor = Motor(armature=ARMATURE, current_limit=0.3)
    settings = RunSettings(short_trajectory(), Controller(paper_gains(maryland.params)), motor)
    assert (
        "the driver's current limit 0.3 A (K_t i = 0.297 N m) is below what it takes to hold"
        in diagnose_divergence(maryland, settings, 0.5)
    )
