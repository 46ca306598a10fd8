"""The FMU export: FMPy's validation, a replay of a run's torques (and voltages) through
FMPy's simulate_fmu, tunable parameters, the standard's headers, bad input."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from helpers import run_cli
from maryland import RunSpec, simulate
from maryland.runtime.interop.fmu import SOURCE, WRAPPER_SOURCE
from maryland.runtime.model.params import PARAM_NAMES, Friction, Params

#: The robot the replays run: the preset with friction and another payload (the FMU is
#: exported for the preset, so its parameters are set through the FMU).
FRICTION = Friction(viscous=(0.004, 0.004, 0.004), coulomb=(0.025, 0.025, 0.025))
#: The replayed robot's encoder zeros, rad (set through the FMU as its geometry).
ZEROS = (0.0, 0.004, -0.003)
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fsyntax-only"]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """The preset's FMU with torque and with voltage inputs, written by the command."""
    folder = tmp_path_factory.mktemp("fmu")
    written = {}
    for inputs in ("tau", "voltage"):
        path = folder / f"{inputs}.fmu"
        result = run_cli("export-fmu", "--inputs", inputs, "--out", str(path))
        assert result.returncode == 0, result.stderr
        assert "FMI 2.0 co-simulation" in result.stdout
        written[inputs] = path
    return written


@pytest.mark.parametrize("inputs", ["tau", "voltage"])
def test_fmpy_validates_the_fmu(fmus, inputs):
    assert validate_fmu(str(fmus[inputs])) == []


def test_the_fmu_is_reproducible(fmus, tmp_path):
    again = tmp_path / "again.fmu"
    assert run_cli("export-fmu", "--out", str(again)).returncode == 0
    assert again.read_bytes() == fmus["tau"].read_bytes()


