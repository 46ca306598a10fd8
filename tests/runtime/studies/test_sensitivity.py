"""Sensitivities: the 1 % effects predict what a 1 % change of the robot does."""

from __future__ import annotations

import pytest

from helpers import cost_from_metrics, run_cli, short_trajectory
from maryland import Controller, Params, RunSettings, paper_gains
from maryland.runtime.model.params import PARAM_NAMES
from maryland.runtime.studies.sensitivity import SENSITIVITY_PARAMETERS, parameter_sensitivity


@pytest.fixture(scope="module")
def settings(maryland_params) -> RunSettings:
    return RunSettings(short_trajectory(), Controller(paper_gains(maryland_params)))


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
    assert value == pytest.approx(cost_from_metrics(maryland, settings, maryland.params), rel=1e-12)


@pytest.mark.parametrize(
    ("name", "tolerance"), [("m_p", 1e-6), ("I_m", 1e-6), ("a_2", 5e-3)]
)  # fmt: skip
def test_a_one_percent_change_moves_the_cost_as_predicted(maryland, settings, name, tolerance):
    """The central difference of +-1 % changes, whose error is third order, against the
    effect: measured 1.6e-8 (m_p), 7e-10 (I_m) and 9.5e-4 relative (a_2, limb 2's input link
    alone, whose cost is curved: its one-sided difference is 7 % off). The +1 % change alone
    for m_p within 1e-4 (its second-order term, measured 2.5e-5)."""
    value, rows = parameter_sensitivity(maryland, settings)
    (row,) = [r for r in rows if r.name == name]

    def moved(factor: float) -> float:
        vector = maryland.params.vector()
        vector[PARAM_NAMES.index(name)] *= factor
        return cost_from_metrics(maryland, settings, Params.from_vector(vector)) - value

    up, down = moved(1.01), moved(0.99)
    assert (up - down) / 2 == pytest.approx(row.effect, rel=tolerance)
    if name == "m_p":
        assert up == pytest.approx(row.effect, rel=1e-4)


def test_a_robot_with_friction_gets_a_row_per_entry_and_joint(maryland, settings):
    from maryland import Robot
    from maryland.runtime.model.params import FRICTION_NAMES, Friction

    rough = Robot(maryland.params.replace(friction=Friction(coulomb=0.02, viscous=0.003)))
    _, rows = parameter_sensitivity(rough, settings)
    by_name = {row.name: row for row in rows}
    assert set(FRICTION_NAMES) <= set(by_name)
    assert by_name["coulomb_2"].value == 0.02 and by_name["coulomb_2"].unit == "N m"
    assert by_name["coulomb_2"].effect == pytest.approx(
        by_name["coulomb_2"].derivative * 0.01 * 0.02, rel=1e-12
    )


def test_cli_sensitivity_prints_the_table_and_draws_it(tmp_path):
    result = run_cli("sensitivity", "--duration", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "exact reverse-mode gradient" in result.stdout
    assert "+1% moves the cost by" in result.stdout and "- (value 0)" in result.stdout
    assert (tmp_path / "sensitivity.png").stat().st_size > 10_000
    bad = run_cli("sensitivity", "--cost", "mean")
    assert bad.returncode == 2 and "invalid choice: 'mean'" in bad.stderr
