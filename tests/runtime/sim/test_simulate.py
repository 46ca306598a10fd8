"""Closed-loop runs: accuracy, convergence, an independent simulation, bad input."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from helpers import run_cli
from helpers.independent_model import IndependentModel
from maryland import (
    Armature,
    Controller,
    DivergenceError,
    Motor,
    ParameterError,
    PIDGains,
    Robot,
    RunSettings,
    Sampling,
    SingleLinkModel,
    UnreachableError,
    lqr_pid,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.outputs.run_folder import write_results
from maryland.runtime.sim.analysis.adaptive_reference import simulate_adaptive
from maryland.runtime.sim.setup.trajectory import Sequence, hold, line


def run(robot, controller, trajectory=None, **kwargs):
    """``simulate`` of ``controller`` along ``trajectory`` (default the paper's)."""
    return simulate(robot, RunSettings(trajectory or paper_trajectory(), controller, **kwargs))


@pytest.fixture(scope="module")
def gains(maryland_params) -> PIDGains:
    return paper_gains(maryland_params)


@pytest.fixture(scope="module")
def paper_run(maryland, gains):
    return run(maryland, Controller(gains))


def test_rk4_agrees_with_the_adaptive_reference(maryland, gains, paper_run):
    """The issue's bound: 1e-6 rad in joint angles over the whole paper run.

    DOP853 at rtol 1e-10 is far more accurate than that; measured RK4 error at
    1 ms is about 2e-8 rad.
    """
    reference = simulate_adaptive(maryland, paper_run.settings, paper_run.t, rtol=1e-10, atol=1e-12)
    assert np.abs(reference["theta1"] - paper_run.theta1).max() < 1e-6


def test_paper_run_matches_an_independent_scipy_simulation(maryland_params, gains, paper_run):
    """Same loop, NumPy model of its own (tests/helpers/independent_model.py), SciPy RK45.

    Tolerance 1e-6 rad on the RMS and max joint errors: the independent J and
    J-dot come from finite differences (relative errors ~1e-8 and ~1e-6 of
    small terms), the integrators agree to ~1e-8 rad.
    """
    model = IndependentModel(maryland_params)
    trajectory = paper_trajectory()
    K_m, delta = 0.99, 1e-6

    def reference(t):
        p, p_dot, _ = (m[0] for m in trajectory.evaluate(np.array([t])))
        theta = model.theta1(np.vstack([p, p - delta * p_dot, p + delta * p_dot]))
        return theta[0], (theta[2] - theta[1]) / (2 * delta)

    def rhs(t, x):
        p, p_dot, integral = x[0:3], x[3:6], x[6:9]
        theta_ref, theta_dot_ref = reference(t)
        theta1, J, _ = model.jacobian_terms(p, p_dot)
        error = theta_ref - theta1
        voltage = gains.K_i * integral + gains.K_p * error + gains.K_d * (theta_dot_ref - J @ p_dot)
        return np.concatenate([p_dot, model.acceleration(p, p_dot, K_m * voltage), error])

    x0 = np.concatenate([[0, 0, 0.35], np.zeros(6)])
    solution = solve_ivp(rhs, (0, paper_run.t[-1]), x0, t_eval=paper_run.t, rtol=1e-9, atol=1e-11)
    assert solution.success
    theta_ref = np.array([reference(t)[0] for t in paper_run.t[::10]])
    error = theta_ref - model.theta1(solution.y[:3, ::10].T)
    ours = paper_run.error[::10]
    assert np.sqrt(np.mean(error**2, axis=0)) == pytest.approx(
        np.sqrt(np.mean(ours**2, axis=0)), abs=1e-6
    )
    assert np.abs(error).max(axis=0) == pytest.approx(np.abs(ours).max(axis=0), abs=1e-6)


def test_discrete_controller_converges_to_the_continuous_one(maryland, gains):
    """Rates 500 Hz .. 5 kHz on a 0.2 ms step; the gap shrinks about as 1/rate."""
    continuous = run(maryland, Controller(gains), dt=2e-4)
    gaps = []
    for rate in (500, 1000, 2500, 5000):
        discrete = run(maryland, Controller(gains, sampling=Sampling(rate=rate)), dt=2e-4)
        gaps.append(np.abs(discrete.theta1 - continuous.theta1).max())
    assert all(later < earlier for earlier, later in itertools.pairwise(gaps))
    assert gaps[-1] < 0.2 * gaps[0]


def test_a_too_slow_discrete_controller_is_reported_as_divergence(maryland, gains):
    """Below ~500 Hz the paper's K_d with a plain difference is unstable (fast pole -506 1/s)."""
    with pytest.raises(DivergenceError, match=r"diverged at t = \d+\.\d+ s"):
        run(maryland, Controller(gains, sampling=Sampling(rate=100)))


def test_metrics_and_outputs(tmp_path, paper_run):
    metrics = paper_run.metrics
    assert metrics.steps == round(paper_trajectory().duration / 1e-3)
    assert metrics.max_constraint_residual_m2 < 1e-12
    assert 0.0 < metrics.worst_rms_error_rad < 0.05  # a few hundredths of a rad: soft gains
    assert metrics.rms_error_rad == pytest.approx(np.sqrt(np.mean(paper_run.error**2, axis=0)))
    files = write_results(paper_run, tmp_path, linear=paper_run.theta_ref[:, 0], plots=True)
    names = sorted(f.name for f in files)
    assert names == sorted(
        ["results.csv", "results.npz", "metrics.json", "params.toml", "trajectory_xyz.png",
         "position_error.png", "theta11_desired.png", "theta11_tracking.png",
         "joint_errors.png", "voltages.png", "torques.png", "run.json"]
    )  # fmt: skip
    header = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "p_x", "p_y", "p_z"] and "theta1_linear_1" in header
    data = np.load(tmp_path / "results.npz")
    assert data["error_1"] == pytest.approx(paper_run.error[:, 0])
    assert data["position_error_z"] == pytest.approx(paper_run.p_ref[:, 2] - paper_run.p[:, 2])
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["rms_error_rad"] == pytest.approx(metrics.rms_error_rad)
    assert saved["max_position_distance_m"] == metrics.max_position_distance_m
    assert saved["settings"]["gains"]["K_p"] == paper_run.settings.controller.gains.K_p
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary leftovers


