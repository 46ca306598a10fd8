"""Tuning for the worst case of an uncertainty design (runtime/studies/uncertainty.py,
``tune --uncertainty FILE``): a candidate's score is its worst variant's, as each variant
run alone gives it; its limits hold on every variant; its winner beats the nominal search's
on the worst variant, each run alone; a file that varies what the tuner chooses, or that is
not an uncertainty, is refused in one line."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import run_cli
from maryland import DivergenceError, ParameterError, RunSpec, simulate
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


#: Where the worst case changes the winner: the real run over 1 s, and variants a stiff design
#: loses on, the loop's delay (the real controller's one sample, or three) with the payload
#: at either end of its tolerance. Without the delay (payload and K_m alone) the stiffest
#: gains track best on every variant and both searches pick them; a disk-margin limit on
#: every variant only makes the worst-case winner track worse.
DELAYS, PAYLOADS = (1, 3), (0.35, 0.55)
DELAYED = {
    "design": {"kind": "grid"},
    "factor": [
        {"name": "delay_samples", "values": list(DELAYS)},
        {"name": "m_p", "values": list(PAYLOADS)},
    ],
}
#: The worst-case winner's worst variant is at most this fraction of the nominal winner's
#: (3.3e-3 and 2.4e-2 rad: a seventh); the nominal winner's error on the nominal robot at
#: most this fraction of the worst-case winner's there (9.4e-4 and 2.9e-3 rad: a third).
WORST_CASE_MARGIN, NOMINAL_MARGIN = 1 / 3, 1 / 2


def _score_alone(params, gains, delay_samples=1, m_p=None):
    """The worst limb's RMS joint error, rad, of one run alone (inf if it diverges): the
    variant made here from the run's options and the parameters, scored from its own
    metrics (not the tuner's variants or its score)."""
    options = {**REAL, "duration": 1.0, "delay_samples": delay_samples,
               "gains": tuple(gains.as_array().tolist())}  # fmt: skip
    if m_p is not None:
        params = dataclasses.replace(params, m_p=m_p)
    run = RunSpec(**options).resolve(params)
    try:
        return max(simulate(run.robot, run.settings).metrics.rms_error_rad)
    except DivergenceError:
        return math.inf


def test_the_worst_case_winner_beats_the_nominal_one_on_its_worst_variant():
    """The nominal search picks the stiffest tracking on the nominal robot, which rings with
    three samples of delay; the worst-case search gives up nominal tracking for a design
    that holds on every variant. Each winner is then run on every variant alone."""
    short = RunSpec(**{**REAL, "duration": 1.0}).resolve()
    params = short.robot.params
    uncertainty = Uncertainty.from_mapping(DELAYED, short.robot, short.settings)
    assert len(uncertainty) == len(DELAYS) * len(PAYLOADS)
    search = {"candidates": 24, "rounds": 2}
    winners = {
        "nominal": search_weights(params, short.settings, **search).best.gains,
        "worst case": search_weights(
            params, short.settings, uncertainty=uncertainty, **search
        ).best.gains,
    }
    worst = {
        name: max(_score_alone(params, gains, d, m) for d in DELAYS for m in PAYLOADS)
        for name, gains in winners.items()
    }
    nominal = {name: _score_alone(params, gains) for name, gains in winners.items()}
    assert worst["worst case"] <= WORST_CASE_MARGIN * worst["nominal"], (winners, worst)
    assert nominal["nominal"] <= NOMINAL_MARGIN * nominal["worst case"], (winners, nominal)
