"""The stability margins (runtime/sim/analysis/margins.py) against independent computations: a
brute-force frequency sweep of the loop built again from `Robot.linearize`, the sampled loop
built again from its zero-order-hold plant and the PID's difference equations, python-control's
margins, the single-link loop in the uncoupled limit, the sampled loop's eigenvalues, and
the nonlinear run with a delay on either side of the common delay margin."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from helpers import run_cli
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
    simulate,
)
from maryland.runtime.sim.analysis.margins import (
    LARGEST_GAIN_MARGIN,
    common_delay_margin,
    linear_loops,
    loop_margins,
    margins,
    mu_upper_bound,
    simultaneous_disk_margin,
)
from maryland.runtime.sim.setup.trajectory import Sequence, hold

POSE = np.array([0.01, -0.02, 0.3])  # off the symmetric axis: the loops differ
PAPER = PIDGains(10.0, 16.78, 10.033)


def _held(controller: Controller, pose=POSE, duration: float = 1.0) -> RunSettings:
    return RunSettings(Sequence([hold(pose, duration)]), controller)


def _joint_space_plant(robot: Robot, pose: np.ndarray, motor) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the joint-space plant of `Robot.linearize` from the motor voltages: X =
    (theta, theta_dot) with V = tau / K_m, or (theta, theta_dot, i) with the armature's L i' =
    V - R i - K_b theta_dot, tau = K_t i; theta the first three states."""
    plant = robot.linearize(pose, coordinates="joint")
    eye, none = np.eye(3), np.zeros((3, 3))
    if motor.armature is None:
        return plant.A, plant.B * motor.K_m
    arm = motor.armature
    A = np.block([[plant.A, plant.B * arm.K_t],
                  [none, -arm.K_b / arm.L * eye, -arm.R / arm.L * eye]])  # fmt: skip
    return A, np.vstack([np.zeros((6, 3)), eye / arm.L])


def _brute_force(robot: Robot, gains: PIDGains, pose: np.ndarray, loop: int, motor) -> dict:
    """Loop ``loop``'s margins from the joint-space plant of `Robot.linearize` with the
    motor (V = tau / K_m, or the armature's L i' = V - R i - K_b theta_dot, tau = K_t i)
    and the PID written out here, on a grid of 400,000 frequencies, no refinement."""
    A_p, B_p = _joint_space_plant(robot, pose, motor)  # X = (theta, theta_dot[, i], z)
    eye, none = np.eye(3), np.zeros((3, 3))
    n = A_p.shape[0]
    # z_dot = -theta, V = K_i z - K_p theta - K_d theta_dot
    A = np.zeros((n + 3, n + 3))
    A[:n, :n], A[n:, :3] = A_p, -eye
    B = np.vstack([B_p, none])
    K = np.hstack([-gains.K_p * eye, -gains.K_d * eye, np.zeros((3, n - 6)), gains.K_i * eye])
    others = np.eye(3)
    others[loop, loop] = 0.0
    A_loop, b, k = A + B @ others @ K, B[:, loop], K[loop]
    w = np.geomspace(1e-2, 1e5, 400_000)
    L = -np.array([k @ np.linalg.solve(1j * f * np.eye(n + 3) - A_loop, b) for f in w[::50]])
    w = w[::50]  # 8,000 points for the solves, then linear interpolation between them
    fine = np.geomspace(w[0], w[-1], 400_000)
    L = np.interp(np.log(fine), np.log(w), L.real) + 1j * np.interp(np.log(fine), np.log(w), L.imag)
    magnitude = np.abs(L)
    cross = np.flatnonzero(np.diff(np.sign(magnitude - 1.0)))[0]
    phase = np.flatnonzero((np.diff(np.sign(L.imag)) != 0) & (L.real[:-1] < 0))
    return {
        "disk_margin": 1.0 / np.abs(1.0 / (1.0 + L) - 0.5).max(),
        "crossover_rad_s": fine[cross],
        "phase_margin_deg": math.degrees(np.angle(-L[cross])),
        "gain_margins": sorted(-1.0 / L.real[phase]),
    }


MOTORS = {"K_m": Motor(), "armature": Motor(armature=Armature(R=2.0, L=0.002, K_t=0.99,
                                                               K_b=0.99))}  # fmt: skip


