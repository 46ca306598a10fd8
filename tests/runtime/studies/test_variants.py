"""Batches of closed-loop runs: single-run numbers, failures reported, traces on request."""

from __future__ import annotations

import dataclasses

import pytest

from maryland import (
    Controller,
    DivergenceError,
    Params,
    PIDGains,
    Robot,
    RunSettings,
    Sampling,
    Variant,
    paper_gains,
    simulate,
    simulate_batch,
)
from maryland.runtime.sim.setup.trajectory import Scaled, Sequence, hold, line


@pytest.fixture(scope="module")
def short_trajectory() -> Sequence:
    return Sequence([hold([0, 0, 0.3], 0.2), line([0, 0, 0.3], [0.03, 0.02, 0.27], 0.8)])


@pytest.fixture(scope="module")
def gains(maryland_params) -> PIDGains:
    return paper_gains(maryland_params)


@pytest.fixture(scope="module")
def settings(short_trajectory, gains) -> RunSettings:
    return RunSettings(short_trajectory, Controller(gains))


def test_each_variant_equals_its_single_run(maryland_params, settings, gains):
    variants = [
        Variant(maryland_params),
        Variant(maryland_params.replace(m_p=0.5)),
        Variant(maryland_params, gains=PIDGains(20.0, 40.0, 12.0)),
        Variant(maryland_params.replace(d=0.0, e=0.0), initial_offset=(0.0, 0.0, -0.005)),
    ]
    outcomes = simulate_batch(variants, settings, group_size=3, keep=[1, 3])
    assert [o.ok for o in outcomes] == [True] * 4
    for variant, outcome in zip(variants, outcomes, strict=True):
        controller = Controller(variant.gains or gains)
        single = simulate(
            Robot(variant.params), dataclasses.replace(settings, controller=controller)
        )
        if variant.initial_offset != (0.0, 0.0, 0.0):
            assert outcome.result is not None
            assert outcome.result.p[0] == pytest.approx([0.0, 0.0, 0.295])
            continue
        assert outcome.metrics.rms_error_rad == pytest.approx(
            single.metrics.rms_error_rad, abs=1e-15
        )
    kept = outcomes[1].result
    assert kept is not None and outcomes[0].result is None
    assert kept.theta1.shape == (1001, 3) and kept.params == variants[1].params
    assert outcomes[1].metrics == kept.metrics


def test_failed_variants_are_reported_and_do_not_stop_the_batch(maryland_params, settings):
    short_links = maryland_params.replace(b=0.06, d=0.01, e=0.01)  # cannot reach z = 0.3 m
    variants = [Variant(short_links), Variant(maryland_params)]
    outcomes = simulate_batch(variants, settings)
    assert not outcomes[0].ok and "leaves the workspace at t = 0.0000 s" in outcomes[0].failure
    assert outcomes[1].ok and outcomes[1].metrics is not None


def test_diverging_variants_fail_alone_with_the_single_runs_message(maryland, settings, gains):
    slow = dataclasses.replace(settings, controller=Controller(gains, sampling=Sampling(rate=100)))
    # At 100 Hz the paper's K_d (fast pole -506 1/s) is unstable; K_d = 1 (pole ~ -50 1/s) is not.
    soft = PIDGains(gains.K_i, gains.K_p, 1.0)
    variants = [Variant(maryland.params), Variant(maryland.params, gains=soft)]
    outcomes = simulate_batch(variants, slow)
    assert outcomes[0].failure is not None and outcomes[0].failure.startswith("diverged at t = ")
    assert outcomes[1].ok, outcomes[1].failure
    with pytest.raises(DivergenceError) as single:
        simulate(maryland, slow)
    when = outcomes[0].failure.split(" (")[0]  # "diverged at t = ... s": the same time alone
    assert str(single.value).startswith(f"the simulation {when} (non-finite state): likely cause")


def test_trajectory_scaling_scales_the_excursion(maryland_params, short_trajectory, settings):
    outcomes = simulate_batch(
        [Variant(maryland_params, trajectory_scale=s) for s in (0.5, 1.0)], settings, keep=[0]
    )
    halved = dataclasses.replace(settings, trajectory=Scaled(short_trajectory, 0.5))
    half = simulate(Robot(maryland_params), halved)
    assert outcomes[0].metrics.rms_error_rad == pytest.approx(half.metrics.rms_error_rad, abs=1e-15)
    assert outcomes[0].result.p[-1] == pytest.approx([0.015, 0.01, 0.275], abs=2e-3)
    assert outcomes[0].metrics.worst_rms_error_rad < outcomes[1].metrics.worst_rms_error_rad


def test_a_variant_without_masses_fails_alone(maryland_params, settings):
    no_masses = Params(**{k: getattr(maryland_params, k) for k in ("a", "b", "d", "e", "r", "h")})
    outcomes = simulate_batch([Variant(maryland_params), Variant(no_masses)], settings)
    assert outcomes[0].ok
    assert not outcomes[1].ok and "has no masses" in outcomes[1].failure
