"""The 2-DOF PID's setpoint weights (derive/CONVENTIONS.md section 5): V = K_i int(r - y)
+ K_p (b r - y) + K_d (c r_dot - y_dot), checked against this file's own law on the run's
angles (not the loop graph), in a sweep row by row and with bad values."""

from __future__ import annotations

import re

import numpy as np
import pytest

from helpers import run_cli, short_trajectory
from maryland import (
    Controller,
    CoupledGains,
    ParameterError,
    PIDGains,
    RunSettings,
    RunSpec,
    Sampling,
    simulate,
)
from maryland.runtime.sim.execution.inputs import reference_inputs

#: A run's voltage against the law replayed on its own angles: the same arithmetic in
#: another order, V.
AGREEMENT = 1e-9
WEIGHTS = (0.6, 0.0)  # b, c: the derivative on the measurement


def _settings(gains: PIDGains, weights, sampling: Sampling | None = None) -> RunSettings:
    controller = Controller(gains, sampling, setpoint_weights=weights)
    return RunSettings(short_trajectory(), controller)


def test_the_continuous_law_weights_the_reference_in_p_and_d(maryland):
    """K_i = 0: each row's voltage is K_p (b r - y) + K_d (c r_dot - y_dot) of that row's
    angle and rate (J p_dot) and the reference at t_k."""
    gains, (b, c) = PIDGains(0.0, 16.78, 10.03), WEIGHTS
    settings = _settings(gains, WEIGHTS)
    run = simulate(maryland, settings)
    u = reference_inputs(maryland, settings).u  # theta_ref, theta_dot_ref, v_ff at t_k first
    theta1_dot = np.einsum("nij,nj->ni", maryland.jacobian(run.p), run.p_dot)
    expected = gains.K_p * (b * u[:, 0:3] - run.theta1) + gains.K_d * (c * u[:, 3:6] - theta1_dot)
    assert np.abs(run.voltage - expected).max() < AGREEMENT
    plain = simulate(maryland, _settings(gains, (1.0, 1.0)))
    assert np.abs(run.voltage - plain.voltage).max() > 1e-2  # the weights act


def _replayed(run, settings: RunSettings) -> np.ndarray:
    """The discrete PID at every row (1 kHz on the 1 ms step): z += T e on e = r - y,
    the filtered difference of e_d = c r - y, V = K_i z + K_p (b r - y) + D, from the
    memory (c - 1) r(t0) of e_d (the first difference is e(t0), as the plain PID's)."""
    gains, sampling = settings.controller.gains, settings.controller.sampling
    b, c = settings.controller.setpoint_weights
    period, filter_time = 1.0 / sampling.rate, sampling.derivative_filter
    integral, derivative, previous = np.zeros(3), np.zeros(3), (c - 1.0) * run.theta_ref[0]
    voltages = []
    for r, y in zip(run.theta_ref, run.theta1, strict=True):
        integral = integral + period * (r - y)
        differenced = c * r - y
        derivative = (filter_time * derivative + gains.K_d * (differenced - previous)) / (
            filter_time + period
        )
        previous = differenced
        voltages.append(gains.K_i * integral + gains.K_p * (b * r - y) + derivative)
    return np.array(voltages)


@pytest.mark.parametrize("weights", [WEIGHTS, (0.3, 0.8), (1.0, 1.0)])
def test_the_discrete_law_weights_the_reference_in_p_and_d(maryland, weights):
    settings = _settings(PIDGains(10.0, 16.78, 10.03), weights, Sampling(1000.0, 0.002))
    run = simulate(maryland, settings)
    assert np.abs(run.voltage - _replayed(run, settings)).max() < AGREEMENT


def test_the_discrete_pid_starts_without_a_derivative_kick(maryland):
    """c = 0 from a zero memory would difference -y(t0) at the first sample (thousands of
    volts at 1 kHz): its first voltage is the plain PID's, and none is far beyond the
    plain PID's largest."""
    gains, sampling = PIDGains(10.0, 16.78, 10.03), Sampling(1000.0)
    on_measurement, plain = (
        simulate(maryland, _settings(gains, (1.0, c), sampling)) for c in (0.0, 1.0)
    )
    assert np.abs(on_measurement.voltage[0] - plain.voltage[0]).max() < 1e-12
    assert np.abs(on_measurement.voltage).max() < 2 * np.abs(plain.voltage).max()


def test_a_coupled_law_without_cross_terms_takes_the_weights_as_the_pid_does(maryland):
    pid = PIDGains(10.0, 16.78, 10.03)
    controllers = [Controller(g, setpoint_weights=(0.5, 0.2)) for g in (pid, CoupledGains.of(pid))]
    runs = [simulate(maryland, RunSettings(short_trajectory(), c)) for c in controllers]
    assert np.abs(runs[0].voltage - runs[1].voltage).max() < AGREEMENT


def test_a_sweep_over_both_weights_is_simulate_row_by_row(tmp_path):
    from maryland.runtime.studies.sweep import SweepSpec, evaluate_group

    (tmp_path / "sweep.toml").write_text(
        '[base]\nmode = "discrete"\nrate = 1000.0\nduration = 0.5\n[design]\nkind = "grid"\n'
        '[[factor]]\nname = "setpoint_weight_p"\nvalues = [0.2, 1.0]\n'
        '[[factor]]\nname = "setpoint_weight_d"\nvalues = [0.0, 0.5]\n'
    )
    spec = SweepSpec.from_toml(tmp_path / "sweep.toml")
    rows = evaluate_group(spec, np.arange(4)).to_pylist()
    assert len({row["rms_error_1"] for row in rows}) == 4  # each row its own run
    for row in rows:
        weights = (row["setpoint_weight_p"], row["setpoint_weight_d"])
        run = RunSpec(mode="discrete", rate=1000.0, duration=0.5, setpoint_weights=weights)
        resolved = run.resolve()
        columns = simulate(resolved.robot, resolved.settings).metrics.columns()
        for name, value in columns.items():
            assert row[name] == pytest.approx(value, rel=1e-9, abs=1e-15), name


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ((1.5, 1.0), "setpoint_weight_p = 1.5 must be a finite number from 0 to 1 (a weight "
                     "above 1 overshoots by construction"),
        ((1.0, -0.1), "setpoint_weight_d = -0.1 must be a finite number from 0 to 1"),
        ((np.nan, 1.0), "setpoint_weight_p = nan must be a finite number from 0 to 1"),
        ((1.0,), "setpoint_weights = (1.0,) must be 2 numbers"),
    ],
)  # fmt: skip
def test_bad_weights_are_refused_by_name(weights, message):
    with pytest.raises(ParameterError, match=re.escape(message)):
        Controller(PIDGains(1.0, 2.0, 3.0), setpoint_weights=weights)


@pytest.mark.parametrize(
    ("words", "message"),
    [(("1.2", "1"), "setpoint_weight_p = 1.2 must be a finite number from 0 to 1"),
     (("1", "nan"), "setpoint_weight_d = nan must be a finite number from 0 to 1"),
     (("0.5",), "takes 2 numbers (B C), got 1")],
)  # fmt: skip
def test_the_command_line_refuses_bad_weights_in_one_line_and_writes_nothing(
    tmp_path, words, message
):
    out = tmp_path / "run"
    result = run_cli("simulate", "--setpoint-weights", *words, "--out", str(out))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert message in result.stderr and not out.exists()