@pytest.mark.parametrize("engine", ["generated", "casadi"])
def test_task_space_errors_match_the_platform_traces(maryland, gains, engine):
    """Metrics of p_ref - p (in C, or from CasADi's traces) against the traces' own p_ref, p."""
    result = simulate(
        maryland, RunSettings(paper_trajectory(), Controller(gains), duration=4.0), engine=engine
    )
    error = result.p_ref - result.p  # the reference and the state, not the step's output
    assert result.position_error == pytest.approx(error, abs=1e-15)
    distance = np.linalg.norm(error, axis=1)
    metrics = result.metrics
    assert metrics.max_position_error_m == pytest.approx(np.abs(error).max(axis=0), rel=1e-12)
    assert metrics.rms_position_error_m == pytest.approx(
        np.sqrt(np.mean(error**2, axis=0)), rel=1e-12
    )
    assert metrics.max_position_distance_m == pytest.approx(distance.max(), rel=1e-12)
    assert metrics.rms_position_distance_m == pytest.approx(
        np.sqrt(np.mean(distance**2)), rel=1e-12
    )
    # the paper run's sag while it first holds: about 9 mm at t ~ 1.1 s (joint errors hide it)
    assert 0.008 < metrics.max_position_distance_m < 0.010
    assert 0.9 < result.t[np.argmax(distance)] < 1.3


def test_feedforward_reduces_the_error(maryland, gains, paper_run):
    feedforward = run(maryland, Controller(gains, feedforward="computed-torque"))
    assert feedforward.metrics.worst_rms_error_rad < 0.1 * paper_run.metrics.worst_rms_error_rad


