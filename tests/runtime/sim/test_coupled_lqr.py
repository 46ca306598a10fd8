"""The coupled controller: the loop it runs in, and the LQR that designs it.

The loop is checked against the PID's own (a coupled law without cross terms
is the PID, to rounding); the design against per-joint LQRs in the limit
where the limbs do not couple, and against its own closed-loop poles.
"""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from helpers import run_cli, short_trajectory
from maryland import (
    Armature,
    Controller,
    Motor,
    ParameterError,
    Params,
    Robot,
    RunSettings,
    Sampling,
    UnreachableError,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.loop.settings import CoupledGains
from maryland.runtime.sim.analysis.gradients import run_cost
from maryland.runtime.sim.design.coupled_lqr import coupled_lqr
from maryland.runtime.studies.gain_descent import descend_gains

SHORT = short_trajectory()


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"sampling": Sampling(500.0, 0.002)},
        {"voltage_limit": 0.9},
        {"motor": Motor(armature=Armature(1.0, 1e-3, 0.99, 0.1))},
    ],
    ids=["continuous", "discrete", "saturated", "armature"],
)
def test_a_coupled_law_without_cross_terms_is_the_pid(maryland, options):
    options = dict(options)
    motor = options.pop("motor", Motor())
    pid = paper_gains(maryland.params)
    runs = [
        simulate(maryland, RunSettings(SHORT, Controller(gains, **options), motor))
        for gains in (pid, CoupledGains.of(pid))
    ]
    assert runs[0].engine == "generated" and runs[1].engine == "casadi"
    assert np.abs(runs[0].theta1 - runs[1].theta1).max() < 1e-12
    assert np.abs(runs[0].voltage - runs[1].voltage).max() < 1e-9


def test_without_coupling_the_design_is_one_lqr_per_joint():
    light = Robot(Params.preset("maryland").replace(m_b=1e-9, m_p=1e-9))
    design = coupled_lqr(light, [0.0, 0.0, 0.3])
    plant = light.linearize([0.0, 0.0, 0.3], coordinates="joint")
    a21, b2 = plant.A[3, 0], plant.B[3, 0]  # the limbs alike and apart
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, a21, 0.0]])
    B = np.array([[0.0], [0.0], [-b2 * 0.99]])
    K, _, _ = control.lqr(A, B, np.eye(3), np.array([[0.01]]))
    for matrix, k in zip(design.gains.matrices(), -np.asarray(K).ravel(), strict=True):
        assert np.allclose(matrix, k * np.eye(3), rtol=1e-6, atol=1e-6 * abs(k))


def test_the_design_is_symmetric_and_stable_and_its_poles_are_its_loops(maryland):
    design = coupled_lqr(maryland, [0.0, 0.0, 0.35])
    G_i, G_p, G_d = design.gains.matrices()
    for matrix in (G_i, G_p, G_d):  # three limbs 120 degrees apart: a circulant law
        assert np.allclose(matrix, np.roll(np.roll(matrix, 1, 0), 1, 1), atol=1e-9)
    assert (design.poles.real < 0).all()
    plant = maryland.linearize([0.0, 0.0, 0.35], coordinates="joint")
    zero, eye = np.zeros((3, 3)), np.eye(3)
    A = np.block([[zero, eye, zero], [zero, zero, eye], [zero, plant.A[3:, :3], plant.A[3:, 3:]]])
    B = np.vstack([zero, zero, -plant.B[3:] * 0.99])
    closed = A + B @ np.hstack([G_i, G_p, G_d])  # V = G x
    assert np.allclose(
        np.sort_complex(np.linalg.eigvals(closed)), np.sort_complex(design.poles), rtol=1e-6
    )


def test_on_the_paper_run_it_tracks_better_than_the_paper_pid(maryland):
    trajectory = paper_trajectory()
    start = trajectory.evaluate(np.zeros(1))[0][0]
    design = coupled_lqr(maryland, start)  # the paper's weights, Q = I, R = 0.01
    runs = {
        name: simulate(maryland, RunSettings(trajectory, Controller(gains, voltage_limit=24.0)))
        for name, gains in (("pid", paper_gains(maryland.params)), ("coupled", design.gains))
    }
    pid, coupled = runs["pid"].metrics, runs["coupled"].metrics
    assert coupled.worst_rms_error_rad < 0.95 * pid.worst_rms_error_rad
    assert coupled.max_position_distance_m < pid.max_position_distance_m


