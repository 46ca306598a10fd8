"""``maryland plan``: its files, the trajectory simulate runs, the closed-loop check, the
Adept cycle, and bad input in one line with nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from helpers import run_cli
from maryland import RunSpec, simulate
from maryland.runtime.sim.setup.trajectory import trajectory_from_toml

FRICTION_ROBOT = str(Path(__file__).parents[3] / "scripts" / "maryland-friction.toml")
ARMATURE = ["--armature", "1", "0.001", "0.5", "0.5"]


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    """The README's line: 0.2 m across at z = 0.3 m, the robot with friction, 24 V."""
    folder = tmp_path_factory.mktemp("plan") / "plan"
    result = run_cli("plan", "--line", "-0.1", "0", "0.3", "0.1", "0", "0.3",
                     "--params", FRICTION_ROBOT, "--out", str(folder))  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "duration" in result.stdout and "binding: voltage_1" in result.stdout
    return folder


def test_the_plan_writes_its_record_trajectory_and_picture(planned):
    record = json.loads((planned / "plan.json").read_text())
    grid, samples = record["grid"], record["samples"]
    assert len(grid["s"]) == len(grid["s_dot"]) == len(grid["s_ddot"]) + 1
    assert len(grid["active"]) == len(grid["s_ddot"])
    assert grid["s_dot"][0] == grid["s_dot"][-1] == 0.0
    t = np.array(samples["t"])
    assert samples["rate_Hz"] == 1000.0 and np.allclose(np.diff(t)[:-1], 1e-3)
    assert t[-1] == pytest.approx(record["duration_s"], rel=1e-12)
    voltage = np.array(samples["voltage"])
    assert voltage.shape == (len(t), 3) and np.abs(voltage).max() <= 24.0 * (1 + 1e-9)
    for name in ("p", "p_dot", "p_ddot", "theta1_dot"):
        assert np.array(samples[name]).shape == (len(t), 3)
    assert (planned / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_runs_the_planned_trajectory(planned):
    """The trajectory file is the plan's motion (a ``path`` segment), and ``simulate`` runs it
    to its end: the reference starts and ends at the line's ends, at rest."""
    trajectory = trajectory_from_toml(planned / "trajectory.toml")
    record = json.loads((planned / "plan.json").read_text())
    assert trajectory.duration == pytest.approx(record["duration_s"], rel=1e-12)
    run = RunSpec(params=Path(FRICTION_ROBOT), trajectory=planned / "trajectory.toml",
                  voltage_limit=24.0, feedforward="computed-torque").resolve()  # fmt: skip
    result = simulate(run.robot, run.settings)
    np.testing.assert_allclose(result.p_ref[0], [-0.1, 0, 0.3], atol=1e-12)
    np.testing.assert_allclose(result.p_ref[-1], [0.1, 0, 0.3], atol=1e-12)
    assert result.t[-1] == pytest.approx(record["duration_s"], abs=1e-3)


def test_the_check_at_the_readmes_margin_keeps_the_supply(tmp_path):
    """The README's Adept cycle with the armature at --margin 0.3 and computed-torque
    feedforward: the closed loop never reaches the 24 V supply and tracks within 1 mm;
    without a margin it saturates (measured: 0 % against 76 % of the time at the limit)."""
    results = {}
    for margin in ("0", "0.3"):
        folder = tmp_path / margin
        result = run_cli("plan", "--cycle", "adept", "--params", FRICTION_ROBOT, *ARMATURE,
                         "--margin", margin, "--check", "--feedforward", "computed-torque",
                         "--out", str(folder))  # fmt: skip
        assert result.returncode == 0, result.stderr
        results[margin] = json.loads((folder / "plan.json").read_text())
    held, full = results["0.3"]["check"], results["0"]["check"]
    assert held["saturated_fraction"] == 0.0 and held["peak_voltage_V"] < 24.0
    assert held["max_position_error_m"] < 1e-3
    assert full["saturated_fraction"] > 0.1
    cycle = results["0.3"]["cycle"]
    assert cycle["cycles_per_minute"] == pytest.approx(60 / results["0.3"]["duration_s"])
    assert cycle["without"]["ignored"] == ["back-emf", "friction"]
    assert cycle["without"]["peak_voltage_V"] > 24.0  # the naive plan needs more than it has
    assert cycle["without"]["cycles_per_minute"] > cycle["cycles_per_minute"]


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--line", "0", "0", "0.3", "0.6", "0", "0.3"], "the path leaves the workspace at s ="),
        (["--line", "0", "0", "0.3", "0", "0", "0.3"], "are the same point"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--voltage-limit", "0.5"],
         "the motors cannot hold the platform on the path: at s = 0.2 m"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--margin", "1"],
         "margin = 1.0: the fraction of the voltage held back is in [0, 1)"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--speed-limit", "-1e-3"],
         "speed limit = -0.001 m/s must be > 0"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--gains", "1", "2", "3"],
         "--gains is a setting of the closed loop, which only --check runs"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--ignore", "back-emf"],
         "the ideal motor tau = K_m V has no back-EMF"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--points", "3"],
         "points = 3: a plan's grid needs a whole number >= 10"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--voltage-limit", "inf"],
         "nothing limits the motion's speed"),
        (["--path", "missing.toml"], "missing.toml"),
        (["--line", "-0.1", "0", "0.3", "0.1", "0", "0.3", "--out", "{file}"],
         "is a file, not a folder"),
    ],
    ids=["workspace", "zero-length", "hold", "margin", "negative", "check-only", "no-emf",
         "points", "unlimited", "missing", "out"],
)  # fmt: skip
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, arguments, message):
    (tmp_path / "a_file").write_text("")
    filled = [a.format(file=tmp_path / "a_file") for a in arguments]
    result = run_cli("plan", *filled, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("waypoints = [[-0.05, 0, 0.3], [0.05, 0, 0.3], [0.05, 0.05, 0.3]]\nblend_radius = 0.2",
         "blend_radius = 0.2 m does not fit the leg from waypoint 1 to 2"),
        ("waypoints = [[0, 0, 0.3]]", "a path needs at least two [x, y, z] points"),
        ("waypoints = [[0, 0, 0.3], [0.05, 0, 0.3]]\nblend_radius = -0.01",
         "blend_radius = -0.01 m must be finite and >= 0"),
        ("waypoints = [[0, 0, 0.3], [0.05, 0, 0.3]]\nblend = 0.01", "unknown key blend"),
        ('waypoints = [[0, 0, "a"], [0.05, 0, 0.3]]', "must be [x, y, z] rows of numbers"),
    ],
    ids=["blend", "one-point", "negative", "typo", "text"],
)  # fmt: skip
def test_a_bad_path_file_is_named_with_its_own_fault(tmp_path, text, message):
    """Each mistake in a path file names itself (a blend radius that does not fit once read
    as 'must be rows of numbers')."""
    (tmp_path / "path.toml").write_text(text + "\n")
    result = run_cli("plan", "--path", "path.toml", cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "path.toml: " in result.stderr and message in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["path.toml"]