def _longest_at(voltage: np.ndarray, limit: float) -> int:
    """The most consecutive rows in which some motor's |V| is at ``limit``, counted row by
    row (the metric's own count is NumPy's run lengths, and the C's)."""
    longest = stretch = 0
    for row in np.abs(voltage):
        stretch = stretch + 1 if row.max() >= limit else 0
        longest = max(longest, stretch)
    return longest


def test_voltage_limit_is_respected_and_its_saturation_timed(maryland, gains, paper_run):
    limited = run(maryland, Controller(gains, voltage_limit=1.0))
    assert np.abs(limited.voltage).max() <= 1.0 + 1e-12
    longest = _longest_at(limited.voltage, 1.0)
    assert longest > 10  # the paper run peaks at 1.21 V: at 1.0 V it saturates a while
    assert limited.metrics.longest_saturation_s == pytest.approx(longest * 1e-3, rel=1e-12)
    assert paper_run.metrics.longest_saturation_s == 0.0  # no limit, never saturated
    sampled = run(maryland, Controller(gains, sampling=Sampling(rate=500.0), voltage_limit=1.0))
    expected = _longest_at(sampled.voltage, 1.0) * 1e-3
    assert expected > 0 and sampled.metrics.longest_saturation_s == pytest.approx(expected)


def test_armature_motor_approaches_the_ideal_one(maryland, gains, paper_run):
    """K_t / R = K_m, negligible back-EMF, a 1 ms electrical time constant."""
    motor = Motor(armature=Armature(R=1.0, L=1e-3, K_t=0.99, K_b=1e-6))
    armature = run(maryland, Controller(gains), motor=motor)
    assert np.abs(armature.theta1 - paper_run.theta1).max() < 2e-3


def test_unreachable_trajectory_names_time_point_and_limb(maryland, gains):
    trajectory = Sequence([hold([0, 0, 0.3], 1.0), line([0, 0, 0.3], [0, 0, 0.6], 1.0)])
    with pytest.raises(
        UnreachableError, match=r"leaves the workspace at t = 1\.\d+ s: p = \(0, 0, 0\.4.*limb 1"
    ):
        run(maryland, Controller(gains), trajectory)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0}, r"dt = 0 s must be a positive"),
        ({"dt": -1e-3}, r"dt = -0\.001 s"),
        ({"duration": -1.0}, r"duration = -1 s must be a positive finite number"),
    ],
)
def test_bad_steps_are_refused(gains, kwargs, message):
    with pytest.raises(ParameterError, match=message):
        RunSettings(paper_trajectory(), Controller(gains), **kwargs)


def test_bad_controller_settings_are_refused(gains, maryland_params):
    with pytest.raises(ParameterError, match=r"rate = -5 Hz must be a positive"):
        Controller(gains, sampling=Sampling(rate=-5))
    with pytest.raises(ParameterError, match=r"derivative_filter = -0.01 s must be a finite"):
        Controller(gains, sampling=Sampling(1000.0, derivative_filter=-0.01))
    with pytest.raises(ParameterError, match=r"sampling = str: a Controller takes a Sampling"):
        Controller(gains, sampling="discrete")  # (the files' and options' words are RunSpec's)
    with pytest.raises(ParameterError, match=r"gains = LQRTuning \(an LQRTuning: pass its \.gains"):
        Controller(lqr_pid(SingleLinkModel.from_params(maryland_params)))
    with pytest.raises(ParameterError, match=r"voltage_limit = -1"):
        Controller(gains, voltage_limit=-1.0)
    with pytest.raises(ParameterError, match=r"feedforward = 'magic'"):
        Controller(gains, feedforward="magic")


