"""A diverged run names its likely cause, and the causes are checked independently.

The voltage figure is checked against the static balance tau = K_m V of the
inverse dynamics; the sampled-loop prediction against whether the full
nonlinear run at that rate diverges.
"""

from __future__ import annotations

import numpy as np
import pytest

from maryland import (
    Controller,
    DivergenceError,
    ParameterError,
    PIDGains,
    RunSettings,
    Sampling,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.sim.analysis.linearisation import sampled_loop_radius


@pytest.fixture(scope="module")
def gains(maryland_params) -> PIDGains:
    return paper_gains(maryland_params)


def _failure(robot, controller, **kwargs) -> str:
    with pytest.raises(DivergenceError) as failed:
        simulate(robot, RunSettings(paper_trajectory(), controller, **kwargs))
    return str(failed.value)


def test_a_voltage_limit_below_the_holding_voltage_is_named(maryland, gains):
    message = _failure(maryland, Controller(gains, voltage_limit=0.5))
    start = paper_trajectory().evaluate(np.zeros(1))[0][0]
    tau, _ = maryland.inverse_dynamics(start, np.zeros(3), np.zeros(3))
    holding = np.abs(tau).max() / 0.99  # the paper's K_m, N m/V; at rest no back-emf
    assert f"the voltage limit 0.5 V is below what it takes to hold the platform still on its " \
        f"reference: {holding:.3g} V on motor" in message  # fmt: skip
    assert holding == pytest.approx(0.842, abs=5e-4)
    assert "cm from its reference" in message  # it fell


def test_zero_gains_are_named(maryland):
    message = _failure(maryland, Controller(PIDGains(0.0, 0.0, 0.0)))
    assert "K_p = K_i = 0: nothing holds the platform up against gravity" in message
    assert "the linearised closed loop is unstable where the run starts" in message


def test_a_step_beyond_rk4s_limit_is_named(maryland, gains):
    """Refused before it runs; allowed to run, its divergence names the step."""
    with pytest.raises(ParameterError, match=r"dt = 8 ms is beyond RK4's stability limit 2\.99"):
        simulate(maryland, RunSettings(paper_trajectory(), Controller(gains), dt=0.008))
    with pytest.warns(RuntimeWarning, match="run as allowed"):
        message = _failure(maryland, Controller(gains), dt=0.008, allow_unstable_step=True)
    assert "the step dt = 8 ms is beyond RK4's stability limit" in message


def test_a_too_slow_sampled_loop_is_named_with_a_rate_that_works(maryland, gains):
    message = _failure(maryland, Controller(gains, sampling=Sampling(rate=100)))
    assert "the sampled loop at 100 Hz is unstable on the trajectory" in message
    assert "raise the controller rate to 500 Hz or more (every 2 steps)" in message


def test_the_sampled_loop_radius_predicts_the_nonlinear_runs(maryland, gains):
    """At dt = 1 ms: 1000/3 Hz is above 1 and its full run diverges; 500 Hz is below and holds."""
    radius = {}
    for rate in (1000 / 3, 500):
        settings = RunSettings(paper_trajectory(), Controller(gains, sampling=Sampling(rate=rate)))
        radius[rate], _ = sampled_loop_radius(maryland, settings)
    assert radius[1000 / 3] > 1.0 > radius[500]
    _failure(maryland, Controller(gains, sampling=Sampling(rate=1000 / 3)))
    held = simulate(
        maryland, RunSettings(paper_trajectory(), Controller(gains, sampling=Sampling(rate=500)))
    )
    assert held.metrics.max_position_distance_m < 0.05


def test_a_continuous_loop_has_no_sampled_radius(maryland, gains):
    assert sampled_loop_radius(maryland, RunSettings(paper_trajectory(), Controller(gains))) is None