@pytest.mark.parametrize("motor", MOTORS.values(), ids=MOTORS.keys())
@pytest.mark.parametrize("loop", [0, 1, 2])
def test_continuous_margins_are_a_brute_force_sweep_of_the_joint_space_loop(maryland, loop, motor):
    settings = RunSettings(Sequence([hold(POSE, 1.0)]), Controller(PAPER), motor)
    found = margins(maryland, settings, POSE).poses[0].loops[loop]
    swept = _brute_force(maryland, PAPER, POSE, loop, motor)
    assert found.disk_margin == pytest.approx(swept["disk_margin"], rel=1e-3)
    assert found.crossover_rad_s == pytest.approx(swept["crossover_rad_s"], rel=1e-3)
    assert found.phase_margin_deg == pytest.approx(swept["phase_margin_deg"], rel=1e-3)
    assert found.gain_margins == pytest.approx(swept["gain_margins"], rel=1e-3)
    assert len(found.gain_margins) == 1 and found.gain_margins[0] < 1.0  # gravity: a lower one


#: A discrete controller one sample late, its derivative filtered (2 ms).
DELAYED = Controller(PIDGains(10.0, 16.78, 3.0), Sampling(1000.0, 0.002, delay_samples=1))


@pytest.mark.parametrize("controller", [Controller(PAPER), DELAYED], ids=["continuous", "discrete"])
def test_margins_agree_with_python_control(maryland, controller):
    settings = _held(controller)
    loop = linear_loops(maryland, settings, POSE[None])[0]
    period = None if controller.sampling is None else 1.0 / controller.sampling.rate
    for index in range(3):
        found = loop_margins(loop, index)
        A, b, k = loop.broken(index)
        system = control.ss(A, b[:, None], -k[None, :], 0.0, dt=period or 0)
        w = loop.grid()
        # the discrete loop's 30 states defeat its polynomial method: its own frequency
        # response on our grid, and its interpolation of the crossings, instead
        measured = system if period is None else control.frd(system, w)
        gm, pm, _, _, wgc, _ = control.stability_margins(measured, returnall=True)
        tolerance = 1e-6 if period is None else 1e-4
        assert sorted(gm) == pytest.approx(list(found.gain_margins), rel=tolerance)
        at = int(np.argmin(pm))
        assert found.phase_margin_deg == pytest.approx(pm[at], rel=tolerance)
        assert found.crossover_rad_s == pytest.approx(wgc[at], rel=tolerance)
        disk, gain_db, phase = control.disk_margins(system, w, skew=0.0)
        assert found.disk_margin == pytest.approx(disk, rel=1e-4)  # theirs: on the grid alone
        assert 20 * math.log10(found.disk_gain_range[1]) == pytest.approx(gain_db, rel=1e-4)
        assert found.disk_phase_margin_deg == pytest.approx(phase, rel=1e-4)


def _sampled_by_hand(robot: Robot, controller: Controller, pose: np.ndarray, motor):
    """The sampled loop from its definition (derive/CONVENTIONS.md section 5, `Sampling`):
    the joint-space plant (`_joint_space_plant`) under python-control's zero-order hold at
    T = 1 / rate, theta out; and the discrete PID on e = -theta (the reference held) as a
    transfer function from its difference equations, z_k = z_(k-1) + T e_k, D_k = (T_f
    D_(k-1) + K_d (e_k - e_(k-1))) / (T_f + T), V_k = K_i z_k + K_p e_k + D_k, reaching the
    motor ``delay_samples`` periods later: V = -C(z) theta with

        C(z) = z^-d (K_i T z / (z - 1) + K_p + K_d (z - 1) / ((T_f + T) z - T_f)).
    """
    gains, sampling = controller.gains, controller.sampling
    T, T_f = 1.0 / sampling.rate, sampling.derivative_filter
    A, B = _joint_space_plant(robot, pose, motor)
    C = np.hstack([np.eye(3), np.zeros((3, A.shape[0] - 3))])
    plant = control.c2d(control.ss(A, B, C, 0.0), T, method="zoh")
    z = control.tf([1.0, 0.0], [1.0], T)
    pid = gains.K_i * T * z / (z - 1) + gains.K_p + gains.K_d * (z - 1) / ((T_f + T) * z - T_f)
    return plant, pid / z**sampling.delay_samples


