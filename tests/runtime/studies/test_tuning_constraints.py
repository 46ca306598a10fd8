"""Tuning within design limits (runtime/studies/tuning_constraints.py, ``tune --min-disk-margin
..``): on the real robot (friction, 14-bit encoders, noise, one sample of delay) the winner
meets every limit, measured again here by the margins and a run of its own; the candidates
listed as rejected do miss the limit they name; limits nothing meets are refused."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from helpers import run_cli
from maryland import (
    InfeasibleError,
    ParameterError,
    PIDGains,
    RunSpec,
    SingleLinkModel,
    lqr_pid,
    simulate,
)
from maryland.runtime.sim.analysis.margins import margins
from maryland.runtime.studies.gain_descent import GAIN_LOG10_BOUNDS, descend_gains
from maryland.runtime.studies.tuning_constraints import TuningConstraints, least_margins
from maryland.runtime.studies.weight_search import (
    AT_BOUND_DECADES,
    DEFAULT_BOUNDS,
    search_weights,
)

FRICTION = Path(__file__).resolve().parents[3] / "scripts" / "maryland-friction.toml"
#: The real robot's controller: 1 kHz, 14-bit encoders, noise, one sample of delay.
REAL = {
    "params": FRICTION, "mode": "discrete", "rate": 1000.0, "encoder_counts": 2**14,
    "noise_std": 1e-4, "delay_samples": 1, "derivative_filter": 0.002, "voltage_limit": 24.0,
}  # fmt: skip
REAL_OPTIONS = (
    "--params", str(FRICTION), "--mode", "discrete", "--rate", "1000", "--encoder-counts",
    "16384", "--noise-std", "1e-4", "--delay-samples", "1", "--derivative-filter", "0.002",
)  # fmt: skip
SOFT = (10.0, 16.78, 3.0)  # V s/rad, V/rad, V s/rad: the README's real-robot gains
POINTS = 10  # poses the margins are taken at in the quicker tests


@pytest.fixture(scope="module")
def real():
    return RunSpec(**REAL, gains=SOFT).resolve()


def _with(run, gains: PIDGains):
    controller = dataclasses.replace(run.settings.controller, gains=gains)
    return dataclasses.replace(run.settings, controller=controller)


def test_cli_tune_with_a_disk_margin_returns_interior_gains_that_meet_it(tmp_path):
    """The issue's check: the realistic effects, a disk margin of at least 0.5; the weights
    inside the box, the margins.json written beside the comparison meets the limit."""
    result = run_cli("tune", *REAL_OPTIONS, "--min-disk-margin", "0.5", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "limits: disk margin >= 0.5" in result.stdout
    assert "at the search box's edge" not in result.stdout
    best = result.stdout.split("best Q = diag(")[1].splitlines()[0]
    Q, R = best.split("), R = ")
    logs = np.log10([*(float(v) for v in Q.split(", ")), float(R)])
    low, high = np.array(DEFAULT_BOUNDS).T
    assert (logs > low + AT_BOUND_DECADES).all() and (logs < high - AT_BOUND_DECADES).all()
    record = json.loads((tmp_path / "margins.json").read_text())
    assert len(record["poses"]) == 20
    assert record["minimum"]["disk_margin"] >= 0.5
    assert all(loop["disk_margin"] >= 0.5 for pose in record["poses"] for loop in pose["loops"])
    assert (tmp_path / "margins.png").stat().st_size > 1000


def test_the_descent_stops_at_the_disk_margin_it_would_cross_without_it(real):
    """Unconstrained, the gradient descent runs the real robot's loop towards the edge of
    stability; limited, its best meets the limit and each point it lists as rejected does
    miss it (its margins computed again here)."""
    free = descend_gains(real.robot, real.settings, max_runs=12)
    free_disk, _ = least_margins(real.robot, _with(real, free.best), POINTS)
    limits = TuningConstraints(min_disk_margin=0.5, points=POINTS)
    bound = descend_gains(real.robot, real.settings, max_runs=12, constraints=limits)
    assert free_disk < 0.5  # the limit binds
    assert bound.best_check is not None and bound.best_check.ok
    disk, _ = least_margins(real.robot, _with(real, bound.best), POINTS)
    assert disk == pytest.approx(bound.best_check.disk_margin, rel=1e-12) and disk >= 0.5
    assert bound.best_cost > free.best_cost  # the margin costs tracking
    logs = np.log10(bound.best.as_array())
    assert (logs > GAIN_LOG10_BOUNDS[0] + AT_BOUND_DECADES).all()
    assert (logs < GAIN_LOG10_BOUNDS[1] - AT_BOUND_DECADES).all()
    assert bound.rejected
    gains, why = bound.rejected[0]
    assert why.startswith("disk margin ") and why.endswith(" < 0.5")
    assert least_margins(real.robot, _with(real, gains), POINTS)[0] < 0.5


def test_the_search_meets_each_limit_as_measured_again(real):
    """A disk margin above the unconstrained winner's, a delay margin and a chatter limit
    on the Latin hypercube: the winner's margins (the full report) and its run (chatter)
    meet them; the rejected candidates are named with the limit they miss."""
    params, settings = real.robot.params, real.settings
    free = search_weights(params, settings, candidates=16, rounds=1)
    limits = TuningConstraints(
        min_disk_margin=0.7, min_delay_margin_s=3e-3, max_chatter_V=0.25, points=POINTS
    )
    bound = search_weights(params, settings, candidates=16, rounds=1, constraints=limits)
    assert bound.best_rms > free.best_rms and bound.rejected
    assert all(c.reason.startswith("misses ") for c in bound.rejected)
    for gains, rejected in [(bound.best.gains, None)] + [
        (lqr_pid(SingleLinkModel.from_params(params), Q=c.Q, R=c.R).gains, c.reason)
        for c in bound.rejected[:2]
    ]:
        tuned = _with(real, gains)
        report = margins(real.robot, tuned, points=POINTS)
        delays = [m.delay_margin_s for pose in report.poses for m in pose.loops]
        measured = {
            "disk margin": report.minimum()["disk_margin"] < 0.7,
            "delay margin": min(*delays, *(p.common_delay_margin_s for p in report.poses)) < 3e-3,
            "chatter": max(simulate(real.robot, tuned).metrics.rms_voltage_change_V) > 0.25,
        }
        named = {limit: rejected is not None and limit in rejected for limit in measured}
        assert named == measured  # the winner misses none; each reject what it names


def test_limits_nothing_meets_are_refused_naming_the_nearest_miss(real):
    limits = TuningConstraints(min_disk_margin=1.99, points=4)
    with pytest.raises(InfeasibleError, match=r"meets disk margin >= 1\.99: the nearest disk "):
        search_weights(real.robot.params, real.settings, candidates=4, rounds=1,
                       constraints=limits)  # fmt: skip


@pytest.mark.parametrize(
    ("limits", "message"),
    [
        ({"min_disk_margin": 2.5}, "min_disk_margin (--min-disk-margin) = 2.5: it must be "
         "above 0 and below 2"),
        ({"min_disk_margin": 0.0}, "above 0 and below 2"),
        ({"min_delay_margin_s": -1e-3}, "min_delay_margin_s (--min-delay-margin) = -0.001 s"),
        ({"max_chatter_V": math.inf}, "max_chatter_V (--max-chatter) = inf V: it must be > 0"),
        ({"max_chatter_V": math.nan}, "max_chatter_V (--max-chatter) = nan V"),
        ({"points": 0}, "points (--points) = 0: the poses along the trajectory, >= 1"),
    ],
)  # fmt: skip
def test_bad_limits_are_refused_by_name(limits, message):
    with pytest.raises(ParameterError) as caught:
        TuningConstraints(**limits)
    assert message in str(caught.value)


def test_a_disk_margin_prints_with_the_digits_that_tell_it_from_its_limit():
    """1.0004 printed "1" beside a limit of 1 (before: .3g); 0 is an unstable frozen loop
    and says so (before: "misses disk margin 0")."""
    from maryland.runtime.studies.tuning_constraints import disk_margin_text

    assert disk_margin_text(1.0004) == "1.0004" and disk_margin_text(0.557) == "0.557"
    assert disk_margin_text(0.0) == "0 (the frozen loop is unstable at a pose)"
