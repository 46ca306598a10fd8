"""Exact gradients through a whole run, against central differences of the production runs.

The finite differences run the generated whole-run C (the engine every run
uses), not the differentiated CasADi graph, so they check the graph and the
differentiation together. Parameter derivatives hold the run's reference (the
IK of the trajectory) at the nominal parameters: a robot whose parameter
differs from its model's, which the differences reproduce by running the
perturbed robot on the nominal reference.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from helpers import cost_from_metrics, short_trajectory
from maryland import (
    Controller,
    ParameterError,
    Params,
    PIDGains,
    RunSettings,
    Sampling,
    SingleLinkModel,
    lqr_pid,
    paper_gains,
)
from maryland.runtime.model.params import PARAM_NAMES
from maryland.runtime.sim.analysis.gradients import run_cost, run_cost_over_weights
from maryland.runtime.sim.design.single_link import lqr_pid_jacobian


@pytest.fixture(scope="module")
def settings(maryland_params) -> RunSettings:
    return RunSettings(short_trajectory(), Controller(paper_gains(maryland_params)))


@pytest.mark.parametrize("cost", ["rms", "max"])
def test_the_cost_is_the_runs_own_metric(maryland, settings, cost):
    assert run_cost(maryland, settings, cost).value == pytest.approx(
        cost_from_metrics(maryland, settings, cost=cost), rel=1e-12
    )


@pytest.mark.parametrize(
    ("mode", "weights"),
    [("continuous", (1.0, 1.0)), ("discrete", (1.0, 1.0)), ("continuous", (0.6, 0.0)),
     ("discrete", (0.6, 0.0))],
    ids=["continuous", "discrete", "continuous-setpoint-weights", "discrete-setpoint-weights"],
)  # fmt: skip
def test_gain_derivatives_match_central_differences(maryland, settings, mode, weights):
    gains = settings.controller.gains
    sampling = Sampling(1000.0) if mode == "discrete" else None
    controller = Controller(gains, sampling, setpoint_weights=weights)
    settings = dataclasses.replace(settings, controller=controller)
    exact = run_cost(maryland, settings).d_gains
    for name, value in dataclasses.asdict(gains).items():
        h = 1e-4 * value
        moved = [
            dataclasses.replace(settings, controller=dataclasses.replace(
                controller, gains=PIDGains(**{**dataclasses.asdict(gains), name: value + s * h})
            ))
            for s in (1, -1)
        ]  # fmt: skip
        numeric = (
            cost_from_metrics(maryland, moved[0]) - cost_from_metrics(maryland, moved[1])
        ) / (2 * h)
        assert exact[name] == pytest.approx(numeric, rel=1e-5), name


@pytest.mark.parametrize("name", ["m_p", "I_m", "a_1", "d_2"])
def test_parameter_derivatives_match_central_differences(maryland, settings, name):
    """(a_1, d_2: one limb's length, the others held.)"""
    exact = run_cost(maryland, settings).d_params[name]
    vector = maryland.params.vector()
    k = PARAM_NAMES.index(name)
    h = 1e-5 * vector[k]
    plus, minus = (Params.from_vector(vector + s * h * np.eye(len(vector))[k]) for s in (1, -1))
    numeric = (
        cost_from_metrics(maryland, settings, plus) - cost_from_metrics(maryland, settings, minus)
    ) / (2 * h)
    assert exact == pytest.approx(numeric, rel=1e-5)


@pytest.mark.parametrize("name", ["viscous", "coulomb", "static", "stribeck_velocity"])
def test_friction_derivatives_match_central_differences(maryland, settings, name):
    """Each friction entry of joint 2 (the whole law at work), through the general step."""
    from maryland import Robot
    from maryland.runtime.model.params import Friction

    base = {"viscous": 0.003, "coulomb": 0.02, "static": 0.03, "stribeck_velocity": 0.05}

    def robot(value: float) -> Robot:
        entry = list(Friction(**base).breakaway if name == "static" else [base[name]] * 3)
        entry[1] = value
        return Robot(maryland.params.replace(friction=Friction(**{**base, name: entry})))

    value = base[name]
    exact = run_cost(robot(value), settings).d_params[f"{name}_2"]
    h = 1e-4 * value
    plus, minus = (robot(value + s * h).params for s in (1, -1))
    numeric = (
        cost_from_metrics(robot(value), settings, plus)
        - cost_from_metrics(robot(value), settings, minus)
    ) / (2 * h)
    assert exact == pytest.approx(numeric, rel=1e-5), (exact, numeric)
    assert abs(exact) > 1e-6  # the entry matters to the cost


def test_bad_costs_are_refused(maryland, settings):
    with pytest.raises(ParameterError, match=r"cost = 'mean'; valid: rms, max"):
        run_cost(maryland, settings, "mean")
    with pytest.raises(ParameterError, match=r"voltage_weight = -1"):
        run_cost(maryland, settings, voltage_weight=-1.0)


def test_the_lqr_design_jacobian_matches_central_differences(maryland_params):
    model = SingleLinkModel.from_params(maryland_params)
    weights = np.array([1.0, 2.0, 3.0, 0.02])
    exact = lqr_pid_jacobian(model, weights[:3], weights[3])
    for k in range(4):
        h = 1e-6 * weights[k]
        up, down = weights.copy(), weights.copy()
        up[k] += h
        down[k] -= h
        numeric = (
            lqr_pid(model, up[:3], up[3]).gains.as_array()
            - lqr_pid(model, down[:3], down[3]).gains.as_array()
        ) / (2 * h)
        assert np.allclose(exact[:, k], numeric, rtol=1e-5, atol=1e-7 * np.abs(exact).max())


@pytest.mark.parametrize("weight", ["Q2", "R"])
def test_weight_derivatives_of_the_run_match_central_differences(maryland, settings, weight):
    Q, R = np.array([1.0, 1.0, 1.0]), 0.01
    exact = run_cost_over_weights(maryland, settings, Q, R).d_weights[weight]

    def cost(step: float) -> float:
        q, r = Q.copy(), R + (step if weight == "R" else 0.0)
        if weight != "R":
            q[int(weight[1]) - 1] += step
        gains = lqr_pid(SingleLinkModel.from_params(maryland.params), q, r).gains
        controller = dataclasses.replace(settings.controller, gains=gains)
        return cost_from_metrics(maryland, dataclasses.replace(settings, controller=controller))

    h = 1e-5 * (R if weight == "R" else 1.0)
    assert exact == pytest.approx((cost(h) - cost(-h)) / (2 * h), rel=1e-5)