def _broken_by_hand(plant, pid, loop: int):
    """w (rad/s, 1-D) -> L_loop(exp(j w T)): G = C(z) P(z) the loop broken at every voltage
    input (V = -G u), the other two closed, L = G_ii - G_io (I + G_oo)^-1 G_oi."""
    T, n = plant.dt, plant.A.shape[0]
    others = [j for j in range(3) if j != loop]

    def L(w: np.ndarray) -> np.ndarray:
        z = np.exp(1j * np.atleast_1d(w) * T)
        P = plant.C @ np.linalg.solve(z[:, None, None] * np.eye(n) - plant.A, plant.B)
        G = np.asarray(pid(z)).reshape(-1, 1, 1) * P
        closed = np.linalg.solve(np.eye(2) + G[:, others][:, :, others], G[:, others, loop, None])
        return G[:, loop, loop] - (G[:, [loop]][:, :, others] @ closed)[:, 0, 0]

    return L


def _margins_by_hand(L, period: float) -> tuple[list[float], float, float, float]:
    """Gain margins, phase margin (deg), its crossover (rad/s) and delay margin (s) of L on
    the unit circle: every crossing on a grid of 5,000 frequencies from 1e-4 rad/s (below
    the code's grid) to just short of Nyquist, refined by Brent's method; z = -1 itself
    (where L is real) taken on its own, so that it is counted once."""
    from scipy.optimize import brentq

    nyquist = math.pi / period
    w = np.geomspace(1e-4, nyquist * (1.0 - 1e-9), 5000)
    values = L(w)

    def at(f: float) -> complex:
        return complex(L(f)[0])

    gains = []
    for k in np.flatnonzero(np.diff(np.sign(values.imag))):
        f = brentq(lambda f: at(f).imag, w[k], w[k + 1], xtol=1e-14 * w[k])
        gains.append(-1.0 / at(f).real if at(f).real < 0.0 else math.inf)
    gains.append(-1.0 / at(nyquist).real if at(nyquist).real < 0.0 else math.inf)
    crossings = []
    for k in np.flatnonzero(np.diff(np.sign(np.abs(values) - 1.0))):
        f = brentq(lambda f: abs(at(f)) - 1.0, w[k], w[k + 1], xtol=1e-14 * w[k])
        phase = float(np.angle(-at(f)))
        crossings.append((math.degrees(phase), f, phase % (2 * math.pi) / f))
    phase, crossover, _ = min(crossings)
    # above LARGEST_GAIN_MARGIN: L = 0 but for round-off (the ZOH plant's zero near z = -1)
    gains = sorted(g for g in gains if g < LARGEST_GAIN_MARGIN)
    return gains, phase, crossover, min(c[2] for c in crossings)


#: Sampled loops whose margins are far from their continuous PID's: the paper's gains, a
#: filtered derivative and a delay of one or two periods; and whether L(-1) < 0 in every loop
#: (a phase crossover at Nyquist, z = -1 itself). At 1 kHz it is not (the K_m loop's L(-1) is
#: round-off about the hold's zero near z = -1, the armature's is positive); at 500 Hz with
#: the armature it is, Im L there round-off about 0 (of either sign, loop by loop) at the
#: end of the code's grid: its gain margin counted once, and by the z = -1 rule alone.
SAMPLED = {
    "K_m": (Controller(PAPER, Sampling(1000.0, 0.002, delay_samples=1)), MOTORS["K_m"], False),
    "armature": (
        Controller(PAPER, Sampling(1000.0, 0.001, delay_samples=2)),
        MOTORS["armature"],
        False,
    ),
    "nyquist": (
        Controller(PAPER, Sampling(500.0, 0.002, delay_samples=1)),
        MOTORS["armature"],
        True,
    ),
}


