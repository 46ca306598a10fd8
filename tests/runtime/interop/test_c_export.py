"""The standalone C export: warning-free C99, the Python API's numbers, named failures."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from helpers import compile_shared, random_states, run_cli
from maryland import Controller, PIDGains, Sampling
from maryland.runtime.interop.c_export import README, SOURCE, STATUS_CODES, export_c
from maryland.runtime.loop.graph import PID_CONFIG
from maryland.runtime.loop.settings import flat
from maryland.runtime.model.params import PARAM_NAMES

STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]


@pytest.fixture(scope="module")
def exported(tmp_path_factory, maryland_params):
    folder = tmp_path_factory.mktemp("c-export")
    for name, data in export_c(maryland_params).items():
        (folder / name).write_bytes(data)
    return folder


def _load(files: dict[str, bytes], folder) -> ctypes.CDLL:
    """``files`` (an export) written to ``folder``, built strictly as a shared library, loaded."""
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return compile_shared(files[SOURCE].decode(), folder, STRICT, "maryland_export")


@pytest.fixture(scope="module")
def library(exported, maryland_params):
    return _load(export_c(maryland_params), exported)


class Params(ctypes.Structure):
    _fields_ = [("v", ctypes.c_double * len(PARAM_NAMES))]


class PidConfig(ctypes.Structure):
    """maryland_pid_config: `PID_CONFIG`'s settings, by name."""

    _fields_ = [(n, ctypes.c_double) for n in PID_CONFIG.names]


def _config(K_i, K_p, K_d, period=1e-3, **given) -> PidConfig:
    """A config of the gains (V/(rad s), V/rad, V s/rad) and sample period (s), the other
    settings ``given`` by name or their declared defaults (a discrete controller's)."""
    controller = Controller(PIDGains(K_i, K_p, K_d), Sampling(1000.0))
    holders = (controller.gains, controller, controller.sampling)
    values = {s.name: v for holder in holders for s, v in flat(holder)}
    values |= {"period": period, **given}
    return PidConfig(**{name: values[name] for name in PID_CONFIG.names})


class PidState(ctypes.Structure):
    """maryland_pid_state."""

    _fields_ = [(n, ctypes.c_double * 3) for n in ("integral", "error_previous", "derivative")]


def _array(values, n):
    return (ctypes.c_double * n)(*np.asarray(values, dtype=float).ravel())


