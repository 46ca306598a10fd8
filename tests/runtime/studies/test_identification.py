"""Identification from logged runs (runtime/studies/identification.py, ``maryland
identify``): synthetic truth from ``maryland simulate`` with a real robot's encoder and
noise, the 95 % intervals' coverage over 40 seeded repeats, sets the data cannot
separate refused with what the data sees, near-confounded ones warned, bad logs
refused in one line."""

from __future__ import annotations

import json
import math
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from helpers import run_cli
from maryland import (
    IdentificationError,
    IdentificationWarning,
    ParameterError,
    Params,
    RunSpec,
    identify,
    simulate,
)
from maryland.runtime.model.params import Friction
from maryland.runtime.sim.setup.trajectory import load_trajectory, trajectory_from_tables
from maryland.runtime.studies import identification
from maryland.runtime.studies.excitation import (
    DEFAULT_SPEED_LIMIT,
    WAYPOINT_BOX,
    candidate_tables,
)
from maryland.runtime.studies.identification import _entries_of, run_information
from maryland.runtime.studies.run_log import RunLog, read_log

#: Most fits here hold the friction at the start's values, not the truth's (they test
#: something else), and their residuals rightly fail the whiteness test: its own tests
#: turn the warning back on.
pytestmark = pytest.mark.filterwarnings("ignore:the residuals are not white")

#: The real controller of the logged runs: 1 kHz, 14-bit encoders, noise, one sample late.
REAL = {
    "mode": "discrete", "rate": 1000.0, "encoder_counts": 2**14, "noise_std": 1e-4,
    "delay_samples": 1, "derivative_filter": 0.002, "gains": (10.0, 16.78, 3.0),
}  # fmt: skip
NAMES = ("m_p", "I_m", "viscous", "coulomb")
ROBOT_FILE = Path(__file__).resolve().parents[3] / "scripts" / "maryland-friction.toml"
TRUE = {"m_p": 0.45, "I_m": 0.0050, "viscous": 0.004, "coulomb": 0.025}
#: The issue's bounds on the relative error: 2 % for m_p and I_m, 10 % for the friction.
BOUNDS = {"m_p": 0.02, "I_m": 0.02, "viscous": 0.10, "coulomb": 0.10}


def _robot(m_p, I_m, viscous, coulomb) -> Params:
    base = Params.preset("maryland")
    friction = Friction(viscous=viscous, coulomb=coulomb, static=0.03, stribeck_velocity=0.05)
    return base.replace(name="real", m_p=m_p, I_m=I_m, friction=friction)


@pytest.fixture(scope="module")
def truth() -> Params:
    return _robot(**TRUE)


@pytest.fixture(scope="module")
def start() -> Params:
    return _robot(m_p=0.413, I_m=0.00434, viscous=0.002, coulomb=0.015)


@pytest.fixture(scope="module")
def files(tmp_path_factory, truth, start):
    folder = tmp_path_factory.mktemp("robots")
    (folder / "truth.toml").write_text(truth.to_toml())
    (folder / "start.toml").write_text(start.to_toml())
    return folder


def _log(params_file, seed: int, duration: float) -> RunLog:
    """A logged run of the robot of ``params_file``: the voltages and the measured angles
    as the controller read them."""
    run = RunSpec(params=params_file, seed=seed, duration=duration, **REAL).resolve()
    result = simulate(run.robot, run.settings)
    return RunLog("simulated", result.t, result.voltage, "voltage", result.measured_theta1(),
                  ("theta1_measured_1", "theta1_measured_2", "theta1_measured_3"), ())  # fmt: skip


def test_the_paper_run_gives_back_its_robot_from_simulates_results(tmp_path, files):
    """The whole paper run logged by ``maryland simulate`` (results.csv: 18,284 rows at
    1 kHz), fitted from a start 8 %, 13 %, 50 % and 40 % off: within the issue's bounds
    (2 %, 2 %, 10 %, 10 %), each interval holding the truth; identified.toml runs."""
    log = tmp_path / "log"
    words = ["--mode", "discrete", "--rate", "1000", "--encoder-counts", "16384",
             "--noise-std", "1e-4", "--delay-samples", "1", "--gains", "10", "16.78", "3",
             "--derivative-filter", "0.002"]  # fmt: skip
    ran = run_cli("simulate", "--params", str(files / "truth.toml"), *words, "--no-plots",
                  "--out", str(log))  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    out = tmp_path / "fit"
    fitted = run_cli("identify", str(log / "results.csv"), "--params", str(files / "start.toml"),
                     "--estimate", *NAMES, "--out", str(out))  # fmt: skip
    assert fitted.returncode == 0, fitted.stderr
    assert "angles from theta1_measured_1" in fitted.stdout  # what the controller read
    record = json.loads((out / "identification.json").read_text())
    for name in NAMES:
        estimate = record["estimates"][name]
        assert abs(estimate["value"] / TRUE[name] - 1) < BOUNDS[name], name
        low, high = estimate["ci95"]
        assert low <= TRUE[name] <= high, name
    assert record["fisher_rank"] == 4 and record["converged"]
    assert 1e-4 < record["rms_fit_rad"] < 2e-4  # the encoder's and the noise's: q/sqrt(12), 1e-4
    assert {"rms_holdout_rad", "fisher_condition", "correlations", "method"} <= set(record)
    identified = Params.from_toml(out / "identified.toml")
    assert identified.m_p == pytest.approx(record["estimates"]["m_p"]["value"])
    again = ["--duration", "0.5", "--no-plots", "--out", str(tmp_path / "rerun")]
    rerun = run_cli("simulate", "--params", str(out / "identified.toml"), *words, *again)
    assert rerun.returncode == 0, rerun.stderr