@pytest.mark.parametrize(
    ("controller", "motor", "at_nyquist"), SAMPLED.values(), ids=SAMPLED.keys()
)
def test_sampled_margins_are_those_of_the_loop_built_again_from_its_definition(
    maryland, controller, motor, at_nyquist
):
    """Each loop's gain, phase and delay margins and crossover from `margins` against the
    sampled loop built here without the code's `linear_loops`: `Robot.linearize`'s
    joint-space plant under python-control's zero-order hold, the PID's difference
    equations as a transfer function, the delay as z^-d (`_sampled_by_hand`), the loop
    broken at one joint, swept and refined on a grid of its own (`_margins_by_hand`).

    Both sides refine their crossings to ~1e-12 of the frequency and differ only by
    round-off (task against joint coordinates, the code's exponential of the augmented
    matrix against python-control's c2d, a modal resolvent against a solve per point):
    they agree to ~1e-11, so rel 1e-8 leaves room and still catches a slip in the loop:
    Tustin for the hold moves the K_m loop's margins by only 3e-6 (its poles are slow
    against 1 kHz), a filter off by 2x or a period of delay by per cents. The delay margin is
    also what it says at whole periods: that many periods more in this loop alone leave
    the loop stable, one more destabilises it. And the continuous PID's margins are far
    from these (a test on the continuous loop would not pass). Where L(-1) < 0 (``at_nyquist``)
    the gain margin at Nyquist, -1 / L(-1), is among them once: a sweep that left out z = -1
    would miss it, one that took it both as a crossing and as z = -1 would count it twice."""
    settings = RunSettings(Sequence([hold(POSE, 1.0)]), controller, motor)
    found = margins(maryland, settings, POSE).poses[0]
    plain = RunSettings(settings.trajectory, Controller(PAPER), motor)  # the continuous PID
    continuous = margins(maryland, plain, POSE).poses[0]
    plant, pid = _sampled_by_hand(maryland, controller, POSE, motor)
    period = plant.dt
    z = control.tf([1.0, 0.0], [1.0], period)
    for loop in range(3):
        L = _broken_by_hand(plant, pid, loop)
        gains, phase, crossover, delay = _margins_by_hand(L, period)
        ours = found.loops[loop]
        assert ours.gain_margins == pytest.approx(gains, rel=1e-8)
        nyquist = -1.0 / complex(L(math.pi / period)[0]).real  # the margin at z = -1 if > 0
        assert (0.0 < nyquist < LARGEST_GAIN_MARGIN) == at_nyquist
        if at_nyquist:  # once, not twice
            assert sum(g == pytest.approx(nyquist, rel=1e-8) for g in ours.gain_margins) == 1
        assert ours.phase_margin_deg == pytest.approx(phase, rel=1e-8)
        assert ours.crossover_rad_s == pytest.approx(crossover, rel=1e-8)
        assert ours.delay_margin_s == pytest.approx(delay, rel=1e-8)
        late = int(delay / period)  # whole periods of delay this loop alone takes
        for extra, stable in ((late, True), (late + 1, False)):
            loops = [control.ss(pid / z ** (extra if j == loop else 0)) for j in range(3)]
            radius = np.abs(control.feedback(plant, control.append(*loops)).poles()).max()
            assert (radius < 1.0) == stable, (loop, extra, radius)
        assert abs(continuous.loops[loop].phase_margin_deg - phase) > 10.0
        assert len(continuous.loops[loop].gain_margins) < len(gains)


def test_the_uncoupled_limit_is_the_single_link_loop(maryland_params):
    """Rods and platform all but massless: each loop is one input link, alpha theta_ddot =
    K_m V + beta sin(theta1) theta (derive/CONVENTIONS.md section 5, the physical sign),
    alpha = I_m + m_a a^2 / 3, beta = a g m_a / 2, under the PID K_i / s + K_p + K_d s."""
    params = maryland_params.replace(m_b=1e-7, m_p=1e-7)
    robot = Robot(params)
    found = margins(robot, _held(Controller(PAPER)), POSE).poses[0].loops
    theta1 = robot.ik(POSE)[:, 0]
    a, m_a, g = params.a[0], params.m_a, 9.81  # the limbs alike
    alpha, beta = params.I_m + m_a * a**2 / 3, a * g * m_a / 2
    s = control.tf("s")
    for k in range(3):
        L = (
            (PAPER.K_i / s + PAPER.K_p + PAPER.K_d * s)
            * Motor().K_m
            / (alpha * s**2 - beta * math.sin(theta1[k]))
        )
        gm, pm, _, _, wgc, _ = control.stability_margins(L, returnall=True)
        disk, _, _ = control.disk_margins(L, np.geomspace(1e-3, 1e6, 40_000), skew=0.0)
        assert found[k].gain_margins == pytest.approx(sorted(gm), rel=1e-3)
        assert found[k].phase_margin_deg == pytest.approx(pm[0], rel=1e-3)
        assert found[k].crossover_rad_s == pytest.approx(wgc[0], rel=1e-3)
        assert found[k].disk_margin == pytest.approx(disk, rel=1e-3)


