"""``--dt auto``: RK4's stability limit, smaller steps for stiffer gains, accuracy kept.

Accuracy is held to the adaptive reference (DOP853, rtol 1e-10) on the paper
run: the chosen step's joint angles within the tolerance it was chosen for
(1e-6 rad), and its max tracking error within 1e-6 rad of the reference's.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from helpers import run_cli
from maryland import (
    Controller,
    DivergenceError,
    PIDGains,
    RunSettings,
    Sampling,
    StepLimitError,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.sim.analysis.adaptive_reference import simulate_adaptive
from maryland.runtime.sim.analysis.linearisation import rk4_limit
from maryland.runtime.sim.analysis.step_choice import (
    DEFAULT_STEP_TOLERANCE,
    STABILITY_MARGIN,
    choose_step,
)


def test_rk4_limits_are_the_known_ones():
    """Real axis: h |lambda| = 2.785; imaginary axis: 2 sqrt(2); unstable modes ignored."""
    assert rk4_limit(np.array([-1.0]))[0] == pytest.approx(2.785, abs=1e-3)
    assert rk4_limit(np.array([-100.0, -1.0]))[0] == pytest.approx(0.02785, abs=1e-5)
    assert rk4_limit(np.array([-1e-3 + 10j]))[0] == pytest.approx(2 * np.sqrt(2) / 10, rel=2e-3)
    assert rk4_limit(np.array([0.5, 1e-12, -2.0]))[1] == -2.0


@pytest.fixture(scope="module")
def paper_settings(maryland_params) -> RunSettings:
    return RunSettings(paper_trajectory(), Controller(paper_gains(maryland_params)))


@pytest.fixture(scope="module")
def paper_choice(maryland, paper_settings):
    return choose_step(maryland, paper_settings)


def test_the_paper_gains_get_a_stable_step_with_margin(paper_choice):
    """The paper's loop: fastest eigenvalue about -930 1/s, RK4 stable below 3 ms."""
    assert paper_choice.fastest_eigenvalue.real == pytest.approx(-930, rel=0.05)
    assert paper_choice.stability_limit == pytest.approx(2.99e-3, rel=0.03)
    assert 2e-3 <= paper_choice.dt <= STABILITY_MARGIN * paper_choice.stability_limit
    assert paper_choice.error_estimate <= DEFAULT_STEP_TOLERANCE
    assert paper_choice.grid_note in paper_choice.summary()


def test_stiffer_gains_get_a_smaller_step_never_an_unstable_one(
    maryland, paper_settings, paper_choice
):
    stiff = dataclasses.replace(paper_settings, controller=Controller(PIDGains(10, 40, 30)))
    choice = choose_step(maryland, stiff)
    assert choice.dt < 0.5 * paper_choice.dt
    assert choice.dt <= STABILITY_MARGIN * choice.stability_limit
    simulate(maryland, choice.settings)  # runs: no DivergenceError
    with pytest.raises(StepLimitError, match=r"beyond RK4's stability limit 0\.99"):
        simulate(maryland, dataclasses.replace(stiff, dt=paper_choice.dt))  # unstable here
    run_anyway = dataclasses.replace(stiff, dt=paper_choice.dt, allow_unstable_step=True)
    with pytest.raises(DivergenceError), pytest.warns(RuntimeWarning, match="run as allowed"):
        simulate(maryland, run_anyway)


def test_the_chosen_step_is_as_accurate_as_promised(maryland, paper_settings, paper_choice):
    run = simulate(maryland, paper_choice.settings)
    reference = simulate_adaptive(maryland, paper_settings, run.t, rtol=1e-10, atol=1e-12)
    assert np.abs(reference["theta1"] - run.theta1).max() <= DEFAULT_STEP_TOLERANCE
    worst = np.abs(run.theta_ref - reference["theta1"]).max(axis=0)
    assert np.abs(np.array(run.metrics.max_error_rad) - worst).max() <= 1e-6


def test_a_discrete_controller_gets_a_step_that_divides_its_period(maryland, paper_settings):
    discrete = dataclasses.replace(
        paper_settings, controller=Controller(paper_settings.controller.gains, Sampling(500.0))
    )
    choice = choose_step(maryland, discrete)
    period_steps = (1 / 500.0) / choice.dt
    assert period_steps == pytest.approx(round(period_steps), abs=1e-9) and choice.dt <= 2e-3


def test_cli_dt_auto_says_what_it_chose(tmp_path):
    result = run_cli(
        "simulate", "--dt", "auto", "--duration", "3", "--no-plots", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    line = next(line for line in result.stdout.splitlines() if "dt auto:" in line)
    assert "RK4 stable below" in line and "results" in line
    dt = json.loads((tmp_path / "metrics.json").read_text())["settings"]["dt_s"]
    assert 1.5e-3 <= dt <= 2.5e-3
    bad = run_cli("simulate", "--dt", "quick", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "'quick' is not a step in s (e.g. 0.001) or 'auto'" in bad.stderr