def test_rate_must_divide_into_steps_and_the_suggested_rate_passes(gains):
    with pytest.raises(ParameterError, match=r"rate = 300 Hz: its period .* whole number of steps"):
        RunSettings(paper_trajectory(), Controller(gains, sampling=Sampling(rate=300)))
    with pytest.raises(ParameterError) as refused:
        RunSettings(paper_trajectory(), Controller(gains, sampling=Sampling(rate=333.333)))
    suggested = float(str(refused.value).split("e.g. rate = ")[1].split(" Hz")[0])
    settings = RunSettings(paper_trajectory(), Controller(gains, sampling=Sampling(rate=suggested)))
    assert settings.period_steps == 3 and settings.controller_rate == pytest.approx(1000 / 3)


def test_a_run_too_long_for_memory_is_refused_with_the_estimate(maryland, gains, monkeypatch):
    monkeypatch.setenv("MARYLAND_MAX_RUN_BYTES", str(2**20))
    with pytest.raises(ParameterError, match=r"needs about 0\.\d GiB .* more than the limit"):
        run(maryland, Controller(gains))
    monkeypatch.setenv("MARYLAND_MAX_RUN_BYTES", "4GiB")
    with pytest.raises(ParameterError, match=r"MARYLAND_MAX_RUN_BYTES = '4GiB' must be a positive"):
        run(maryland, Controller(gains))


def test_cli_simulate_writes_nothing_when_the_trajectory_is_unreachable(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[[segment]]\ntype = "line"\nstart = [0, 0, 0.3]\nend = [0, 0, 0.6]\nduration = 1.0\n'
    )
    out = tmp_path / "out"
    result = run_cli("simulate", "--trajectory", str(bad), "--out", str(out))
    assert result.returncode == 2 and "leaves the workspace at t =" in result.stderr
    assert not out.exists()


def test_cli_simulate_and_gains(tmp_path):
    gains = run_cli("gains")
    assert (
        gains.returncode == 0
        and "K_i = 10 V/(rad s), K_p = 16.78 V/rad, K_d = 10.033" in gains.stdout
    )
    out = tmp_path / "out"
    run = run_cli("simulate", "--out", str(out), "--duration", "2", "--no-plots")
    assert run.returncode == 0, run.stderr
    assert "RMS error" in run.stdout and (out / "metrics.json").exists()
    assert math.isclose(
        json.loads((out / "metrics.json").read_text())["settings"]["duration_s"], 2.0
    )


def test_the_casadi_vm_backend_runs_the_same_loop(maryland_params, gains):
    """No compiler: the whole-run function is evaluated by CasADi's VM, same numbers."""
    runs = [
        run(Robot(maryland_params, backend=b), Controller(gains), duration=1.0)
        for b in ("casadi-vm", "compiled")
    ]
    assert np.abs(runs[0].theta1 - runs[1].theta1).max() < 1e-12


def test_the_constructors_name_a_wrong_argument_type(maryland, gains):
    from maryland import Params, Variant, simulate_batch

    settings = RunSettings(paper_trajectory(), Controller(gains))
    with pytest.raises(ParameterError, match=r"controller = PIDGains .* \(wrap the gains: Con"):
        RunSettings(paper_trajectory(), gains)
    with pytest.raises(ParameterError, match=r"trajectory = str \('paper'\): a Trajectory"):
        RunSettings("paper", Controller(gains))
    with pytest.raises(ParameterError, match=r"motor = float \(0\.99\): a Motor"):
        RunSettings(paper_trajectory(), Controller(gains), motor=0.99)
    with pytest.raises(ParameterError, match=r"armature = tuple .*: an Armature or None"):
        Motor(armature=(1.0, 1e-3, 0.1, 0.1))
    with pytest.raises(ParameterError, match=r"robot = Params .*: a Robot"):
        simulate(maryland.params, settings)
    with pytest.raises(ParameterError, match=r"settings = Controller .*: a RunSettings"):
        simulate(maryland, Controller(gains))
    with pytest.raises(ParameterError, match=r"variants\[0\] = Params .*\(wrap it: Variant"):
        simulate_batch([Params.preset("maryland")], settings)
    assert simulate_batch([Variant(maryland.params)], settings)[0].ok