@pytest.mark.parametrize("compiler", COMPILERS)
def test_the_export_compiles_warning_free_as_c99(exported, compiler):
    result = subprocess.run(
        [compiler, *STRICT, "-c", str(exported / "maryland_export.c"), "-o",
         str(exported / f"{compiler}.o")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert result.returncode == 0 and result.stderr == "", result.stderr


def test_the_functions_agree_with_the_python_api(library, maryland):
    params = Params.in_dll(library, "maryland_default_params")
    assert np.array_equal(np.array(params.v), maryland.params.vector())
    states = random_states(7, 20)
    for k in range(20):
        p, p_dot, p_ddot, tau, f_ext = (
            states[n][k] for n in ("p", "p_dot", "p_ddot", "tau", "f_ext")
        )
        theta, J = _array(np.zeros(9), 9), _array(np.zeros(9), 9)
        assert library.maryland_ik(ctypes.byref(params), _array(p, 3), theta) == 0
        assert np.allclose(np.array(theta).reshape(3, 3), maryland.ik(p), rtol=0, atol=1e-12)
        assert library.maryland_jacobian(ctypes.byref(params), _array(p, 3), J) == 0
        assert np.allclose(np.array(J).reshape(3, 3), maryland.jacobian(p), rtol=1e-12, atol=1e-12)
        out_tau, lam = _array(np.zeros(3), 3), _array(np.zeros(3), 3)
        status = library.maryland_inverse_dynamics(
            ctypes.byref(params), _array(p, 3), _array(p_dot, 3), _array(p_ddot, 3),
            _array(f_ext, 3), out_tau, lam,
        )  # fmt: skip
        expected_tau, expected_lam = maryland.inverse_dynamics(p, p_dot, p_ddot, f_ext)
        assert status == 0 and np.allclose(np.array(out_tau), expected_tau, rtol=1e-12, atol=1e-12)
        assert np.allclose(np.array(lam), expected_lam, rtol=1e-12, atol=1e-12)
        p_ddot_out = _array(np.zeros(3), 3)
        status = library.maryland_forward_dynamics(
            ctypes.byref(params), _array(p, 3), _array(p_dot, 3), _array(tau, 3), None,
            p_ddot_out, lam,
        )  # fmt: skip
        expected = maryland.forward_dynamics(p, p_dot, tau)
        assert status == 0 and np.allclose(np.array(p_ddot_out), expected, rtol=1e-12, atol=1e-12)


def _rk4_by_hand(maryland, p, p_dot, tau, h):
    """The classical RK4 step written out here over the Python API's forward dynamics."""

    def rates(x):
        return np.concatenate([x[3:], maryland.forward_dynamics(x[:3], x[3:], tau)])

    x = np.concatenate([p, p_dot])
    k1 = rates(x)
    k2 = rates(x + h / 2 * k1)
    k3 = rates(x + h / 2 * k2)
    k4 = rates(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_the_plant_step_is_rk4_of_the_forward_dynamics(library, maryland):
    params = Params.in_dll(library, "maryland_default_params")
    states = random_states(13, 10)
    p_next, p_dot_next = _array(np.zeros(3), 3), _array(np.zeros(3), 3)
    for k in range(10):
        p, p_dot, tau = (states[n][k] for n in ("p", "p_dot", "tau"))
        status = library.maryland_plant_step(
            ctypes.byref(params), _array(p, 3), _array(p_dot, 3), _array(tau, 3), None,
            ctypes.c_double(2e-3), p_next, p_dot_next,
        )  # fmt: skip
        expected = _rk4_by_hand(maryland, p, p_dot, tau, 2e-3)
        assert status == 0
        np.testing.assert_allclose(np.array(p_next), expected[:3], rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.array(p_dot_next), expected[3:], rtol=1e-12, atol=1e-12)
    # A start inside the workspace whose stages leave it (1 m/s up, over 0.3 s): the first
    # failing stage's limb, as the IK names it, and the state untouched.
    start = np.array([0.0, 0.0, 0.35])
    p_next = _array(start, 3)
    theta = _array(np.zeros(9), 9)
    beyond = library.maryland_ik(
        ctypes.byref(params), _array(start + np.array([0, 0, 0.15]), 3), theta
    )
    status = library.maryland_plant_step(
        ctypes.byref(params), _array(start, 3), _array([0, 0, 1.0], 3), _array(np.zeros(3), 3),
        None, ctypes.c_double(0.3), p_next, p_dot_next,
    )  # fmt: skip
    assert beyond != 0 and status == beyond
    assert np.array_equal(np.array(p_next), start)
    nan_tau = _array([np.nan, 0.0, 0.0], 3)
    status = library.maryland_plant_step(
        ctypes.byref(params), _array(start, 3), _array(np.zeros(3), 3), nan_tau, None,
        ctypes.c_double(1e-3), p_next, p_dot_next,
    )  # fmt: skip
    assert status == STATUS_CODES["MARYLAND_NOT_FINITE"]


def test_fk_agrees_and_fails_as_the_python_api_does(library, maryland):
    params = Params.in_dll(library, "maryland_default_params")
    p_out = _array(np.zeros(3), 3)
    for p in random_states(11, 20)["p"]:
        theta1 = maryland.ik(p)[:, 0]
        assert library.maryland_fk(ctypes.byref(params), _array(theta1, 3), p_out) == 0
        assert np.allclose(np.array(p_out), maryland.fk(theta1), rtol=0, atol=1e-12)
        assert np.allclose(np.array(p_out), p, rtol=0, atol=1e-9)
    for theta1, status in (
        ([3.0, 3.0, 3.0], "MARYLAND_FK_NOT_KNEE_OUT"),
        ([np.pi / 2] * 3, "MARYLAND_FK_BOUNDARY"),
        ([np.nan, 0.0, 0.0], "MARYLAND_NOT_FINITE"),
    ):
        assert (
            library.maryland_fk(ctypes.byref(params), _array(theta1, 3), p_out)
            == (STATUS_CODES[status])
        ), status


def test_failures_are_status_codes_naming_the_limb(library):
    params = Params.in_dll(library, "maryland_default_params")
    theta = _array(np.zeros(9), 9)
    assert (
        library.maryland_ik(ctypes.byref(params), _array([0, 0, 0.6], 3), theta)
        == (STATUS_CODES["MARYLAND_UNREACHABLE_LIMB_1"])
    )
    assert library.maryland_ik(ctypes.byref(params), _array([0.3, 0, 0.2], 3), theta) != 0
    assert (
        library.maryland_ik(ctypes.byref(params), _array([np.nan, 0, 0.3], 3), theta)
        == (STATUS_CODES["MARYLAND_NOT_FINITE"])
    )


def test_the_export_is_reproducible_and_the_command_writes_it(tmp_path, maryland_params):
    assert export_c(maryland_params) == export_c(maryland_params)
    result = run_cli("export-c", "--out", str(tmp_path / "c"))
    assert result.returncode == 0, result.stderr
    for name, data in export_c(maryland_params).items():
        assert (tmp_path / "c" / name).read_bytes() == data
    falcon = run_cli("export-c", "--preset", "falcon", "--out", str(tmp_path / "f"))
    assert falcon.returncode == 0 and "note: falcon has no masses" in falcon.stderr


def test_an_edited_example_loop_is_kept_unless_forced(tmp_path):
    """The README's promise for export-c's folder too (before: example_loop.c replaced
    silently): a second export refuses, writing nothing, while the user's edit stands;
    --force replaces it; an unedited folder is simply rewritten."""
    out = tmp_path / "c"
    assert run_cli("export-c", "--out", str(out)).returncode == 0
    assert run_cli("export-c", "--out", str(out)).returncode == 0  # nothing edited: rewritten
    (out / "example_loop.c").write_text("/* my loop */\n")
    again = run_cli("export-c", "--out", str(out))
    assert again.returncode == 2 and again.stdout == ""
    assert "example_loop.c changed since maryland wrote it (by hand?)" in again.stderr
    assert (out / "example_loop.c").read_text() == "/* my loop */\n"
    forced = run_cli("export-c", "--out", str(out), "--force")
    assert forced.returncode == 0 and "int main" in (out / "example_loop.c").read_text()


def test_an_export_beside_a_run_leaves_the_runs_files_and_the_run_the_exports(tmp_path):
    """export-c and simulate into one folder each replace only their own files (each has
    its own manifest): an export into a run's folder removed the run's files when they
    shared run.json."""
    out = tmp_path / "both"
    assert run_cli("simulate", "--duration", "0.5", "--no-plots", "--out", str(out)).returncode == 0
    assert run_cli("export-c", "--out", str(out)).returncode == 0
    assert run_cli("simulate", "--duration", "0.5", "--no-plots", "--out", str(out)).returncode == 0
    names = {path.name for path in out.iterdir()}
    assert {"results.csv", "results.npz", "metrics.json", "run.json"} <= names
    assert {"maryland_export.c", "example_loop.c", "export.json"} <= names


def test_fk_without_a_solution_says_so(tmp_path):
    from maryland import Params as RobotParams

    falcon = _load(export_c(RobotParams.preset("falcon")), tmp_path)
    params = Params.in_dll(falcon, "maryland_default_params")
    p_out = _array(np.zeros(3), 3)
    status = falcon.maryland_fk(ctypes.byref(params), _array([0.8, -1.4, -2.75], 3), p_out)
    assert status == STATUS_CODES["MARYLAND_FK_NO_SOLUTION"]


_FRICTION = str(Path(__file__).resolve().parents[3] / "scripts" / "maryland-friction.toml")
_SENSED = ["--gains", "10", "16.78", "3", "--derivative-filter", "0.002",
           "--encoder-counts", "16384"]  # fmt: skip


@pytest.mark.parametrize(
    "words, sensing, weights, tolerance",
    [([], {}, (1.0, 1.0), 1e-9),
     ([*_SENSED, "--delay-samples", "2"],
      {"encoder_counts": 16384, "delay_samples": 2, "derivative_filter": 0.002}, (1.0, 1.0), 0),
     (["--gains", "10", "16.78", "3", "--setpoint-weights", "0.6", "0"], {}, (0.6, 0.0), 0),
     (["--params", _FRICTION, *_SENSED, "--delay-samples", "1"],
      {"encoder_counts": 16384, "delay_samples": 1, "derivative_filter": 0.002}, (1.0, 1.0), 0)],
    ids=["paper", "encoder-and-delay", "setpoint-weights", "friction-encoder-and-delay"],
)  # fmt: skip
def test_the_example_loop_is_maryland_simulate_in_c(tmp_path, words, sensing, weights, tolerance):
    """The paper run, discrete PID at 1 kHz, every shared column to 1e-9 (the ideal
    robot's step contracts a * b + c: to rounding); with 14-bit encoders and two samples
    of delay, with setpoint weights b = 0.6, c = 0, and on the robot with friction with the
    encoders and a sample of delay (the general step, exact): to the bit. With friction and
    encoders the run is open-loop unstable under quantised feedback: before the export
    and the runs called the same exp, sin, cos and atan2 (`OWN_MATHS`), one ulp at 4 ms
    grew into a flipped count at 5.4 s and 0.7 V."""
    from maryland import Robot, RunSettings, paper_gains, paper_trajectory, simulate

    result = run_cli("export-c", *words, "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    subprocess.run(
        ["gcc", *STRICT, "example_loop.c", "maryland_export.c", "-lm", "-o", "example_loop"],
        cwd=tmp_path, check=True, capture_output=True, text=True,
    )  # fmt: skip
    run = subprocess.run(
        ["./example_loop", "reference.csv"], cwd=tmp_path, check=True, capture_output=True,
        text=True,
    )  # fmt: skip
    (tmp_path / "run.csv").write_text(run.stdout)
    c = np.genfromtxt(tmp_path / "run.csv", delimiter=",", names=True)
    robot = Robot.from_toml(_FRICTION) if _FRICTION in words else Robot.preset("maryland")
    gains = PIDGains(10.0, 16.78, 3.0) if words else paper_gains(robot.params)
    controller = Controller(gains, Sampling(1000.0, **sensing), setpoint_weights=weights)
    expected = simulate(robot, RunSettings(paper_trajectory(), controller))
    assert len(c) == len(expected.t)
    assert np.abs(c["t"] - expected.t).max() <= 1e-9
    for name, values in (("p", expected.p), ("theta1", expected.theta1),
                         ("voltage", expected.voltage), ("tau", expected.tau)):  # fmt: skip
        columns = (
            [f"{name}_{a}" for a in "xyz"] if name == "p" else [f"{name}_{i}" for i in (1, 2, 3)]
        )
        got = np.column_stack([c[column] for column in columns])
        assert np.abs(got - values).max() <= tolerance, name


def test_the_pid_refuses_a_bad_config(library):
    voltage, state = _array(np.zeros(3), 3), PidState()
    zero, one = _array(np.zeros(3), 3), _array(np.ones(3), 3)
    bad = _config(10.0, 16.0, 10.0, period=0.0, voltage_limit=24.0)  # period 0
    assert library.maryland_pid_step(ctypes.byref(bad), ctypes.byref(state), one, zero, None,
                                     voltage) == STATUS_CODES["MARYLAND_BAD_CONFIG"]  # fmt: skip
    limited = _config(10.0, 16.0, 10.0, voltage_limit=5.0)
    for _ in range(3):  # saturated and pushing further: the integral is held
        assert library.maryland_pid_step(ctypes.byref(limited), ctypes.byref(state), one, zero,
                                         None, voltage) == 0  # fmt: skip
    assert np.allclose(np.array(voltage), 5.0) and np.allclose(np.array(state.integral), 0.0)


def test_a_baked_export_computes_the_same_with_fewer_operations(tmp_path, maryland):
    files = export_c(maryland.params, bake=True)
    assert files == export_c(maryland.params, bake=True)  # reproducible
    assert b"#define MARYLAND_BAKED 1" in files["maryland_export.h"]
    baked = _load(files, tmp_path)
    for p in random_states(3, 10)["p"]:
        theta, J = _array(np.zeros(9), 9), _array(np.zeros(9), 9)
        assert baked.maryland_ik(None, _array(p, 3), theta) == 0  # params ignored: NULL
        assert np.allclose(np.array(theta).reshape(3, 3), maryland.ik(p), rtol=0, atol=1e-12)
        assert baked.maryland_jacobian(None, _array(p, 3), J) == 0
        assert np.allclose(np.array(J).reshape(3, 3), maryland.jacobian(p), rtol=1e-12, atol=1e-12)
    generic = export_c(maryland.params)[README].decode()
    operations = {
        text: int(line.split("|")[2]) for text in (generic, files[README].decode())
        for line in text.splitlines() if line.startswith("| `maryland_ik`")
    }  # fmt: skip
    assert operations[files[README].decode()] < operations[generic]


def test_a_built_robots_export_is_its_ik_baked_or_not(tmp_path):
    """A robot whose limbs differ (`helpers.built_params`): the exported IK, with the
    robot's values in the struct and baked in, is the Python API's to 1e-12 rad."""
    from helpers import built_params
    from maryland import Robot

    built = Robot(built_params())
    (tmp_path / "generic").mkdir(), (tmp_path / "baked").mkdir()
    generic = _load(export_c(built.params), tmp_path / "generic")
    baked = _load(export_c(built.params, bake=True), tmp_path / "baked")
    params = Params.in_dll(generic, "maryland_default_params")
    for p in random_states(4, 10)["p"]:
        for library, given in ((generic, ctypes.byref(params)), (baked, None)):
            theta = _array(np.zeros(9), 9)
            assert library.maryland_ik(given, _array(p, 3), theta) == 0
            assert np.allclose(np.array(theta).reshape(3, 3), built.ik(p), rtol=0, atol=1e-12)


def test_the_sampled_continuous_pid_is_the_simulators_law(library, maryland):
    """K_i = 0: the voltage of every row of a continuous run, from its theta1 and theta1_dot."""
    from maryland import RunSettings, simulate
    from maryland.runtime.sim.execution.inputs import reference_inputs
    from maryland.runtime.sim.setup.trajectory import Sequence, hold, line

    trajectory = Sequence([hold([0, 0, 0.3], 0.1), line([0, 0, 0.3], [0.03, 0.0, 0.27], 0.4)])
    settings = RunSettings(trajectory, Controller(PIDGains(0.0, 16.78, 10.03), voltage_limit=1.0))
    run = simulate(maryland, settings)
    u = reference_inputs(maryland, settings).u  # theta_ref, theta_dot_ref, v_ff at t_k first
    theta1_dot = np.einsum("nij,nj->ni", maryland.jacobian(run.p), run.p_dot)

    config, state, voltage = (
        _config(0.0, 16.78, 10.03, voltage_limit=1.0),
        PidState(),
        _array(np.zeros(3), 3),
    )
    for k in range(0, len(run.t), 25):
        status = library.maryland_pid_continuous_step(
            ctypes.byref(config), ctypes.byref(state), _array(u[k, 0:3], 3), _array(u[k, 3:6], 3),
            _array(run.theta1[k], 3), _array(theta1_dot[k], 3), _array(u[k, 6:9], 3), voltage,
        )  # fmt: skip
        assert status == 0 and np.allclose(np.array(voltage), run.voltage[k], rtol=0, atol=1e-12)
    integrating = _config(10.0, 0.0, 0.0, voltage_limit=24.0)
    state, error = PidState(), np.array([0.01, -0.02, 0.0])
    for _ in range(2):
        library.maryland_pid_continuous_step(
            ctypes.byref(integrating), ctypes.byref(state), _array(error, 3),
            *(_array(np.zeros(3), 3) for _ in range(3)), None, voltage,
        )  # fmt: skip
    assert np.allclose(np.array(state.integral), 2e-3 * error, rtol=1e-15)
    assert np.allclose(np.array(voltage), 10.0 * 1e-3 * error, rtol=1e-12)  # before the 2nd add


@pytest.mark.parametrize("chosen", [["ik"], ["fk", "jacobian"], ["inverse_dynamics"], ["pid"]])
def test_a_chosen_set_of_functions_compiles_alone(tmp_path, maryland_params, chosen):
    for name, data in export_c(maryland_params, functions=chosen).items():
        (tmp_path / name).write_bytes(data)
    subprocess.run(
        ["gcc", *STRICT, "-c", "maryland_export.c", "-o", "e.o"], cwd=tmp_path, check=True,
        capture_output=True, text=True,
    )  # fmt: skip
    symbols = subprocess.run(
        ["nm", "e.o"], cwd=tmp_path, check=True, capture_output=True, text=True
    ).stdout
    for name in ("ik", "fk", "jacobian", "inverse_dynamics", "forward_dynamics", "pid_step"):
        wanted = name == "ik" or name.removesuffix("_step") in chosen
        assert (f" T maryland_{name}\n" in symbols) == wanted, name


def test_an_unknown_function_is_refused(maryland_params):
    from maryland import ParameterError

    with pytest.raises(ParameterError, match=r"functions \['fly'\]: valid: ik, fk, jacobian"):
        export_c(maryland_params, functions=["fly"])
