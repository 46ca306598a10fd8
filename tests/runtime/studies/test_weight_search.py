"""The LQR-weight search improves on the paper's weights where better ones are known."""

from __future__ import annotations

import json
import shlex

import pytest

from helpers import run_cli
from maryland import Controller, DivergenceError, RunSettings, paper_gains, simulate
from maryland.runtime.sim.setup.trajectory import Sequence, hold, line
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


def test_a_voltage_limit_bounds_what_stiffness_can_buy(maryland, trajectory):
    free = tune(maryland.params, trajectory, candidates=8, rounds=1, seed=2)
    limited = tune(maryland.params, trajectory, voltage_limit=0.9, candidates=8, rounds=1, seed=2)
    assert limited.best_rms >= free.best_rms
    assert limited.best_max_voltage <= 0.9 + 1e-12
    rerun = simulate(  # the winner's max |V| is its run's, rerun alone
        maryland,
        RunSettings(trajectory, Controller(limited.best.gains, voltage_limit=0.9)),
    )
    assert limited.best_max_voltage == pytest.approx(rerun.metrics.max_abs_voltage_V, rel=1e-9)


def test_failed_candidates_are_listed_with_their_likely_cause(maryland_params, trajectory):
    """Q3 = 1e4, R = 1e-3: K_d so large that RK4 at 1 ms is unstable; every candidate is
    refused before it runs."""
    stiff = ((0.0, 0.0), (0.0, 0.0), (4.0, 4.0), (-3.0, -3.0))
    result = tune(maryland_params, trajectory, candidates=3, rounds=1, bounds=stiff)
    assert result.failed == 3 and result.best.R == pytest.approx(0.01)  # the paper's kept
    for failure in result.failures:
        assert failure.Q == pytest.approx((1.0, 1.0, 1e4)) and failure.R == pytest.approx(1e-3)
        assert "dt = 1 ms is beyond RK4's stability limit 0.02" in failure.reason


def test_a_search_where_nothing_runs_says_so(maryland_params, trajectory):
    with pytest.raises(
        DivergenceError,
        match=r"none of the 3 candidates .* paper's weights: the simulation diverged",
    ):
        tune(maryland_params, trajectory, voltage_limit=0.3, candidates=2, rounds=1)


def test_cli_tune_prints_weights_gains_and_improvement(tmp_path):
    result = run_cli(
        "tune", "--duration", "1.0", "--candidates", "6", "--rounds", "1", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    assert "best Q = diag(" in result.stdout and "x better" in result.stdout
    assert "max |V| of the best run " in result.stdout
    assert (tmp_path / "tune_comparison.png").stat().st_size > 1000
    command = result.stdout.split("run it: ")[1].splitlines()[0]
    assert command.startswith("maryland simulate --gains ") and "--voltage-limit 24.0" in command
    words = shlex.split(command)[1:]
    rerun = run_cli(*words, "--no-plots", "--out", str(tmp_path / "rerun"))
    assert rerun.returncode == 0, rerun.stderr
    best_rms = float(result.stdout.split("worst-limb RMS error ")[1].split(" rad")[0])
    metrics = json.loads((tmp_path / "rerun" / "metrics.json").read_text())
    assert max(metrics["rms_error_rad"]) == pytest.approx(best_rms, rel=1e-3)
