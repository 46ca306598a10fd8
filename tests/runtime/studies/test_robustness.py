"""The failure probability of a design (runtime/studies/robustness.py): its interval against
the exact binomial coverage, its count against the sweep's own rows, resuming, Dask, and
bad files refused in one line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from helpers import run_cli
from maryland import RunSpec, load_sweep, simulate
from maryland.runtime.studies.robustness import (
    RobustnessSpec,
    assess,
    wilson_interval,
)
from maryland.runtime.studies.sweep import run_sweep

STUDY = """
[base]
preset = "maryland"
duration = 0.5
mode = "discrete"
rate = 1000.0
noise_std = 1e-4
delay_samples = 1
gains = [10.0, 16.78, 3.0]
derivative_filter = 0.002

[design]
kind = "lhs"
samples = 24
seed = 3

[[factor]]
name = "K_m"
distribution = "uniform"
low = 0.5
high = 1.2

[[factor]]
name = "m_p"
distribution = "uniform"
low = 0.41
high = 0.42

[[criterion]]
metric = "max_position_distance_m"
above = 0.016
"""


@pytest.fixture
def study(tmp_path):
    path = tmp_path / "robust.toml"
    path.write_text(STUDY)
    return path


@pytest.mark.parametrize("n", [20, 100, 400])
def test_the_wilson_interval_covers_as_the_exact_binomial_says(n):
    """Its closed form, and its coverage: the exact probability, over k ~ B(n, p), that the
    interval of k holds p, averaged over p in [0.05, 0.95], is 95 % within a point (the
    score interval's known behaviour; its dips stay above 90 %)."""
    from scipy.stats import binom

    z = 1.959963984540054
    intervals = []
    for k in range(n + 1):
        low, high = wilson_interval(k, n)
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        assert (low, high) == pytest.approx((centre - half, centre + half), abs=1e-12)
        intervals.append((low, high))
    lows, highs = np.array(intervals).T
    coverage = []
    for p in np.linspace(0.05, 0.95, 181):
        holds = (lows <= p) & (p <= highs)
        coverage.append(binom.pmf(np.arange(n + 1), n, p)[holds].sum())
    assert np.mean(coverage) == pytest.approx(0.95, abs=0.01)
    assert min(coverage) > 0.90


def test_the_failures_are_the_rows_past_the_criterion(tmp_path, study):
    result = run_cli("robustness", str(study), "--out", str(tmp_path / "out"))
    assert result.returncode == 0, result.stderr
    record = json.loads((tmp_path / "out" / "robustness.json").read_text())
    table = load_sweep(tmp_path / "out")
    values = table["max_position_distance_m"].to_numpy()
    failing = int(((values > 0.016) | (np.array(table["status"].to_pylist()) != "ok")).sum())
    assert record["variants"] == 24 and record["failures"] == failing and 0 < failing < 24
    low, high = record["ci95"]
    assert low < record["failure_probability"] < high
    worst = [row["max_position_distance_m"] for row in record["worst"]]
    assert worst == sorted(worst, reverse=True) and worst[0] == values.max()
    assert [f["factor"] for f in record["influence"]] == ["K_m", "m_p"]  # the motor decides
    assert (tmp_path / "out" / "robustness.png").stat().st_size > 0
    assert "failure probability" in result.stdout
    # what "above" means, and each worst variant's value against it (before: "['max_...']")
    assert "a variant fails where max_position_distance_m > 0.016 m, or where" in result.stdout
    first = record["worst"][0]
    shown = f"max_position_distance_m = {first['max_position_distance_m']:.4g} > 0.016 m"
    assert f"  variant {first['variant']}: {shown}\n" in result.stdout


SATURATION_STUDY = """
[base]
preset = "maryland"
duration = 3.0

[design]
kind = "lhs"
samples = 12
seed = 1

[[factor]]
name = "voltage_limit"
distribution = "uniform"
low = 0.6
high = 1.6

[[criterion]]
metric = "longest_saturation_s"
above = 0.05
"""


def test_a_voltage_at_its_limit_for_longer_than_a_time_is_a_criterion(tmp_path):
    """The voltage at its limit for longer than 0.05 s: the variants whose longest stretch
    at the limit is longer, each timed as its run alone times it."""
    path = tmp_path / "saturation.toml"
    path.write_text(SATURATION_STUDY)
    spec = RobustnessSpec.from_toml(path)
    folder = run_sweep(spec.sweep, tmp_path / "out", group_size=4)
    table = load_sweep(folder)
    longest = table["longest_saturation_s"].to_numpy()
    result = assess(folder, spec)
    assert result.failures == int((longest > 0.05).sum()) and 0 < result.failures < 12
    run = RunSpec(duration=3.0, voltage_limit=float(table["voltage_limit"][0])).resolve()
    alone = simulate(run.robot, run.settings).metrics.longest_saturation_s
    assert longest[0] == pytest.approx(alone, rel=1e-12)


def test_a_finished_study_resumes_and_a_new_criterion_runs_nothing(tmp_path, study):
    spec = RobustnessSpec.from_toml(study)
    folder = run_sweep(spec.sweep, tmp_path / "out", group_size=8)
    first = assess(folder, spec).record()
    calls = []
    run_sweep(spec.sweep, folder, group_size=8, progress=lambda done, failed: calls.append(done))
    assert calls == []  # every variant was there: no group ran
    assert assess(folder, spec).record() == first
    study.write_text(STUDY.replace("above = 0.016", "above = 0.5"))
    looser = RobustnessSpec.from_toml(study)
    assert looser.sweep.design_hash == spec.sweep.design_hash  # the same rows
    assert assess(folder, looser).failures == 0


def test_a_study_on_dask_is_the_study_here(tmp_path, study):
    distributed = pytest.importorskip("distributed")
    spec = RobustnessSpec.from_toml(study)
    here = assess(run_sweep(spec.sweep, tmp_path / "here", group_size=8), spec).record()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
    ) as cluster:
        folder = run_sweep(spec.sweep, tmp_path / "dask", 8, scheduler=cluster.scheduler_address)
    assert assess(folder, spec).record() == here


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: t.split("[[criterion]]")[0], "no [[criterion]]"),
        (lambda t: t.replace("max_position_distance_m", "max_error_mm"), "names no metric"),
        (
            lambda t: t.replace("max_position_distance_m", "rms_error_rad"),
            "'rms_error_rad' is "
            "metrics.json's list of 3; a sweep's rows hold it per channel: give one of rms_error_1,"
            " rms_error_2, rms_error_3",
        ),
        (lambda t: t.replace("above = 0.016", "above = 0.016\nbelow = 0.001"), "give one of"),
        (lambda t: t.replace("above = 0.016", "above = nan"), "finite number"),
        (lambda t: t.replace("above = 0.016", "over = 0.016"), "unknown key over"),
    ],
    ids=["none", "no-metric", "metrics-json-name", "both", "nan", "unknown"],
)
def test_bad_criteria_are_refused_in_one_line(tmp_path, change, message):
    path = tmp_path / "robust.toml"
    path.write_text(change(STUDY))
    result = run_cli("robustness", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_a_design_with_variants_that_are_no_robot_is_refused_before_any_run(tmp_path):
    """static drawn below coulomb in some variants: counted as failures they made the
    design look worse and led the influence ranking; refused up front, with the count and
    the first variant's own reason."""
    friction = STUDY.replace(
        "[[criterion]]",
        '[[factor]]\nname = "static"\ndistribution = "uniform"\nlow = 0.01\nhigh = 0.03\n\n'
        '[[factor]]\nname = "coulomb"\ndistribution = "uniform"\nlow = 0.015\nhigh = 0.025\n\n'
        "[[criterion]]",
    )
    path = tmp_path / "robust.toml"
    path.write_text(friction)
    result = run_cli("robustness", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip()
    assert len(line.splitlines()) == 1 and " of 24 variants are no run's (variant " in line
    assert "must be >= friction.coulomb" in line and "narrow the factors' ranges" in line
    assert not (tmp_path / "out").exists()