def test_a_gain_margin_puts_the_sampled_loop_on_the_unit_circle(maryland):
    """The discrete margins and the divergence diagnosis's sampled loop are one model: loop
    1's gain scaled by each of its gain margins leaves the loop's spectral radius at 1;
    where the loop is unstable as it is, the disk margin is 0."""
    loop = linear_loops(maryland, _held(DELAYED), POSE[None])[0]
    found = loop_margins(loop, 0)
    assert len(found.gain_margins) == 2 and found.gain_margins[0] < 1.0 < found.gain_margins[1]
    for gain in found.gain_margins:
        K = loop.K.copy()
        K[0] *= gain
        radius = np.abs(np.linalg.eigvals(loop.A + loop.B @ K)).max()
        assert radius == pytest.approx(1.0, abs=1e-8)
    unstable = Controller(PAPER, sampling=Sampling(rate=500.0, delay_samples=2))
    loop = linear_loops(maryland, _held(unstable), POSE[None])[0]
    assert np.abs(np.linalg.eigvals(loop.A + loop.B @ loop.K)).max() > 1.0
    assert loop_margins(loop, 0).disk_margin == 0.0
    assert simultaneous_disk_margin(loop, [1.0, 1.0, 1.0]) == 0.0


def test_the_common_delay_margin_is_where_the_nonlinear_run_diverges(maryland):
    """500 Hz, the paper's gains: the margin lies between one and two periods of delay
    (the resolution a whole-period delay allows); held at the pose, the run with one
    period is stable and the run with two diverges."""
    controller = Controller(PAPER, sampling=Sampling(rate=500.0))
    loop = linear_loops(maryland, _held(controller), POSE[None])[0]
    margin, period = common_delay_margin(loop), 1.0 / 500.0
    assert period < margin < 2 * period
    late = [Controller(PAPER, Sampling(500.0, delay_samples=k)) for k in (1, 2)]
    result = simulate(maryland, _held(late[0], duration=3.0))  # the fall of its first period
    error = np.abs(result.theta1 - result.theta_ref).max(axis=1)
    assert error[-500:].max() < 0.75 * error[1000:1500].max()  # dying out (the slow pole)
    with pytest.raises(DivergenceError):
        simulate(maryland, _held(late[1], duration=3.0))


def test_the_mu_bound_is_exact_for_uncoupled_loops_and_bounds_the_margins(maryland):
    rng = np.random.default_rng(4)
    diagonal = np.zeros((5, 3, 3), dtype=complex)
    values = rng.normal(size=(5, 3)) + 1j * rng.normal(size=(5, 3))
    diagonal[:, range(3), range(3)] = values
    assert mu_upper_bound(diagonal) == pytest.approx(np.abs(values).max(axis=1), rel=1e-12)
    full = rng.normal(size=(50, 3, 3)) + 1j * rng.normal(size=(50, 3, 3))
    bound = mu_upper_bound(full)
    assert (bound >= np.abs(np.linalg.eigvals(full)).max(axis=1) * (1 - 1e-9)).all()
    assert (bound <= np.linalg.norm(full, ord=2, axis=(1, 2)) * (1 + 1e-12)).all()
    pose = margins(maryland, _held(Controller(PAPER)), POSE).poses[0]
    assert 0.0 < pose.simultaneous_disk_margin <= min(m.disk_margin for m in pose.loops)


def test_dry_friction_is_left_out_of_the_frozen_loop_and_viscous_kept(maryland_params):
    """At rest the smooth sign's slope (coulomb / smoothing_velocity) would count as heavy
    damping that a moving joint does not have: the margins with Coulomb and static friction
    are those with the viscous part alone, which moves them."""
    from maryland.runtime.model.params import Friction

    controller = DELAYED
    found = {}
    for name, friction in {
        "dry": Friction(viscous=0.003, coulomb=0.02, static=0.03),
        "viscous": Friction(viscous=0.003),
        "none": Friction(),
    }.items():
        robot = Robot(maryland_params.replace(friction=friction))
        found[name] = margins(robot, _held(controller), POSE).record()
    assert found["dry"] == found["viscous"] != found["none"]
    with pytest.raises(ParameterError, match="points = 0"):
        margins(Robot(maryland_params), _held(controller), points=0)


