"""A fixed step beyond RK4's stability limit is refused, for a run and for a batch's rows.

The limit is checked independently: the RK4 step matrix of the linearised loop
has spectral radius at most 1 just below it and above 1 just above it; the
compiled Jacobians against central differences of the loop's right-hand side;
a batch's per-row verdicts against each row's own single-run check.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import run_cli
from maryland import (
    Controller,
    RunSettings,
    StepLimitError,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.choices import ControllerMode
from maryland.runtime.loop.graph import build_rhs, reference_map_name
from maryland.runtime.loop.structure import REFERENCE_POINT, LoopStructure
from maryland.runtime.model.params import PARAM_NAMES, Params
from maryland.runtime.model.robot import Robot
from maryland.runtime.sim.analysis.linearisation import (
    _ray_limits,
    loop_matrices,
    rk4_limit,
    rk4_row_limits,
)
from maryland.runtime.sim.analysis.loop_jacobians import (
    _vm_jacobians,
    jacobian_function,
    loop_jacobians,
)
from maryland.runtime.sim.analysis.step_check import check_step, rows_beyond_step_limit, step_limit
from maryland.runtime.sim.analysis.step_choice import choose_step
from maryland.runtime.sim.execution.whole_run_c import POINT_MAPS, batch_lanes, load_run_library
from maryland.runtime.sim.setup.settings import with_settings


@pytest.fixture(scope="module")
def paper(maryland, maryland_params) -> RunSettings:
    return RunSettings(paper_trajectory(), Controller(paper_gains(maryland_params)))


def test_the_paper_runs_limit_is_where_rk4s_step_matrix_leaves_the_unit_disc(maryland, paper):
    limit = step_limit(maryland, paper)
    assert limit.limit == pytest.approx(2.994e-3, abs=5e-7)
    A = loop_matrices(maryland, paper, np.array([limit.time]))[0]

    def radius(h: float) -> float:
        Z = h * A
        step = np.eye(len(A)) + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24
        return float(np.abs(np.linalg.eigvals(step)).max())

    assert radius(limit.limit * 0.999) <= 1.0 + 1e-12 < radius(limit.limit * 1.002)


def test_a_step_beyond_the_limit_is_refused_and_runs_when_allowed(maryland, paper):
    check_step(maryland, RunSettings(paper.trajectory, paper.controller, dt=2.9e-3))
    beyond = RunSettings(paper.trajectory, paper.controller, dt=3.5e-3)
    with pytest.raises(StepLimitError) as refused:
        simulate(maryland, beyond)
    message = str(refused.value)
    assert "dt = 3.5 ms is beyond RK4's stability limit 2.994 ms" in message
    assert "--allow-unstable-step" in message
    with pytest.raises(StepLimitError):  # the verdict kept for a repeated run is the same
        check_step(maryland, beyond)
    allowed = RunSettings(paper.trajectory, paper.controller, dt=3.5e-3, allow_unstable_step=True)
    with pytest.warns(RuntimeWarning, match=r"dt = 3.5 ms is beyond .* run as allowed"):
        result = simulate(maryland, allowed)  # bounded, and nonsense: what the check is for
    assert result.metrics.max_abs_voltage_V > 100.0


def test_the_step_dt_auto_chooses_is_accepted(maryland, paper):
    choice = choose_step(maryland, paper)
    check_step(maryland, choice.settings)
    assert choice.dt < step_limit(maryland, choice.settings).limit


def test_the_compiled_jacobians_are_the_rhs_central_differences(maryland):
    """At states near the workspace's centre with arbitrary references and constants; the
    CasADi VM (the fallback without a compiler) gives the same matrices."""
    structure = LoopStructure(ControllerMode.CONTINUOUS, False, False)
    rhs = build_rhs(structure)
    function = jacobian_function(structure)
    vm = _vm_jacobians(function)
    rng = np.random.default_rng(0)
    n_x = structure.state.width
    x = rng.normal(size=(2, n_x)) * 0.01 + np.array([0, 0, 0.3, *([0.0] * (n_x - 3))])
    r = rng.normal(size=(2, function.nnz_in(1))) * 0.1
    params = maryland.params.vector()[None]
    constants = rng.uniform(0.5, 2.0, size=(1, function.nnz_in(3)))
    compiled = loop_jacobians(structure)(x, r, params, constants)
    assert compiled == pytest.approx(vm(x, r, params, constants), rel=1e-12, abs=1e-9)
    h = 1e-6
    for k in range(2):
        columns = []
        for i in range(n_x):
            step = np.zeros(n_x)
            step[i] = h
            plus = np.array(rhs(x[k] + step, r[k], params[0], constants[0])).ravel()
            minus = np.array(rhs(x[k] - step, r[k], params[0], constants[0])).ravel()
            columns.append((plus - minus) / (2 * h))
        assert compiled[k] == pytest.approx(np.array(columns).T, rel=1e-5, abs=1e-4)


def test_only_eigenvalues_that_can_exit_first_are_searched():
    rng = np.random.default_rng(1)
    size = rng.uniform(1.0, 1000.0, (200, 12))
    angle = rng.uniform(np.pi / 2, np.pi, (200, 12))
    eigenvalues = size * np.exp(1j * angle)
    eigenvalues[0] = 1.0  # nothing stable: no limit
    least, fastest = rk4_row_limits(eigenvalues)
    every = _ray_limits(eigenvalues[1:].ravel()).reshape(199, 12)
    assert least[1:] == pytest.approx(every.min(axis=1), rel=0, abs=0)
    assert np.isinf(least[0]) and fastest[0] == 0
    assert rk4_limit(eigenvalues[5]) == (least[5], fastest[5])


def test_a_batchs_rows_are_refused_as_their_own_runs_would_be(maryland, paper):
    """Masses, gains and trajectory scales spanning the limit at dt = 1 ms and 2 ms."""
    rng = np.random.default_rng(5)
    n = 40
    for dt in (1e-3, 2e-3):
        settings = RunSettings(paper.trajectory, paper.controller, dt=dt, duration=6.0)
        params = np.repeat(maryland.params.vector()[None], n, axis=0)
        params[:, PARAM_NAMES.index("m_p")] *= rng.uniform(0.5, 1.5, n)
        overrides = {"K_d": rng.uniform(2.0, 40.0, n), "trajectory_scale": rng.uniform(0.7, 1.0, n)}
        refused = rows_beyond_step_limit(settings, params, overrides, np.arange(n))
        for i in range(n):
            alone = with_settings(settings, {k: float(v[i]) for k, v in overrides.items()})
            own = step_limit(Robot(Params.from_vector(params[i])), alone).limit
            assert (i in refused) == (dt > own), (i, dt, own, refused.get(i))
        assert 0 < len(refused) < n  # the sample spans the limit


def test_the_reference_map_of_many_rows_is_the_map_of_w_rows(maryland):
    library = load_run_library(batch_lanes())
    if library is None:
        pytest.skip("no C compiler")
    points = REFERENCE_POINT.join(
        {"p": np.array([[0.0, 0.0, 0.3], [0.02, -0.01, 0.27]]), "p_dot": np.zeros((2, 3)),
         "p_ddot": np.zeros((2, 3))}
    )  # fmt: skip
    params = np.repeat(maryland.params.vector()[None], 2 * library.lanes + 1, axis=0)
    params[:, PARAM_NAMES.index("m_p")] = np.linspace(0.3, 0.5, len(params))
    name = reference_map_name(True)
    many = library.points_of_rows(name, points, params)
    for start in range(0, len(params), library.lanes):
        some, bad = library.points(name, points, params[start : start + library.lanes])
        assert (bad == -1).all()
        assert many[start : start + library.lanes] == pytest.approx(some, rel=0, abs=0)
    assert many.shape == (len(params), 2, POINT_MAPS[name].width)


def test_the_command_line_refuses_the_step_and_allows_it_when_told(tmp_path):
    words = ("simulate", "--dt", "0.0035", "--duration", "6", "--no-plots")
    refused = run_cli(*words, "--out", str(tmp_path / "refused"))
    assert refused.returncode == 2
    assert "dt = 3.5 ms is beyond RK4's stability limit 2.994 ms" in refused.stderr
    assert not (tmp_path / "refused").exists()
    allowed = run_cli(*words, "--allow-unstable-step", "--out", str(tmp_path / "allowed"))
    assert allowed.returncode == 0, allowed.stderr
    assert "warning: dt = 3.5 ms is beyond RK4's stability limit" in allowed.stderr
    assert "its numbers need not mean anything" in allowed.stderr
    assert (tmp_path / "allowed" / "metrics.json").exists()


def test_dry_friction_is_left_out_of_the_step_check_and_its_runs_hold(maryland_params, paper):
    """A smooth sign of 1e-4 rad/s: its slope at rest (200 N m s/rad) alone would put RK4's
    limit at 0.22 ms, yet a 1 ms run agrees with a 0.1 ms one to 1e-5 rad (the tanh
    saturates within 1e-4 rad/s, so the stiffness cannot grow an error). The check
    linearises without dry friction (derive/CONVENTIONS.md): the 1 ms step is the viscous
    robot's, accepted, for the single run and the batch's rows alike."""
    from maryland.runtime.model.params import Friction

    dry = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05,
                   smoothing_velocity=1e-4)  # fmt: skip
    robot = Robot(maryland_params.replace(friction=dry))
    limit = step_limit(robot, paper).limit
    assert limit == step_limit(robot.linearised(), paper).limit > 2e-3
    run = simulate(robot, paper)
    fine = simulate(robot, RunSettings(paper.trajectory, paper.controller, dt=1e-4))
    assert np.abs(run.theta1 - fine.theta1[::10]).max() < 1e-5
    rows = np.repeat(robot.params.vector()[None], 3, axis=0)
    assert rows_beyond_step_limit(paper, rows, {}, np.arange(3)) == {}
