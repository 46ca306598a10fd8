"""Batches of closed-loop runs: single-run numbers, failures reported, traces on request."""

from __future__ import annotations

import pytest

from maryland import Robot
from maryland.runtime.batch import Variant, simulate_batch
from maryland.runtime.simulate import Controller, simulate
from maryland.runtime.trajectory import Sequence, hold, line
from maryland.runtime.tuning import PIDGains, SingleLinkModel, lqr_pid


@pytest.fixture(scope="module")
def short_trajectory() -> Sequence:
    return Sequence([hold([0, 0, 0.3], 0.2), line([0, 0, 0.3], [0.03, 0.02, 0.27], 0.8)])


@pytest.fixture(scope="module")
def gains(maryland_params) -> PIDGains:
    return lqr_pid(SingleLinkModel.from_params(maryland_params)).gains


def test_each_variant_equals_its_single_run(maryland_params, short_trajectory, gains):
    variants = [
        Variant(maryland_params),
        Variant(maryland_params.replace(m_p=0.5)),
        Variant(maryland_params, gains=PIDGains(20.0, 40.0, 12.0)),
        Variant(maryland_params.replace(d=0.0, e=0.0), initial_offset=(0.0, 0.0, -0.005)),
    ]
    outcomes = simulate_batch(
        variants, short_trajectory, Controller(gains), group_size=3, keep=[1, 3]
    )
    assert [o.ok for o in outcomes] == [True] * 4
    for variant, outcome in zip(variants, outcomes, strict=True):
        single = simulate(
            Robot(variant.params), short_trajectory, Controller(variant.gains or gains)
        )
        if variant.initial_offset != (0.0, 0.0, 0.0):
            assert outcome.traces is not None
            assert outcome.traces["p"][0] == pytest.approx([0.0, 0.0, 0.295])
            continue
        assert outcome.metrics["rms_error_rad"] == pytest.approx(
            single.metrics()["rms_error_rad"], abs=1e-15
        )
    assert outcomes[1].traces is not None and outcomes[0].traces is None
    assert outcomes[1].traces["theta1"].shape == (1001, 3)


def test_failed_variants_are_reported_and_do_not_stop_the_batch(
    maryland_params, short_trajectory, gains
):
    short_links = maryland_params.replace(b=0.06, d=0.01, e=0.01)  # cannot reach z = 0.3 m
    variants = [Variant(short_links), Variant(maryland_params)]
    outcomes = simulate_batch(variants, short_trajectory, Controller(gains))
    assert not outcomes[0].ok and "leaves the workspace at t = 0.0000 s" in outcomes[0].failure
    assert outcomes[1].ok and outcomes[1].metrics is not None


def test_diverging_variants_are_reported(maryland_params, short_trajectory, gains):
    slow = Controller(gains, mode="discrete", rate=100)
    outcomes = simulate_batch([Variant(maryland_params)], short_trajectory, slow)
    assert outcomes[0].failure is not None and outcomes[0].failure.startswith("diverged at t = ")


def test_trajectory_scaling_scales_the_excursion(maryland_params, short_trajectory, gains):
    from maryland.runtime.trajectory import Scaled

    outcomes = simulate_batch(
        [Variant(maryland_params, trajectory_scale=s) for s in (0.5, 1.0)],
        short_trajectory,
        Controller(gains),
        keep=[0],
    )
    half = simulate(Robot(maryland_params), Scaled(short_trajectory, 0.5), Controller(gains))
    assert outcomes[0].metrics["rms_error_rad"] == pytest.approx(
        half.metrics()["rms_error_rad"], abs=1e-15
    )
    assert outcomes[0].traces["p"][-1] == pytest.approx([0.015, 0.01, 0.275], abs=2e-3)
    assert max(outcomes[0].metrics["rms_error_rad"]) < max(outcomes[1].metrics["rms_error_rad"])


def test_a_variant_without_masses_fails_alone(maryland_params, short_trajectory, gains):
    from maryland import Params

    no_masses = Params(**{k: getattr(maryland_params, k) for k in ("a", "b", "d", "e", "r", "h")})
    outcomes = simulate_batch(
        [Variant(maryland_params), Variant(no_masses)], short_trajectory, Controller(gains)
    )
    assert outcomes[0].ok
    assert not outcomes[1].ok and "has no masses" in outcomes[1].failure
