"""Sensitivities: the 1 % effects predict what a 1 % change of the robot does."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import run_cli
from maryland import Controller, RunSettings, paper_gains
from maryland.runtime.sim.executor import execute
from maryland.runtime.sim.metrics import RUN_METRICS
from maryland.runtime.sim.run_inputs import prepare_run, reference_inputs
from maryland.runtime.sim.trajectory import Sequence, hold, line
from maryland.runtime.studies.sensitivity import SENSITIVITY_PARAMETERS, parameter_sensitivity


@pytest.fixture(scope="module")
def settings(maryland_params) -> RunSettings:
    trajectory = Sequence([hold([0, 0, 0.3], 0.2), line([0, 0, 0.3], [0.03, 0.02, 0.26], 0.8)])
    return RunSettings(trajectory, Controller(paper_gains(maryland_params)))


def _rms(robot, settings, params) -> float:
    output = execute(prepare_run(reference_inputs(robot, settings), params, settings), lanes=1)
    row = dict(zip(RUN_METRICS, output.metrics[0], strict=True))
    return float(np.sqrt(np.mean([row[f"rms_error_{i}"] ** 2 for i in (1, 2, 3)])))


def test_the_effects_are_scaled_derivatives_largest_first(maryland, settings):
    value, rows = parameter_sensitivity(maryland, settings)
    names = [row.name for row in rows]
    assert sorted(names) == sorted([*SENSITIVITY_PARAMETERS, "K_i", "K_p", "K_d"])
    effects = [abs(row.effect) for row in rows if row.effect is not None]
    assert effects == sorted(effects, reverse=True)
    for row in rows:
        if row.value == 0:
            assert row.effect is None  # s and f: no 1 % change of 0
        else:
            assert row.effect == pytest.approx(row.derivative * 0.01 * row.value, rel=1e-12)
    assert value == pytest.approx(_rms(maryland, settings, maryland.params), rel=1e-12)


@pytest.mark.parametrize(("name", "tolerance"), [("m_p", 0.05), ("a", 0.1)])
def test_a_one_percent_change_moves_the_cost_as_predicted(maryland, settings, name, tolerance):
    """To first order: the second-order term is 6 % of the effect for a here, 1 % for m_p."""
    value, rows = parameter_sensitivity(maryland, settings)
    (row,) = [r for r in rows if r.name == name]
    changed = maryland.params.replace(**{name: 1.01 * getattr(maryland.params, name)})
    actual = _rms(maryland, settings, changed) - value
    assert actual == pytest.approx(row.effect, rel=tolerance)


def test_cli_sensitivity_prints_the_table_and_draws_it(tmp_path):
    result = run_cli("sensitivity", "--duration", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "exact reverse-mode gradient" in result.stdout
    assert "+1% moves the cost by" in result.stdout and "- (value 0)" in result.stdout
    assert (tmp_path / "sensitivity.png").stat().st_size > 10_000
    bad = run_cli("sensitivity", "--cost", "mean")
    assert bad.returncode == 2 and "invalid choice: 'mean'" in bad.stderr