def test_margins_along_the_trajectory_write_json_a_plot_and_a_table(tmp_path):
    result = run_cli("margins", "--points", "4", "--out", str(tmp_path / "m"))
    assert result.returncode == 0, result.stderr
    record = json.loads((tmp_path / "m" / "margins.json").read_text())
    assert len(record["poses"]) == 4 and (tmp_path / "m" / "margins.png").stat().st_size > 0
    keys = {"disk_margin", "disk_gain_range", "disk_phase_margin_deg", "gain_margins",
            "phase_margin_deg", "crossover_rad_s", "delay_margin_s"}  # fmt: skip
    assert all(set(loop) == keys for pose in record["poses"] for loop in pose["loops"])
    least = record["minimum"]
    assert set(least) == keys | {"t", "p", "loop"}
    assert least["disk_margin"] == min(
        loop["disk_margin"] for pose in record["poses"] for loop in pose["loops"]
    )
    assert "least disk margin" in result.stdout
    one = run_cli("margins", "--pose", "0", "0", "0.3", "--mode", "discrete", "--rate", "1000",
                  "--out", str(tmp_path / "one"))  # fmt: skip
    assert one.returncode == 0, one.stderr
    assert not (tmp_path / "one" / "margins.png").exists()  # one pose: the table alone


@pytest.mark.parametrize(
    ("words", "message"),
    [
        (["--pose", "0", "0", "0.6"], "unreachable"),
        (["--pose", "0", "0", "0.0826"], "singular pose"),
        (["--points", "0"], "points (--points) = 0"),
        (["--pose", "0", "0", "0.3", "--trajectory", "paper"], "give one"),
        (
            ["--pose", "0", "0", "0.3", "--points", "5"],
            "--points 5 counts poses along the "
            "trajectory; --pose gives one pose: give one or the other",
        ),
        (["--noise-std", "1e-4"], "noise_std = 0.0001 rad is for mode = discrete"),
    ],
)
def test_bad_margins_requests_are_refused_in_one_line(tmp_path, words, message):
    result = run_cli("margins", *words, "--out", str(tmp_path / "m"))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "m").exists()


def test_the_simulators_sensing_options_are_accepted_and_said_to_leave_margins_alone(tmp_path):
    """One option string serves simulate, tune and margins: an encoder and noise are taken,
    the margins those of the same loop without them, and a note says why."""
    discrete = ["--pose", "0", "0", "0.3", "--mode", "discrete", "--rate", "1000"]
    plain = run_cli("margins", *discrete, "--out", str(tmp_path / "plain"))
    sensed = run_cli("margins", *discrete, "--encoder-counts", "4096", "--noise-std", "1e-4",
                     "--out", str(tmp_path / "sensed"))  # fmt: skip
    assert plain.returncode == sensed.returncode == 0, sensed.stderr
    assert "note: --encoder-counts and --noise-std do not enter the margins" in sensed.stderr
    records = [json.loads((tmp_path / f / "margins.json").read_text()) for f in ("plain", "sensed")]
    assert records[0] == records[1]


def test_the_resolvent_of_a_nearly_defective_matrix_is_solved_point_by_point():
    """The grid's eigenvector route is refused where A's eigenvectors are ill-conditioned
    (a Jordan block: a defective A): the response matches a solve per point."""
    from maryland.runtime.sim.analysis.margins import EIGENVECTOR_CONDITION_LIMIT, _Resolvent

    A = np.array([[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -2.0]])
    assert np.linalg.cond(np.linalg.eig(A)[1]) > EIGENVECTOR_CONDITION_LIMIT
    left, right = np.array([[1.0, 2.0, -1.0]]), np.array([[0.5], [0.0], [1.0]])
    s = 1j * np.geomspace(1e-2, 1e2, 50)
    expected = [left @ np.linalg.solve(point * np.eye(3) - A, right) for point in s]
    assert not _Resolvent(A, left, right).modal
    assert np.allclose(_Resolvent(A, left, right)(s), expected, rtol=1e-12, atol=0)
    B = np.diag([-1.0, -2.0, -3.0]) + np.triu(np.ones((3, 3)), 1)  # well-conditioned
    expected = [left @ np.linalg.solve(point * np.eye(3) - B, right) for point in s]
    assert _Resolvent(B, left, right).modal
    assert np.allclose(_Resolvent(B, left, right)(s), expected, rtol=1e-12, atol=0)
