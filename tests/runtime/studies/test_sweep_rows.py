"""A sweep's row is the single run of its settings: the numeric settings swept by name."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import run_cli
from maryland import StepLimitError, load_sweep, simulate
from maryland.runtime.loop.metrics import METRIC_COLUMNS
from maryland.runtime.sim.run_spec import RunSpec
from maryland.runtime.studies.sweep import SweepSpec, run_sweep

TRAJECTORY = """
[[segment]]
type = "hold"
point = [0, 0, 0.3]
duration = 0.2
[[segment]]
type = "line"
start = [0, 0, 0.3]
end = [0.03, 0.02, 0.26]
duration = 0.8
"""


def _sweep(tmp_path, base: str, factors: dict[str, list[float]]):
    (tmp_path / "line.toml").write_text(TRAJECTORY)
    text = f'[base]\ntrajectory = "line.toml"\n{base}\n[design]\nkind = "grid"\n'
    for name, values in factors.items():
        text += f'[[factor]]\nname = "{name}"\nvalues = {values}\n'
    (tmp_path / "sweep.toml").write_text(text)
    spec = SweepSpec.from_toml(tmp_path / "sweep.toml")
    return spec, load_sweep(run_sweep(spec, tmp_path / "out")).to_pylist()


def _metrics(spec: RunSpec) -> np.ndarray:
    run = spec.resolve()
    return np.array(list(simulate(run.robot, run.settings).metrics.columns().values()))


def test_a_voltage_limit_by_motor_constant_grid_is_simulate_row_by_row(tmp_path):
    factors = {"voltage_limit": [1.5, 3.0, 24.0], "K_m": [0.8, 0.99, 1.2]}
    _, rows = _sweep(tmp_path, "", factors)
    assert [row["status"] for row in rows] == ["ok"] * 9
    for row in rows:
        alone = RunSpec(trajectory=tmp_path / "line.toml", voltage_limit=row["voltage_limit"],
                        K_m=row["K_m"])  # fmt: skip
        got = np.array([row[name] for name in METRIC_COLUMNS])
        assert got == pytest.approx(_metrics(alone), rel=1e-12, abs=0.0)


def test_the_filter_and_the_rate_of_a_discrete_controller_are_factors(tmp_path):
    base = 'mode = "discrete"\nrate = 1000.0'
    factors = {"derivative_filter": [0.0, 0.003], "rate": [500.0, 1000.0]}
    _, rows = _sweep(tmp_path, base, factors)
    assert [row["status"] for row in rows] == ["ok"] * 4
    for row in rows:
        alone = RunSpec(trajectory=tmp_path / "line.toml", mode="discrete", rate=row["rate"],
                        derivative_filter=row["derivative_filter"])  # fmt: skip
        got = np.array([row[name] for name in METRIC_COLUMNS])
        assert got == pytest.approx(_metrics(alone), rel=1e-12, abs=0.0)


def test_joint_friction_factors_are_simulate_row_by_row(tmp_path):
    """Friction entries as factors (all joints, and one joint's), the gains designed once:
    each row is the single run of the robot with that friction (which moves the error)."""
    from maryland import Params
    from maryland.runtime.model.params import Friction

    factors = {"viscous": [0.0, 0.01], "coulomb": [0.0, 0.05], "stribeck_velocity_2": [0.05]}
    _, rows = _sweep(tmp_path, "gains = [10.0, 16.78, 10.03]", factors)
    assert [row["status"] for row in rows] == ["ok"] * 4
    maryland = Params.preset("maryland")
    for row in rows:
        friction = Friction(viscous=row["viscous"], coulomb=row["coulomb"],
                            stribeck_velocity=[0.1, row["stribeck_velocity_2"], 0.1])  # fmt: skip
        params = maryland.replace(friction=friction)  # static follows coulomb, as in a file
        alone = RunSpec(params=params, trajectory=tmp_path / "line.toml",
                        gains=(10.0, 16.78, 10.03))  # fmt: skip
        got = np.array([row[name] for name in METRIC_COLUMNS])
        assert got == pytest.approx(_metrics(alone), rel=1e-12, abs=0.0)
    errors = {(row["viscous"], row["coulomb"]): row["rms_error_1"] for row in rows}
    assert errors[(0.01, 0.05)] != pytest.approx(errors[(0.0, 0.0)], rel=1e-3)


def test_a_real_robots_sweep_is_simulate_with_each_rows_seed(tmp_path):
    """Friction, encoders and noise as factors of a discrete controller with a delay: each
    row records its noise seed, and simulate with it (the scalar build; the sweep ran the
    lanes) gives the row's numbers, bit for bit where quantisation would amplify a last-bit
    difference into a count."""
    from maryland import Params
    from maryland.runtime.model.params import Friction

    base = (
        'mode = "discrete"\nrate = 1000.0\nderivative_filter = 0.002\ndelay_samples = 1\n'
        "gains = [10.0, 16.78, 3.0]\nseed = 11"
    )
    factors = {
        "viscous": [0.0, 0.003], "coulomb": [0.0, 0.02], "encoder_counts": [4096, 16384],
        "noise_std": [0.0, 2e-4],
    }  # fmt: skip
    _, rows = _sweep(tmp_path, base, factors)
    assert [row["status"] for row in rows] == ["ok"] * 16
    assert len({row["seed"] for row in rows}) == 16  # each variant its own draws
    maryland = Params.preset("maryland")
    for row in rows:
        friction = Friction(viscous=row["viscous"], coulomb=row["coulomb"])
        alone = RunSpec(
            params=maryland.replace(friction=friction), trajectory=tmp_path / "line.toml",
            mode="discrete", rate=1000.0, derivative_filter=0.002, delay_samples=1,
            gains=(10.0, 16.78, 3.0), encoder_counts=int(row["encoder_counts"]),
            noise_std=row["noise_std"], seed=row["seed"],
        )  # fmt: skip
        got = np.array([row[name] for name in METRIC_COLUMNS])
        assert got == pytest.approx(_metrics(alone), rel=1e-12, abs=0.0)
    noisy = [row for row in rows if row["noise_std"] and row["viscous"] and row["coulomb"]]
    assert noisy[0]["rms_error_1"] != noisy[1]["rms_error_1"]  # independent across variants


def test_the_drivers_torque_limit_is_a_factor(tmp_path):
    _, rows = _sweep(tmp_path, "", {"torque_limit": [0.55, 0.7], "K_m": [0.9, 1.1]})
    assert [row["status"] for row in rows] == ["ok"] * 4
    for row in rows:
        alone = RunSpec(trajectory=tmp_path / "line.toml", torque_limit=row["torque_limit"],
                        K_m=row["K_m"])  # fmt: skip
        got = np.array([row[name] for name in METRIC_COLUMNS])
        # (abs: each row's gains are designed in bulk, an ulp from a single run's design,
        # and the constraint residual, 1e-17 m^2, is rounding noise)
        assert got == pytest.approx(_metrics(alone), rel=1e-12, abs=1e-15)
    assert max(row["max_abs_tau_Nm"] for row in rows) <= 0.7 * (1 + 1e-12)


def test_the_command_line_gives_the_rows_numbers(tmp_path):
    """The same, through `maryland simulate` itself, for one row."""
    _, rows = _sweep(tmp_path, "", {"voltage_limit": [2.0], "K_m": [1.3]})
    result = run_cli(
        "simulate", "--trajectory", str(tmp_path / "line.toml"), "--voltage-limit", "2",
        "--K-m", "1.3", "--no-plots", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    import json

    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert rows[0]["rms_error_1"] == pytest.approx(metrics["rms_error_rad"][0], rel=1e-12)
    assert rows[0]["max_abs_voltage_V"] == pytest.approx(metrics["max_abs_voltage_V"], rel=1e-12)


def test_a_row_that_a_single_run_refuses_fails_with_its_reason(tmp_path):
    _, rows = _sweep(tmp_path, 'mode = "discrete"\nrate = 1000.0', {"rate": [1000.0, 300.0]})
    assert rows[0]["status"] == "ok"
    assert rows[1]["status"] == "failed" and "e.g. rate = 333.333333333 Hz" in rows[1]["failure"]


def test_a_row_whose_step_is_beyond_rk4s_limit_fails_with_the_limit(tmp_path):
    """K_d = 80 makes the loop's fastest eigenvalue about -3300 1/s: 1 ms is beyond RK4's
    limit, and the run would not diverge, only be wrong; its own run is refused too."""
    _, rows = _sweep(tmp_path, "", {"K_d": [10.0, 80.0]})
    assert [row["status"] for row in rows] == ["ok", "failed"]
    assert "dt = 1 ms is beyond RK4's stability limit 0.83" in rows[1]["failure"]
    designed = RunSpec(trajectory=tmp_path / "line.toml").resolve().settings.controller.gains
    alone = RunSpec(trajectory=tmp_path / "line.toml", gains=(designed.K_i, designed.K_p, 80.0))
    with pytest.raises(StepLimitError, match=r"stability limit 0\.83\d* ms"):
        _metrics(alone)


@pytest.mark.parametrize(
    ("factors", "statuses", "reason"),
    [
        ({"m_p": [0.4, -0.1, 0.0]}, ["ok", "failed", "failed"], "mass.m_p = -0.1 kg must be"),
        ({"m_a": [-1.0]}, ["failed"], "mass.m_a = -1.0 kg must be positive"),
        ({"I_m": [-0.004]}, ["failed"], "mass.I_m = -0.004 kg m^2 must be"),
        ({"R": [0.01, 0.0]}, ["ok", "failed"], "R = 0 (weight) must be a positive finite number"),
    ],
)
def test_a_bad_mass_or_weight_fails_its_row_with_its_name(tmp_path, factors, statuses, reason):
    """Whichever row comes first: the sweep goes on and names the bad value."""
    _, rows = _sweep(tmp_path, "", factors)
    assert [row["status"] for row in rows] == statuses
    assert reason in next(row["failure"] for row in rows if row["status"] == "failed")
