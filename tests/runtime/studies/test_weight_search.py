"""The LQR-weight search improves on the paper's weights where better ones are known."""

from __future__ import annotations

import pytest

from helpers import run_cli
from maryland import Controller, RunSettings, paper_gains
from maryland.runtime.sim.trajectory import Sequence, hold, line
from maryland.runtime.studies.weight_search import search_weights


def tune(params, trajectory, voltage_limit=float("inf"), **kwargs):
    """The weight search along ``trajectory`` from the paper's gains, under ``voltage_limit``."""
    controller = Controller(paper_gains(params), voltage_limit=voltage_limit)
    return search_weights(params, RunSettings(trajectory, controller), **kwargs)


@pytest.fixture(scope="module")
def trajectory() -> Sequence:
    return Sequence([hold([0, 0, 0.3], 0.2), line([0, 0, 0.3], [0.03, 0.02, 0.25], 1.0)])


def test_tuner_beats_the_paper_weights_when_stiffer_gains_are_known_better(
    maryland_params, trajectory
):
    """Without saturation, a larger error weight (stiffer PID) tracks better: the
    search must find weights far better than Q = I, R = 0.01, and stiffer gains."""
    result = tune(maryland_params, trajectory, candidates=12, rounds=2, seed=1)
    assert result.improvement > 5
    assert result.best.gains.K_p > 5 * result.paper.gains.K_p
    assert result.step_converged
    again = tune(maryland_params, trajectory, candidates=12, rounds=2, seed=1)
    assert again.best_rms == result.best_rms  # reproducible from the seed


def test_a_voltage_limit_bounds_what_stiffness_can_buy(maryland_params, trajectory):
    free = tune(maryland_params, trajectory, candidates=8, rounds=1, seed=2)
    limited = tune(maryland_params, trajectory, voltage_limit=0.9, candidates=8, rounds=1, seed=2)
    assert limited.best_rms >= free.best_rms


def test_cli_tune_prints_weights_gains_and_improvement(tmp_path):
    result = run_cli(
        "tune", "--duration", "1.0", "--candidates", "6", "--rounds", "1", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    assert "best Q = diag(" in result.stdout and "x better" in result.stdout
    assert (tmp_path / "tune_comparison.png").stat().st_size > 1000