def test_gradients_cover_every_entry_of_the_matrices(maryland):
    gains = CoupledGains.of(paper_gains(maryland.params))
    settings = RunSettings(SHORT, Controller(gains))
    exact = run_cost(maryland, settings).d_gains
    assert len(exact) == 27
    G_i, G_p, G_d = gains.matrices()
    h = 1e-4 * G_p[0, 1] + 1e-4

    def cost(step: float) -> float:
        moved = G_p.copy()
        moved[0, 1] += step
        run = dataclasses.replace(settings, controller=Controller(CoupledGains(G_i, moved, G_d)))
        return float(np.sqrt(np.mean(np.square(simulate(maryland, run).metrics.rms_error_rad))))

    assert exact["G_p_01"] == pytest.approx((cost(h) - cost(-h)) / (2 * h), rel=1e-5)


def test_bad_designs_and_uses_are_refused(maryland):
    with pytest.raises(ParameterError, match=r"Q = \[1, 1\] must be 3 finite numbers >= 0"):
        coupled_lqr(maryland, [0, 0, 0.3], Q=[1, 1])
    with pytest.raises(ParameterError, match=r"R = 0"):
        coupled_lqr(maryland, [0, 0, 0.3], R=0)
    with pytest.raises(UnreachableError):
        coupled_lqr(maryland, [0, 0, 0.6])
    with pytest.raises(ParameterError, match=r"G_p = .* must be a 3 x 3 matrix"):
        CoupledGains(np.eye(3), np.eye(2), np.eye(3))
    coupled = RunSettings(SHORT, Controller(coupled_lqr(maryland, [0, 0, 0.3]).gains))
    with pytest.raises(ParameterError, match=r"the gradient descent works on the independent"):
        descend_gains(maryland, coupled)


def test_cli_simulate_with_the_coupled_controller(tmp_path):
    result = run_cli(
        "simulate", "--controller", "lqr-coupled", "--duration", "1", "--report",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "continuous coupled PID" in result.stdout and "G_p = [" in result.stdout
    assert "G_p (rows: motors)" in (tmp_path / "report.html").read_text()
    refused = run_cli("simulate", "--controller", "lqr-coupled", "--gains", "1", "2", "3")
    assert refused.returncode == 2 and "give one or the other" in refused.stderr


def test_an_uncontrollable_linearisation_is_said_so(maryland, monkeypatch):
    plant = maryland.linearize([0.0, 0.0, 0.3], coordinates="joint")
    dead = control.ss(
        plant.A, plant.B * np.array([1.0, 1.0, 0.0]), plant.C, plant.D
    )  # motor 3 dead
    monkeypatch.setattr(Robot, "linearize", lambda self, p, coordinates="task": dead)
    with pytest.raises(
        ParameterError, match=r"not controllable \(controllability rank [0-8] of 9\)"
    ):
        coupled_lqr(maryland, [0.0, 0.0, 0.3])


def test_cli_design_pose(tmp_path):
    chosen = run_cli(
        "simulate", "--controller", "lqr-coupled", "--design-pose", "0", "0", "0.3",
        "--duration", "0.5", "--no-plots", "--out", str(tmp_path),
    )  # fmt: skip
    assert chosen.returncode == 0, chosen.stderr
    assert "on the full model at p = (0, 0, 0.3) m" in chosen.stdout
    misplaced = run_cli("simulate", "--design-pose", "0", "0", "0.3", "--out", str(tmp_path))
    assert misplaced.returncode == 2 and "set controller = lqr-coupled" in misplaced.stderr


def test_the_coupled_lqr_designs_and_tracks_on_a_robot_with_dry_friction(maryland_params):
    """It used to refuse ("not controllable, rank 3 of 9": the smooth sign's slope taken
    for damping). Designed on the linearisation without dry friction (the rule), it runs
    the paper trajectory on the robot with its friction, tracking it at least as well as
    the paper's PID on the same robot (RMS 0.0144 against 0.0154 rad)."""
    from maryland.runtime.model.params import Friction

    dry = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
    robot = Robot(maryland_params.replace(friction=dry))
    pose = np.array([0.0, 0.0, 0.3])
    tuning = coupled_lqr(robot, pose)
    assert np.array_equal(tuning.gains.G_p, coupled_lqr(robot.linearised(), pose).gains.G_p)
    run = simulate(robot, RunSettings(paper_trajectory(), Controller(tuning.gains)))
    pid = simulate(robot, RunSettings(paper_trajectory(), Controller(paper_gains(robot.params))))
    assert max(run.metrics.rms_error_rad) <= max(pid.metrics.rms_error_rad)