def test_a_log_from_a_ten_times_finer_integration_gives_the_robot_within_the_bounds(truth, start):
    """The fit's model is RK4 at the log's 1 ms; a log of the plant integrated at 0.1 ms
    (the discrete controller at 1 kHz, its held voltage and its readings every tenth
    step), 6 s of the paper run: every estimate within the bounds (2 %, 10 %) and its 95 %
    interval (measured: within 0.12 % and 0.61 standard errors), so the model mismatch of
    the integrator is below what the data resolve."""
    run = RunSpec(params=truth, seed=0, duration=6.0, dt=1e-4, **REAL).resolve()
    result = simulate(run.robot, run.settings)
    rows = slice(0, None, 10)  # the controller's instants
    log = RunLog("0.1 ms plant", result.t[rows], result.voltage[rows], "voltage",
                 result.measured_theta1()[rows], (), ())  # fmt: skip
    assert np.allclose(np.diff(log.t), 1e-3)
    fit = identify([log], start, NAMES, K_m=0.99)
    for name in NAMES:
        estimate = fit.estimates[name]
        assert abs(estimate.value / TRUE[name] - 1) < BOUNDS[name], name
        assert estimate.ci95[0] <= TRUE[name] <= estimate.ci95[1], name


def test_the_intervals_cover_the_truth_about_95_percent_of_40_repeats(files, start):
    """40 logs of 2 s, each with its own noise seed: the 160 intervals (4 names) hold the
    truth at least 144 times (a Binomial(160, 0.95) falls below that with probability
    < 0.1 %), and the errors in standard errors have an RMS near 1 (the intervals are
    honest, neither too narrow nor wide)."""
    covered, z = 0, []
    with warnings.catch_warnings():  # a 2 s log may end a friction entry at its bound 0
        warnings.simplefilter("ignore", IdentificationWarning)
        for seed in range(40):
            result = identify([_log(files / "truth.toml", seed, 2.0)], start, NAMES, K_m=0.99)
            for name, estimate in result.estimates.items():
                covered += estimate.ci95[0] <= TRUE[name] <= estimate.ci95[1]
                z.append((estimate.value - TRUE[name]) / estimate.standard_error)
    assert covered >= 144
    assert 0.7 < math.sqrt(np.mean(np.square(z))) < 1.3


@pytest.fixture(scope="module")
def short_log(files) -> RunLog:
    return _log(files / "truth.toml", 0, 2.0)


def test_the_four_masses_are_refused_naming_what_the_data_sees(short_log, start):
    with pytest.raises(ParameterError, match=r"m_P = m_p \+ 3 m_b, I_eq = I_m \+ m_a a\^2/3 .*"
                       r"3 combinations of these 4: estimate at most 3"):  # fmt: skip
        identify([short_log], start, ["m_a", "m_b", "m_p", "I_m"], K_m=0.99)


def test_a_set_the_logs_cannot_separate_is_refused_with_the_combination():
    """On the ideal robot (no friction) K_m scales m_P, I_eq and the gravity torque alike:
    K_m, m_p, I_m and m_b are rank 3 of 4 on any log."""
    run = RunSpec(mode="discrete", rate=1000.0, duration=2.0).resolve()
    result = simulate(run.robot, run.settings)
    log = RunLog("ideal", result.t, result.voltage, "voltage", result.theta1, (), ())
    with pytest.raises(IdentificationError, match=r"cannot separate K_m, m_p, I_m, m_b: .*"
                       r"rank 3 of 4"):  # fmt: skip
        identify([log], run.robot.params, ["K_m", "m_p", "I_m", "m_b"], K_m=0.99)


def test_a_nearly_confounded_pair_warns_with_its_correlation(short_log, start):
    with pytest.warns(IdentificationWarning, match=r"K_m and m_p are correlated \+0\.999"):
        identify([short_log], start, ["K_m", "m_p", "I_m"], K_m=0.99)


