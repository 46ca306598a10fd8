"""Tuning for the worst case of an uncertainty design (runtime/studies/uncertainty.py,
``tune --uncertainty FILE``): a candidate's score is its worst variant's, as each variant
run alone gives it; its limits hold on every variant; a file that varies what the tuner
chooses, or that is not an uncertainty, is refused in one line."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from helpers import run_cli
from maryland import ParameterError, RunSpec, simulate
from maryland.runtime.sim.execution.noise import variant_seeds
from maryland.runtime.studies.gain_descent import descend_gains
from maryland.runtime.studies.tuning_constraints import TuningConstraints, least_margins
from maryland.runtime.studies.uncertainty import Uncertainty
from maryland.runtime.studies.weight_search import search_weights

REAL = {
    "mode": "discrete", "rate": 1000.0, "encoder_counts": 2**14, "noise_std": 1e-4,
    "delay_samples": 1, "derivative_filter": 0.002, "voltage_limit": 24.0, "duration": 6.0,
    "gains": (10.0, 16.78, 3.0),
}  # fmt: skip
DESIGN = {
    "design": {"kind": "lhs", "samples": 4, "seed": 3},
    "factor": [
        {"name": "m_p", "distribution": "uniform", "low": 0.35, "high": 0.55},
        {"name": "K_m", "distribution": "uniform", "low": 0.8, "high": 1.2},
    ],
}
FILE = """[design]
kind = "lhs"
samples = 4
seed = 3
[[factor]]
name = "m_p"
distribution = "uniform"
low = 0.35
high = 0.55
"""


@pytest.fixture(scope="module")
def real():
    return RunSpec(**REAL).resolve()


@pytest.fixture(scope="module")
def uncertainty(real):
    return Uncertainty.from_mapping(DESIGN, real.robot, real.settings)


def _alone(real, uncertainty, gains):
    """Each variant's robot and run with ``gains``, and its run's metrics, one at a time."""
    run = dataclasses.replace(
        real.settings, controller=dataclasses.replace(real.settings.controller, gains=gains)
    )
    return [(robot, s, simulate(robot, s).metrics) for robot, s in uncertainty.cases(run)]


def test_the_variants_are_the_designs_rows_each_with_its_own_noise(real, uncertainty):
    assert len(uncertainty) == 4
    rows = uncertainty.design.table()
    for v, (robot, settings) in enumerate(uncertainty.cases(real.settings)):
        assert robot.params.m_p == rows[v, 0] and settings.motor.K_m == rows[v, 1]
        assert settings.seed == variant_seeds(real.settings.seed, np.array([v]))[0]
        assert settings.controller.gains == real.settings.controller.gains
    stacked = uncertainty.with_gains([real.settings.controller.gains] * 3)
    assert len(stacked) == 12 and (stacked.seeds[4:8] == uncertainty.table.seeds).all()


def test_the_search_scores_the_worst_variant_and_checks_every_one(real, uncertainty):
    """The winner's worst-case RMS is the largest of its variants' run alone (lanes vs the
    scalar run: 1e-9), and its disk margin the least of theirs."""
    limits = TuningConstraints(min_disk_margin=0.5, points=6)
    result = search_weights(real.robot.params, real.settings, candidates=12, rounds=1,
                            constraints=limits, uncertainty=uncertainty)  # fmt: skip
    cases = _alone(real, uncertainty, result.best.gains)
    worst = max(metrics.worst_rms_error_rad for _, _, metrics in cases)
    assert result.best_rms == pytest.approx(worst, rel=1e-9)
    assert result.best_check is not None
    disks = [least_margins(robot, s, 6)[0] for robot, s, _ in cases]
    assert result.best_check.disk_margin == pytest.approx(min(disks), rel=1e-12)
    assert min(disks) >= 0.5


def test_the_descent_follows_the_worst_variant(real, uncertainty):
    result = descend_gains(real.robot, real.settings, max_runs=4, uncertainty=uncertainty)
    cases = _alone(real, uncertainty, result.start)
    errors = [np.sqrt(np.mean(np.square(metrics.rms_error_rad))) for _, _, metrics in cases]
    assert result.start_cost == pytest.approx(max(errors), rel=1e-6)  # the run cost: all limbs
    assert result.best_cost <= result.start_cost


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"factor": [{"name": "K_p", "distribution": "uniform", "low": 1, "high": 2}]},
         "factor 'K_p' is what the tuner chooses"),
        ({"factor": [{"name": "Q1", "distribution": "uniform", "low": 1, "high": 2}]},
         "factor 'Q1' is what the tuner chooses"),
        ({"factor": [{"name": "mass", "distribution": "uniform", "low": 1, "high": 2}]},
         "factor 'mass' is not one a design varies; valid: a, b"),
        ({"base": {}}, "unknown table base; an uncertainty has design and factor tables"),
    ],
)  # fmt: skip
def test_a_file_that_is_not_an_uncertainty_is_refused(real, change, message):
    with pytest.raises(ParameterError, match=message.replace("(", r"\(")):
        Uncertainty.from_mapping({**DESIGN, **change}, real.robot, real.settings)


def test_a_continuous_run_cannot_vary_the_sampled_controllers_settings():
    run = RunSpec(duration=1.0).resolve()
    design = {**DESIGN, "factor": [{"name": "delay_samples", "values": [0, 1]}]}
    design["design"] = {"kind": "grid"}
    with pytest.raises(ParameterError, match="delay_samples"):
        Uncertainty.from_mapping(design, run.robot, run.settings)


def test_cli_a_bad_uncertainty_file_is_one_line_naming_it(tmp_path):
    path = tmp_path / "u.toml"
    path.write_text(FILE.replace("m_p", "K_d"))
    result = run_cli("tune", "--uncertainty", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.strip() == (
        f"maryland: error: {path}: factor 'K_d' is what the tuner chooses; an uncertainty "
        "varies the robot and the run (masses, friction, K_m, delay_samples, ...)"
    )
    assert not (tmp_path / "out").exists()