@pytest.mark.parametrize("inputs", ["tau", "voltage"])
def test_a_replay_of_a_runs_inputs_reproduces_the_run(fmus, tmp_path, inputs):
    """A discrete-PID run at 1 kHz on the 1 ms step (its voltage held over each step) of a
    robot with friction and a heavier payload, 1 s; its torques (or voltages) replayed
    through FMPy's simulate_fmu, the robot's parameters set through the FMU: the platform
    and the angles within 1e-9 (measured 6e-16: the same RK4 of the same model), and the
    encoders' readings the angles less the robot's zeros."""
    robot = Params.preset("maryland").replace(friction=FRICTION, m_p=0.45, zero_offset=ZEROS)
    (tmp_path / "robot.toml").write_text(robot.to_toml())
    run = RunSpec(params=tmp_path / "robot.toml", mode="discrete", rate=1000.0, duration=1.0)
    resolved = run.resolve()
    result = simulate(resolved.robot, resolved.settings)
    signal = result.tau if inputs == "tau" else result.voltage
    table = np.zeros(len(result.t), dtype=[("time", float)] + [(f"{inputs}_{i}", float)
                                                                for i in (1, 2, 3)])  # fmt: skip
    table["time"] = result.t
    for i in range(3):
        table[f"{inputs}_{i + 1}"] = signal[:, i]
    start = {f"p0_{a}": result.p[0, k] for k, a in enumerate("xyz")}
    start |= {f"p_dot0_{a}": result.p_dot[0, k] for k, a in enumerate("xyz")}
    start |= dict(zip(PARAM_NAMES, robot.vector(), strict=True))
    if inputs == "voltage":
        start["K_m"] = resolved.settings.motor.K_m
    outputs = [f"{name}_{i}" for name in ("theta1", "reading") for i in (1, 2, 3)]
    outputs += [f"p_{a}" for a in "xyz"]
    replay = fmpy.simulate_fmu(
        str(fmus[inputs]), start_time=0.0, stop_time=result.t[-1], step_size=1e-3,
        output_interval=1e-3, input=table, start_values=start, output=outputs,
    )  # fmt: skip
    assert len(replay) == len(result.t)
    np.testing.assert_allclose(replay["time"], result.t, rtol=0, atol=1e-12)
    p = np.stack([replay[f"p_{a}"] for a in "xyz"], axis=1)
    theta1 = np.stack([replay[f"theta1_{i}"] for i in (1, 2, 3)], axis=1)
    np.testing.assert_allclose(p, result.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(theta1, result.theta1, rtol=0, atol=1e-9)
    reading = np.stack([replay[f"reading_{i}"] for i in (1, 2, 3)], axis=1)
    np.testing.assert_allclose(reading, result.theta1 - ZEROS, rtol=0, atol=1e-9)
    moved = np.abs(result.p - result.p[0]).max()
    assert moved > 0.01  # the run goes somewhere: the agreement is not of a robot at rest


def test_the_wrapper_matches_the_standards_declarations(fmus, tmp_path):
    """Built against FMI 2.0's own headers (FMPy's copy), every function's signature is
    checked by the compiler."""
    with zipfile.ZipFile(fmus["tau"]) as fmu:
        fmu.extractall(tmp_path)
    headers = Path(fmpy.__file__).parent / "c-code"
    compiler = shutil.which("gcc") or shutil.which("cc")
    done = subprocess.run(
        [compiler, *STRICT, "-DMARYLAND_FMI_HEADERS", f"-I{headers}",
         str(tmp_path / "sources" / WRAPPER_SOURCE)],
        capture_output=True, text=True, cwd=tmp_path / "sources",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "sources" / SOURCE).exists()


def _slave(path: Path, folder: Path):
    """The FMU unpacked into ``folder``, instantiated by FMPy's low-level API; its value
    references and start values by name."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    unzipped = extract(str(path), unzipdir=str(folder))
    description = read_model_description(unzipped)
    slave = FMU2Slave(
        guid=description.guid, unzipDirectory=unzipped, instanceName="robot",
        modelIdentifier=description.coSimulation.modelIdentifier,
    )  # fmt: skip
    slave.instantiate()
    variables = {v.name: v for v in description.modelVariables}
    return slave, {n: v.valueReference for n, v in variables.items()}, variables


def test_the_fmi_order_of_calls_is_kept_and_reset_restores_the_defaults(fmus, tmp_path):
    from fmpy.fmi1 import FMICallException

    slave, vr, variables = _slave(fmus["tau"], tmp_path / "unzipped")
    with pytest.raises(FMICallException):  # a step before the initialisation
        slave.doStep(0.0, 1e-3)
    slave.setReal([vr["m_p"], vr["p0_z"], vr["tau_1"]], [0.6, 0.3, 0.1])
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    with pytest.raises(FMICallException):  # the geometry is fixed now
        slave.setReal([vr["a_1"]], [0.3])
    slave.setReal([vr["m_p"]], [0.5])  # a mass is tunable
    slave.doStep(0.0, 1e-3)
    slave.reset()
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    names = ("m_p", "p0_z", "tau_1")
    defaults = [float(variables[n].start) for n in names]
    assert slave.getReal([vr[n] for n in names]) == defaults
    slave.terminate()
    slave.freeInstance()


@pytest.mark.parametrize("inputs", ["tau", "voltage"])
def test_the_default_experiment_holds_the_platform_at_its_start(fmus, inputs):
    """The inputs' start values are the gravity torques at the start (voltages: over K_m):
    the FMU's own experiment (1 s) ends where it began, to 1e-9 m."""
    result = fmpy.simulate_fmu(str(fmus[inputs]), output=["p_x", "p_y", "p_z"])
    assert result["time"][-1] == pytest.approx(1.0)
    p = np.stack([result[f"p_{a}"] for a in "xyz"], axis=1)
    np.testing.assert_allclose(p, np.broadcast_to(p[0], p.shape), rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("start", "logged"),
    [
        ({"m_p": -1.0}, "the parameter m_p = -1 must be finite and > 0"),
        ({"viscous_2": -0.1}, "the parameter viscous_2 = -0.1 must be finite and >= 0"),
        (
            {"coulomb_1": 0.02, "static_1": 0.01},
            "static_1 = 0.01 N m must be >= coulomb_1 = 0.02 N m (breakaway is at least sliding)",
        ),
        ({"step": 1e-12}, "more than 1e6 RK4 steps"),
    ],
)
def test_a_bad_parameter_is_refused_by_name(fmus, start, logged, capfd):
    with pytest.raises(Exception, match="failed with status 3"):
        fmpy.simulate_fmu(str(fmus["tau"]), stop_time=0.01, start_values=start)
    assert logged in capfd.readouterr().out


def test_a_limbs_angle_must_stay_a_unit_pair(fmus, tmp_path):
    from fmpy.fmi1 import FMICallException

    slave, vr, _ = _slave(fmus["tau"], tmp_path / "unzipped")
    slave.setReal([vr["cos_phi_1"]], [0.5])
    slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        slave.exitInitializationMode()
    slave.freeInstance()


def test_an_unreachable_start_fails_with_a_logged_reason(fmus):
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        fmpy.simulate_fmu(str(fmus["tau"]), stop_time=0.01, start_values={"p0_z": 2.0})


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--out", "{folder}"], "is a folder"),
        (["--out", "{file}/robot.fmu"], "is a file, not a folder"),
        (["--out", "{folder}/robot.zip"], "ends in .fmu"),
        (["--inputs", "voltage", "--K-m", "-1"], "K_m = -1 N m/V must be"),
        (["--K-m", "0.5"], "--K-m is the voltage inputs' motor constant"),
        (["--inputs", "current"], "invalid choice: 'current'"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, arguments, message):
    (tmp_path / "a_file").write_text("")
    filled = [a.format(folder=tmp_path, file=tmp_path / "a_file") for a in arguments]
    result = run_cli("export-fmu", *filled, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) <= 3  # argparse adds its usage lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_a_mass_set_while_stepping_changes_the_motion(fmus, tmp_path):
    """m_p is tunable: set to 0.6 kg after 0.1 s of the default experiment (the inputs hold
    the preset's 0.413 kg at rest), the platform sinks under the heavier load within the
    next 0.2 s, where the unchanged FMU stays put (to 1e-9 m)."""
    positions = {}
    for changed in (False, True):
        slave, vr, variables = _slave(fmus["tau"], tmp_path / f"unzipped-{changed}")
        start = np.array([float(variables[f"p0_{a}"].start) for a in "xyz"])
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        t = 0.0
        for k in range(300):
            if changed and k == 100:
                slave.setReal([vr["m_p"]], [0.6])
            slave.doStep(t, 1e-3)
            t += 1e-3
        positions[changed] = np.array(slave.getReal([vr["p_x"], vr["p_y"], vr["p_z"]]))
        slave.terminate()
        slave.freeInstance()
    np.testing.assert_allclose(positions[False], start, atol=1e-9)
    assert positions[True][2] < start[2] - 1e-3  # sinks: gravity's extra 1.8 N unopposed