def test_a_holdout_is_scored_after_the_fit_and_tells_a_wrong_model(short_log, start):
    """The last quarter held out: with the right names its residual is the fit's (the
    measurement's); with the friction held at the start's wrong values it is larger."""
    with warnings.catch_warnings():  # 1.5 s tell little of the viscous term: near its bound
        warnings.filterwarnings("ignore", "viscous = .* within a standard error")
        right = identify([short_log], start, NAMES, K_m=0.99, holdout=0.25)
    assert right.rms_holdout_rad == pytest.approx(right.rms_fit_rad, rel=0.2)
    held = [log for log in right.logs if log.held_out]
    assert len(held) == 1 and held[0].t[0] >= 1.5 - 1e-9
    with pytest.warns(IdentificationWarning, match=r"the held-out rows fit \d\.\d\dx worse"):
        wrong = identify([short_log], start, ["m_p", "I_m"], K_m=0.99, holdout=0.25)
    assert wrong.rms_holdout_rad > 1.5 * right.rms_holdout_rad


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows))
    return path


COLUMNS = ["t", "voltage_1", "voltage_2", "voltage_3", "theta1_1", "theta1_2", "theta1_3"]


def test_a_log_with_its_own_column_names_reads_through_columns(tmp_path, short_log):
    rows = np.column_stack([short_log.t, short_log.inputs, short_log.theta, short_log.t])
    path = _write(tmp_path / "own.csv", ["time", "u1", "u2", "u3", "e1", "e2", "e3", "extra"],
                  rows.tolist())  # fmt: skip
    mapping = {"t": "time", "voltage_1": "u1", "voltage_2": "u2", "voltage_3": "u3",
               "theta1_1": "e1", "theta1_2": "e2", "theta1_3": "e3"}  # fmt: skip
    log = read_log(path, mapping)
    assert np.array_equal(log.theta, short_log.theta) and log.ignored == ("extra",)


def test_a_log_of_the_encoders_readings_gets_the_robots_zeros_back(tmp_path, short_log):
    """reading_i = theta1_i - zero_offset_i (a real robot's raw encoders): read with the
    robot's zeros, the log's angles are the model's (a log of theta1 columns is left as
    it is, whatever the zeros)."""
    zeros = (0.002, -0.004, 0.0)
    readings = short_log.theta - zeros
    rows = np.column_stack([short_log.t, short_log.inputs, readings])
    header = ["t", "voltage_1", "voltage_2", "voltage_3", "reading_1", "reading_2", "reading_3"]
    log = read_log(_write(tmp_path / "raw.csv", header, rows.tolist()), zero_offset=zeros)
    assert log.angle_columns == ("reading_1", "reading_2", "reading_3")
    np.testing.assert_allclose(log.theta, short_log.theta, rtol=0, atol=1e-15)
    rows = np.column_stack([short_log.t, short_log.inputs, short_log.theta])
    plain = read_log(_write(tmp_path / "plain.csv", COLUMNS, rows.tolist()), zero_offset=zeros)
    np.testing.assert_allclose(plain.theta, short_log.theta, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ([[0, 1, 1, 1, 0.5, 0.5, 0.5], [0.001, 1, "nan", 1, 0.5, 0.5, 0.5]],
         "row 2 (line 3), column voltage_2: 'nan' is not a finite number"),
        ([[0, 1, 1, 1, 0.5, 0.5, 0.5], [0, 1, 1, 1, 0.5, 0.5, 0.5]],
         "row 2 (line 3): t = 0 s does not increase"),
        ([[0, 1, 1, 1, 35.2, 35.2, 35.2], [0.001, 1, 1, 1, 35.2, 35.2, 35.2]],
         "row 1 (line 2), column theta1_1: 35.2 is more than a turn in rad: the angles must "
         "be in rad (degrees? multiply by pi/180)"),
    ],
    ids=["nan", "time", "degrees"],
)  # fmt: skip
def test_a_bad_log_names_its_row(tmp_path, rows, message):
    with pytest.raises(ParameterError, match=re.escape(message)):
        read_log(_write(tmp_path / "bad.csv", COLUMNS, rows))


