"""Gradient descent on the gains: it improves on its start, keeps its best, says how it ended."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from helpers import run_cli, short_trajectory
from maryland import (
    Controller,
    DivergenceError,
    ParameterError,
    PIDGains,
    RunSettings,
    SingleLinkModel,
    lqr_pid,
    paper_gains,
)
from maryland.runtime.sim.analysis.gradients import run_cost
from maryland.runtime.sim.analysis.step_check import step_limit
from maryland.runtime.studies.gain_descent import descend_gains, descend_weights
from maryland.runtime.studies.weight_search import DEFAULT_BOUNDS


@pytest.fixture(scope="module")
def settings(maryland_params) -> RunSettings:
    return RunSettings(
        short_trajectory(), Controller(paper_gains(maryland_params), voltage_limit=24.0)
    )


def test_the_descent_improves_and_its_best_is_what_it_reports(maryland, settings):
    result = descend_gains(maryland, settings, max_runs=12)
    assert result.runs <= 12
    assert result.best_cost < 0.3 * result.start_cost  # stiffer gains track far better
    rerun = dataclasses.replace(
        settings, controller=dataclasses.replace(settings.controller, gains=result.best)
    )
    # as stiff as the step allows, not beyond: unchecked, the descent's best had a limit of
    # 0.65 ms at dt = 1 ms and an error 11 times below the start's, none of it real
    assert result.beyond_step > 0 and step_limit(maryland, rerun).limit > settings.dt
    assert run_cost(maryland, rerun).value == pytest.approx(result.best_cost, rel=1e-12)
    assert result.start == settings.controller.gains and result.message


def test_a_descent_cut_short_keeps_its_best_and_says_so(maryland, settings):
    result = descend_gains(maryland, settings, max_runs=2)
    assert not result.converged and result.best_cost <= result.start_cost
    assert result.message  # the optimiser's own status


def test_bad_starts_are_refused(maryland, settings):
    with pytest.raises(
        ParameterError, match=r"max_runs \(--max-runs\) = 1: it must be a whole number >= 2"
    ):
        descend_gains(maryland, settings, max_runs=1)
    zero = dataclasses.replace(settings, controller=Controller(PIDGains(0.0, 10.0, 1.0)))
    with pytest.raises(ParameterError, match=r"must all be > 0 \(the search is in log K\)"):
        descend_gains(maryland, zero)
    weak = dataclasses.replace(
        settings, controller=dataclasses.replace(settings.controller, voltage_limit=0.3)
    )
    with pytest.raises(DivergenceError, match=r"no gradient"):
        descend_gains(maryland, weak)


def test_cli_tune_by_gradient(tmp_path):
    result = run_cli(
        "tune", "--method", "gradient", "--duration", "1.0", "--max-runs", "8",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "the gains by L-BFGS-B with exact gradients" in result.stdout
    assert "optimiser " in result.stdout and "run it: maryland simulate" in result.stdout
    assert (tmp_path / "tune_comparison.png").exists()


def test_the_descent_over_the_weights_improves_on_the_papers(maryland, settings):
    result = descend_weights(maryland, settings, max_runs=8)
    assert result.best_weights is not None and result.best_cost < result.start_cost
    low, high = (10.0 ** np.array(bound) for bound in zip(*DEFAULT_BOUNDS, strict=True))
    assert (low <= np.array(result.best_weights)).all()
    assert (np.array(result.best_weights) <= high * (1 + 1e-12)).all()
    Q1, Q2, Q3, R = result.best_weights
    model = SingleLinkModel.from_params(maryland.params)
    assert result.best == lqr_pid(model, [Q1, Q2, Q3], R).gains  # the weights' own design
