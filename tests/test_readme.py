"""README's Python example runs as written, and its two commands are the ones CI uses."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
FILES = README.with_name("FILES.md")


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    for block in blocks:
        exec(compile(block, str(README), "exec"), {})


def test_readme_fmu_example_runs(tmp_path):
    """The FMU lines of "In your tools", in the venv's shell (its bin first on PATH)."""
    block = README.read_text().split("<!-- fmu-example -->\n```sh\n", 1)[1].split("```", 1)[0]
    path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
    for line in block.strip().splitlines():
        done = subprocess.run(
            line, shell=True, cwd=tmp_path, env={**os.environ, "PATH": path},
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, f"{line}: {done.stderr}"
    assert (tmp_path / "robot.fmu").exists()


def test_ci_runs_the_readme_test_command():
    ci = (README.parent / ".ci" / "run").read_text()
    assert "readme_command test-command" in ci
    assert "<!-- test-command -->\n```sh\n" in README.read_text()


def _toml_block_after(heading: str) -> str:
    """The first TOML block under ``heading`` in FILES.md (the file formats)."""
    section = FILES.read_text().split(f"## {heading}\n", 1)[1]
    return re.search(r"```toml\n(.*?)```", section, flags=re.S).group(1)


def test_readme_file_formats_load_as_written(tmp_path):
    from maryland import Params, load_trajectory
    from maryland.runtime.model.params import Friction

    params = Params.from_toml_string(_toml_block_after("Parameter files"))
    friction = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
    assert params == Params.preset("maryland").replace(name=params.name, friction=friction)
    path = tmp_path / "example.toml"
    path.write_text(_toml_block_after("Trajectory files"))
    trajectory = load_trajectory(str(path))
    assert trajectory.name == "square-ish" and len(trajectory.pieces) == 5


def test_the_licence_file_is_the_one_pyproject_declares():
    import tomllib

    project = tomllib.loads((README.parent / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (README.parent / "LICENSE").read_text().startswith("MIT License\n")


def test_readme_sweep_file_is_a_valid_sweep_and_the_tours_file(tmp_path):
    """FILES.md's "Sweep files" block loads as a sweep, and the tour's
    scripts/monte-carlo.toml is it (before: the tour named a file a newcomer did not have)."""
    from maryland.runtime.studies.sweep import SweepSpec

    block = _toml_block_after("Sweep files")
    shipped = (README.parent / "scripts" / "monte-carlo.toml").read_text()
    assert "maryland sweep scripts/monte-carlo.toml" in README.read_text()
    header, _, body = shipped.partition("[base]")
    assert "[base]" + body == block
    assert all(line.startswith("# ") for line in header.splitlines())
    path = tmp_path / "monte-carlo.toml"
    path.write_text(block)
    spec = SweepSpec.from_toml(path)
    assert spec.design.size == 1000 and spec.design.names == ["m_p", "K_m"]
    assert spec.settings.controller.voltage_limit == 24.0


def test_readme_stays_a_newcomers_page():
    lines = README.read_text().splitlines()
    assert len(lines) < 450, f"README has {len(lines)} lines: move detail beside its code"


def test_readme_excite_then_identify_workflow_runs_and_finds_the_robot(tmp_path):
    """The commands of "Identifying a real robot" as written (continuation lines joined),
    in the venv's shell beside a link to scripts/: each exits 0, and the fit from the guess
    (10 % off in the masses, a third off in the friction) finds the robot the simulator
    played, scripts/maryland-friction.toml: the masses to 0.1 %, the friction to 5 %."""
    from maryland import Params

    text = README.read_text().split("<!-- identify-example -->\n```sh\n", 1)[1]
    commands = text.split("```", 1)[0].replace("\\\n", " ").strip().splitlines()
    assert [c.split()[1] for c in commands] == ["excite", "simulate", "identify"]
    (tmp_path / "scripts").symlink_to(README.parent / "scripts")
    path = f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
    for command in commands:
        done = subprocess.run(
            command, shell=True, cwd=tmp_path, env={**os.environ, "PATH": path},
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert done.returncode == 0, f"{command}: {done.stderr}"
    found = Params.from_toml(tmp_path / "identify-out" / "identified.toml")
    robot = Params.from_toml(README.parent / "scripts" / "maryland-friction.toml")
    assert found.m_p == pytest.approx(robot.m_p, rel=1e-3)
    assert found.I_m == pytest.approx(robot.I_m, rel=1e-3)
    for key in ("viscous", "coulomb", "breakaway"):
        assert getattr(found.friction, key) == pytest.approx(getattr(robot.friction, key), rel=0.05)