@pytest.mark.parametrize(
    ("words", "message"),
    [
        (["--estimate", "mass"], "--estimate mass: not a parameter a fit can estimate; valid:"),
        (["--estimate", "viscous", "viscous_2"], "viscous and viscous_2 overlap"),
        (["--estimate", "b", "b_2"], "b and b_2 overlap: b is the three limbs' value"),
        (["--estimate", "d", "e_2"], "d e_2: the model sees limb 2's d and e only through d + e"),
        (["--estimate", "m_p", "--holdout", "1.5"], "--holdout 1.5: a fraction of the rows"),
        (["--estimate", "m_p", "--columns", "speed=s1"], "'speed' is not a log column"),
        (["--estimate", "m_p", "--K-m", "0"], "--K-m 0.0: the motor constant must be > 0"),
    ],
    ids=["unknown", "overlap", "limbs-overlap", "offsets-sum", "holdout", "columns", "K_m"],
)  # fmt: skip
def test_cli_bad_requests_are_one_line_and_write_nothing(tmp_path, short_log, words, message):
    rows = np.column_stack([short_log.t, short_log.inputs, short_log.theta])
    path = _write(tmp_path / "log.csv", COLUMNS, rows.tolist())
    result = run_cli("identify", str(path), *words, "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and result.stdout == "", result.stdout  # before the log
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_cli_too_few_rows_and_a_missing_column_are_refused(tmp_path):
    short = _write(tmp_path / "short.csv", COLUMNS,
                   [[k * 1e-3, 1, 1, 1, 0.5, 0.5, 0.5] for k in range(30)])  # fmt: skip
    result = run_cli("identify", str(short), "--estimate", "m_p", "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "30 rows to fit (of 30" in result.stderr
    missing = _write(tmp_path / "missing.csv", COLUMNS[:4], [[0, 1, 1, 1]])
    result = run_cli("identify", str(missing), "--estimate", "m_p", "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "a log needs the columns t, voltage_1..3" in result.stderr
    assert not (tmp_path / "o").exists()


def test_identified_toml_is_a_parameter_file(tmp_path, short_log, start):
    result = identify([short_log], start, ["m_p"], K_m=0.99)
    text = result.params.to_toml()
    assert tomllib.loads(text)["mass"]["m_p"] == pytest.approx(result.estimates["m_p"].value)


def test_the_excitation_keeps_its_limits_and_is_scored_as_it_prints(tmp_path):
    """``maryland excite`` on the real robot for the four names: the trajectory it writes
    keeps the speed limit and the waypoint box at every millisecond, transfers included
    (before: 0.66 m/s against 0.5 and 90 mm out of the box on an 18 s design, whose win
    over the paper trajectory came from there), runs without saturating, and its Fisher
    information's condition is what it printed (measured on the file as written, simulated
    again) and is compared with the paper trajectory's as printed."""
    real = ["--params", str(ROBOT_FILE), "--mode", "discrete", "--rate", "1000",
            "--encoder-counts", "16384", "--noise-std", "1e-4", "--delay-samples", "1",
            "--gains", "10", "16.78", "3", "--derivative-filter", "0.002"]  # fmt: skip
    out = tmp_path / "excitation.toml"
    result = run_cli("excite", *real, "--names", *NAMES, "--out", str(out))
    assert result.returncode == 0, result.stderr
    conditions = {}
    for name, trajectory in (("excitation", str(out)), ("paper", "paper")):
        run = RunSpec(params=ROBOT_FILE, trajectory=trajectory, voltage_limit=24.0,
                      **REAL).resolve()  # fmt: skip
        simulated = simulate(run.robot, run.settings)
        assert simulated.metrics.longest_saturation_s == 0.0
        log = RunLog(name, simulated.t, simulated.voltage, "voltage", simulated.theta1, (), ())
        states = np.hstack([simulated.p, simulated.p_dot])
        info = run_information(log, states, run.robot.params, NAMES, 0.99, 1.5e-4)
        conditions[name] = info.condition
    assert f"condition {conditions['excitation']:.4g}" in result.stdout
    assert f"condition {conditions['paper']:.4g}" in result.stdout
    trajectory = load_trajectory(str(out))
    t = np.arange(0.0, trajectory.duration, 1e-4)
    p, p_dot, _ = trajectory.evaluate(t)
    low, high = np.array(WAYPOINT_BOX).T
    assert ((p >= low - 1e-12) & (p <= high + 1e-12)).all()
    assert np.linalg.norm(p_dot, axis=1).max() <= DEFAULT_SPEED_LIMIT * (1 + 1e-6)


def test_a_noise_free_log_fitted_by_its_own_model_raises_no_whiteness_alarm():
    """The residual of a log without encoders or noise, fitted from its own robot, is
    rounding (1e-15 rad) and correlated (0.88 at lag 1): it warned that the model misses
    something. Below 1 % of the measurement floor the test is not run."""
    clean = {name: value for name, value in REAL.items()
             if name not in ("encoder_counts", "noise_std")}  # fmt: skip
    run = RunSpec(params=ROBOT_FILE, duration=3.0, **clean).resolve()
    result = simulate(run.robot, run.settings)
    log = RunLog("clean", result.t, result.voltage, "voltage", result.measured_theta1(),
                 ("theta1_1", "theta1_2", "theta1_3"), ())  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentificationWarning)
        fit = identify([log], run.robot.params, ["m_p", "viscous"], K_m=run.settings.motor.K_m)
    assert fit.estimates["m_p"].value == pytest.approx(run.robot.params.m_p, rel=1e-9)
    assert fit.whiteness is not None and fit.whiteness.largest > 0.5  # correlated rounding


def test_excitation_candidates_keep_the_box_and_the_speed_limit_as_drawn():
    """The candidates come out within `WAYPOINT_BOX` and the speed limit at every 0.1 ms,
    their transfers included (each piece whose transfer breaks one is drawn again): before,
    the search drew pieces blind and dropped the candidates that broke them afterwards, 35 of
    48 at 10 s. At most one of 12 gives up (no piece found)."""
    rng = np.random.default_rng(5)
    low, high = np.array(WAYPOINT_BOX).T
    drawn = [candidate_tables(rng, 10.0, DEFAULT_SPEED_LIMIT) for _ in range(12)]
    kept = [tables for tables in drawn if tables is not None]
    assert len(kept) >= 11
    for tables in kept:
        trajectory = trajectory_from_tables(tables, "candidate")
        assert trajectory.duration >= 10.0
        p, p_dot, _ = trajectory.evaluate(np.arange(0.0, trajectory.duration, 1e-4))
        assert ((p >= low - 1e-12) & (p <= high + 1e-12)).all()
        assert np.linalg.norm(p_dot, axis=1).max() <= DEFAULT_SPEED_LIMIT * (1 + 1e-6)


def test_cli_excite_refuses_a_bad_speed_and_an_unknown_name(tmp_path):
    out = tmp_path / "e.toml"
    result = run_cli("excite", "--names", "m_p", "--speed-limit", "0", "--out", str(out))
    assert result.returncode == 2 and "--speed-limit 0.0: it must be > 0" in result.stderr
    result = run_cli("excite", "--names", "mass", "--out", str(out))
    assert result.returncode == 2 and "--names mass: not a parameter a fit can" in result.stderr
    assert not out.exists()
    result = run_cli("excite", "--names", "m_p", "--out", str(tmp_path))  # before the search
    assert result.returncode == 2 and result.stdout == ""
    instead = f"give the file's name (--out {tmp_path / 'excitation.toml'})"
    assert f"--out {tmp_path} is a folder: {instead}" in result.stderr


def test_an_estimate_pushed_past_its_bound_warns_what_to_do(files):
    """A start whose Coulomb torque is far too high, held there: the logs want a negative
    viscous coefficient to make up for it, and get 0 with the warning; the residual, far
    above the logs' measurement floor, says the model misses something too."""
    friction = Friction(viscous=0.004, coulomb=0.08, static=0.08, stribeck_velocity=0.05)
    wrong = _robot(**TRUE).replace(friction=friction)
    with (
        pytest.warns(IdentificationWarning, match=r"x the logs' measurement floor"),
        pytest.warns(
            IdentificationWarning, match=r"viscous = .* within a standard error .* bound 0"
        ),
    ):
        result = identify([_log(files / "truth.toml", 0, 2.0)], wrong, ["viscous"], K_m=0.99)
    estimate = result.estimates["viscous"]
    assert estimate.value < estimate.standard_error  # held near 0 by the bound


def test_two_logs_fit_together_and_a_short_held_tail_is_refused(files, short_log, start):
    """Two logs of one robot (their own noise) give smaller standard errors than one; a
    holdout that leaves fewer rows than a segment needs is refused before the fit."""
    other = _log(files / "truth.toml", 1, 2.0)
    one = identify([short_log], start, ["m_p", "I_m"], K_m=0.99)
    both = identify([short_log, other], start, ["m_p", "I_m"], K_m=0.99)
    for name in ("m_p", "I_m"):
        assert both.estimates[name].standard_error < 0.85 * one.estimates[name].standard_error
    with pytest.raises(ParameterError, match=r"--holdout 0\.005 keeps 10 rows out, too few"):
        identify([short_log], start, ["m_p"], K_m=0.99, holdout=0.005)


def test_a_torque_log_fits_without_k_m_and_static_follows_coulomb_per_joint(files, short_log):
    """Driven by the torques the logged run applied (tau = K_m V), the same estimates come
    back without K_m; where the start has no static torque, estimating coulomb with
    static_1 moves static_2 and static_3 with coulomb (the file's rule), not static_1; a
    start with a static torque of its own holds it."""
    torque = RunLog("torques", short_log.t, 0.99 * short_log.inputs, "tau", short_log.theta,
                    short_log.angle_columns, ())  # fmt: skip
    start = _robot(m_p=0.413, I_m=0.00434, viscous=0.004, coulomb=0.025)
    by_voltage = identify([short_log], start, ["m_p", "I_m"], K_m=0.99)
    by_torque = identify([torque], start, ["m_p", "I_m"], K_m=5.0)  # K_m is not read
    for name in ("m_p", "I_m"):
        assert by_torque.estimates[name].value == pytest.approx(
            by_voltage.estimates[name].value, rel=1e-9
        )
    follows = start.replace(friction=Friction(viscous=0.004, coulomb=0.025))
    moved = _entries_of("coulomb", follows, ["coulomb", "static_1"])
    assert moved == ["coulomb_1", "coulomb_2", "coulomb_3", "static_2", "static_3"]
    assert _entries_of("coulomb", start, ["coulomb"]) == ["coulomb_1", "coulomb_2", "coulomb_3"]


def test_a_fit_that_did_not_converge_fails_and_recommends_nothing(
    tmp_path, short_log, files, monkeypatch, capsys
):
    """Stopped after one iteration, the fit is no answer: the API raises FitFailedError
    holding the point it reached; the command prints that point, writes only its record
    (status "failed"), no identified.toml and no "run it", and ends with status 4 (the work
    ran and failed, README), its reason in one line. Without the cap the same fit works."""
    from maryland import FitFailedError
    from maryland.runtime.cli.main import main
    from maryland.runtime.studies import identification

    monkeypatch.setattr(identification, "MAX_ITERATIONS", 1)
    start = Params.from_toml(files / "start.toml")
    with pytest.raises(FitFailedError, match="did not converge in 1 iterations") as failed:
        identify([short_log], start, ["m_p", "viscous"], K_m=0.99)
    assert not failed.value.result.converged
    assert set(failed.value.result.estimates) == {"m_p", "viscous"}
    rows = np.column_stack([short_log.t, short_log.inputs, short_log.theta])
    path = _write(tmp_path / "log.csv", COLUMNS, rows.tolist())
    out = tmp_path / "out"
    status = main(["identify", str(path), "--params", str(files / "start.toml"),
                   "--estimate", "m_p", "viscous", "--out", str(out)])  # fmt: skip
    printed = capsys.readouterr()
    assert status == 4 and "did NOT converge" in printed.out and "run it" not in printed.out
    assert printed.err.count("\n") == 1 and "did not converge in 1 iterations" in printed.err
    assert sorted(p.name for p in out.iterdir()) == ["identification.json"]
    record = json.loads((out / "identification.json").read_text())
    assert record["status"] == "failed" and "did not converge" in record["failure"]
    monkeypatch.undo()
    assert main(["identify", str(path), "--params", str(files / "start.toml"),
                 "--estimate", "m_p", "viscous", "--out", str(out)]) == 0  # fmt: skip
    assert json.loads((out / "identification.json").read_text())["status"] == "ok"
    assert (out / "identified.toml").exists()


def test_cli_a_motor_constant_with_a_torque_log_is_refused(tmp_path, short_log):
    """The torques drive the plant: --K-m would do nothing (README: an option that would be
    ignored is an error)."""
    rows = np.column_stack([short_log.t, 0.99 * short_log.inputs, short_log.theta])
    header = ["t", "tau_1", "tau_2", "tau_3", "theta1_1", "theta1_2", "theta1_3"]
    path = _write(tmp_path / "torques.csv", header, rows.tolist())
    result = run_cli("identify", str(path), "--estimate", "m_p", "--K-m", "0.99",
                     "--out", str(tmp_path / "out"))  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "maryland: error: --K-m 0.99: the logs give the torques, which drive the plant "
        "without a motor constant; leave --K-m out"
    )
    assert not (tmp_path / "out").exists()


def test_one_names_excitation_is_chosen_by_its_information(files):
    """One name's condition number is 1 on every run, so choosing by it kept the first
    candidate whatever came after; by log det the search of eight finds a run that tells
    more about m_p than the first candidate alone (of eight: some leave the box or the
    speed limit and are dropped)."""
    from maryland.runtime.studies.excitation import excite

    run = RunSpec(params=ROBOT_FILE, voltage_limit=24.0, **REAL).resolve()
    first = excite(run.robot, run.settings, ["m_p"], duration=4.0, candidates=1, seed=2)
    eight = excite(run.robot, run.settings, ["m_p"], duration=4.0, candidates=8, seed=2)
    assert first.information.condition == eight.information.condition == 1.0
    assert eight.information.log_det > first.information.log_det


def test_the_same_log_given_twice_warns_that_its_errors_shrink_for_nothing(short_log, start):
    """Counted twice, a log shrinks every standard error by sqrt(2) (shown) and tells
    nothing new: a warning names the pair."""
    once = identify([short_log], start, ["m_p"], K_m=0.99)
    with pytest.warns(IdentificationWarning, match=r"logs 1 \(simulated\) and 2 \(simulated\) "
                      r"are the same run: .* sqrt\(2\)"):  # fmt: skip
        twice = identify([short_log, short_log], start, ["m_p"], K_m=0.99)
    ratio = once.estimates["m_p"].standard_error / twice.estimates["m_p"].standard_error
    assert ratio == pytest.approx(math.sqrt(2), rel=0.02)


def test_a_coulomb_torque_stays_below_a_held_static_one_during_the_fit(tmp_path):
    """static >= coulomb is a bound of the fit, not a check after it: with static held at
    0.026 N m below the truth's Coulomb torque (0.028), the fit that would end above it
    (before: "the estimates make no robot", after the whole fit) ends below it, warned."""
    truth = _robot(m_p=0.45, I_m=0.0050, viscous=0.004, coulomb=0.028)
    (tmp_path / "truth.toml").write_text(truth.to_toml())
    log = _log(tmp_path / "truth.toml", 0, 2.0)
    base = Params.preset("maryland")
    held = Friction(viscous=0.004, coulomb=0.015, static=0.026, stribeck_velocity=0.05)
    start = base.replace(name="start", m_p=0.45, I_m=0.0050, friction=held)
    with pytest.warns(IdentificationWarning, match="breakaway is at least sliding"):
        result = identify([log], start, ["coulomb"], K_m=0.99)
    assert 0.015 < result.estimates["coulomb"].value < 0.026
    assert result.params.friction.breakaway == (0.026, 0.026, 0.026)


def test_a_residual_well_above_the_measurement_floor_warns(short_log, truth):
    """The floor from the log's own second differences is what a right model leaves (RMS
    within 2 % of it here, the friction held at the truth's); an unmodelled 20 Hz wobble of
    1 mrad on the angles, which no parameter absorbs, leaves several times it, and the fit
    says so."""
    start = truth.replace(m_p=0.413, I_m=0.00434)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentificationWarning)  # none on the right model
        right = identify([short_log], start, ["m_p", "I_m"], K_m=0.99)
    assert right.rms_fit_rad == pytest.approx(right.measurement_floor_rad, rel=0.02)
    wobble = 1e-3 * np.sin(2 * np.pi * 20.0 * short_log.t)[:, None]
    shaken = RunLog("shaken", short_log.t, short_log.inputs, "voltage", short_log.theta + wobble,
                    short_log.angle_columns, ())  # fmt: skip
    with pytest.warns(IdentificationWarning, match=r"the residuals are not white"):
        with pytest.warns(IdentificationWarning, match=r"x the logs' measurement floor .* the "
                          r"model misses something"):  # fmt: skip
            wrong = identify([shaken], start, ["m_p", "I_m"], K_m=0.99)
    assert wrong.rms_fit_rad > 2.0 * wrong.measurement_floor_rad


def test_a_long_logs_fit_starts_on_a_subset_and_ends_where_the_whole_fit_does(
    monkeypatch, files, start
):
    """A fit of many segments first fits an evenly spread subset, then every row from
    there (fewer passes over a long log): the same minimum as the fit of every row from the
    start, to 0.001 standard errors, and the progress says which part each iteration fit.
    The threshold lowered so that 6 s of log (24 segments) take that path."""
    log = _log(files / "truth.toml", 3, 6.0)
    whole = identify([log], start, NAMES, K_m=0.99)
    monkeypatch.setattr(identification, "COARSE_SEGMENTS", 8)
    parts: list[str] = []
    staged = identify([log], start, NAMES, K_m=0.99, progress=lambda i, r, p: parts.append(p))
    assert parts[0] == "the start: one segment in 3, 8 of 24" and parts[-1] == ""
    for name in NAMES:
        one, two = whole.estimates[name], staged.estimates[name]
        assert abs(one.value - two.value) < 1e-3 * one.standard_error, name
        assert two.standard_error == pytest.approx(one.standard_error, rel=1e-6)


def test_static_and_coulomb_estimated_together_stay_in_order_during_the_fit(tmp_path):
    """Estimated together, the static torque is fitted as its excess over the Coulomb one,
    bounded by 0: on a robot with no Stribeck peak (static = Coulomb) the free fit of this
    log ends with static below Coulomb (before: "the estimates make no robot", after the
    whole fit); now it ends at the bound, warned, a robot, with the intervals in the
    names' own terms."""
    base = Params.preset("maryland")
    flat = Friction(viscous=0.004, coulomb=0.025, static=0.025, stribeck_velocity=0.05)
    (tmp_path / "truth.toml").write_text(base.replace(name="flat", friction=flat).to_toml())
    log = _log(tmp_path / "truth.toml", 1, 2.0)
    peaked = Friction(viscous=0.004, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
    start = base.replace(name="start", friction=peaked)
    with pytest.warns(IdentificationWarning, match=r"static - coulomb = .* within a standard "
                      r"error .* of its bound 0"):  # fmt: skip
        result = identify([log], start, ["coulomb", "static"], K_m=0.99)
    coulomb, static = result.estimates["coulomb"], result.estimates["static"]
    assert 0.0 <= static.value - coulomb.value < 1e-6
    assert coulomb.value == pytest.approx(0.025, abs=3 * coulomb.standard_error)
    assert static.standard_error > coulomb.standard_error > 0  # the excess's error adds
    assert result.params.friction.breakaway[0] == pytest.approx(static.value)


def test_times_in_ms_and_uneven_times_are_named_for_what_they_are(short_log, start):
    """A log whose simulation fails from the start names its rows and the cause its times
    show (before: "a segment left the workspace (check ... angles in rad, inputs in V)"):
    times in ms. Every other row missing from the first second (2 ms steps in a 1 ms log)
    fits, but holds the wrong inputs there: warned with the first gap (before: only the
    residual's warning, which does not say why)."""
    in_ms = RunLog("ms", short_log.t * 1e3, short_log.inputs, "voltage", short_log.theta,
                   short_log.angle_columns, ())  # fmt: skip
    with pytest.raises(IdentificationError, match=r"rows 1 to 250: its rows are 1 s apart .*"
                       r"times in ms\? t must be in s"):  # fmt: skip
        identify([in_ms], start, ["m_p"], K_m=0.99)
    keep = np.ones(len(short_log), dtype=bool)
    keep[:1000:2] = False
    thinned = RunLog("thinned", short_log.t[keep], short_log.inputs[keep], "voltage",
                     short_log.theta[keep], short_log.angle_columns, ())  # fmt: skip
    with pytest.warns(IdentificationWarning, match=r"x the logs' measurement floor"):
        with pytest.warns(IdentificationWarning, match=r"log 1 \(thinned\): 499 row "
                          r"interval\(s\) over 1\.5x its median 0\.001 s, the first 0\.002 "
                          r"s before row 2 .* split the log at the gaps"):  # fmt: skip
            identify([thinned], start, ["m_p"], K_m=0.99)


def test_a_wrong_geometry_under_the_floors_warning_is_caught_by_the_residuals_whiteness(
    files, truth
):
    """b 1 % long, 6 s of the paper run: the residual stays under twice the measurement
    floor (no warning from it), but what it leaves is a slowly varying error, not the
    encoders' and the noise's: the Ljung-Box test warns (lag-1 autocorrelation above 0.5),
    where on the right geometry the residuals are white (|autocorrelation| < 0.05, no
    warning) and the record holds both."""
    log = _log(files / "truth.toml", 0, 6.0)
    start = truth.replace(m_p=0.413, I_m=0.00434)
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentificationWarning)
        right = identify([log], start, ["m_p", "I_m"], K_m=0.99)
    assert abs(right.whiteness.autocorrelation[0]) < 0.05 and right.whiteness.p_value > 1e-3
    with pytest.warns(IdentificationWarning, match=r"the residuals are not white .* lag 1 "
                      r"\+0\.[5-9].*Ljung-Box"):  # fmt: skip
        wrong = identify(
            [log], start.replace(b=tuple(1.01 * b for b in start.b)), ["m_p", "I_m"], K_m=0.99
        )
    assert wrong.rms_fit_rad < 2.0 * wrong.measurement_floor_rad  # the floor alone is silent
    assert wrong.record()["residual_whiteness"]["p_value"] < 1e-3


def test_a_fit_that_runs_far_out_fails_with_its_reason_not_a_linear_algebra_error(files):
    """From a start 2x to 25x off (found by review), the fit runs to states and names whose
    sensitivities overflow: before, numpy's LinAlgError (an internal error on the command
    line); now a failed fit saying so."""
    from maryland import FitFailedError

    log = _log(files / "truth.toml", 3, 4.0)
    base = Params.preset("maryland")
    far = Friction(viscous=0.001, coulomb=0.001, static=0.1, stribeck_velocity=0.05)
    start = base.replace(name="far", m_p=0.9, I_m=0.01, friction=far)
    with pytest.raises(FitFailedError, match=r"sensitivities are not finite|did not converge|"
                       r"cannot separate"):  # fmt: skip
        identify([log], start, ["m_p", "I_m", "viscous", "coulomb", "static"], K_m=0.99)


@pytest.mark.parametrize("built", [False, True], ids=["drawing", "built"])
def test_the_four_masses_together_are_refused_even_on_a_built_robot(built):
    """m_a, m_b, m_p and I_m reach the dynamics through three combinations; a built robot's
    limbs (a_i tenths of a millimetre apart) separate them on paper only, so the check reads
    the limbs' mean a and refuses the four on either; three of them pass."""
    from helpers import built_params
    from maryland import Params
    from maryland.runtime.studies.identification import check_names

    params = built_params() if built else Params.preset("maryland")
    with pytest.raises(ParameterError, match="any data sees 3 combinations of these 4"):
        check_names(["m_a", "m_b", "m_p", "I_m"], params, "voltage")
    check_names(["m_a", "m_p", "I_m"], params, "voltage")
