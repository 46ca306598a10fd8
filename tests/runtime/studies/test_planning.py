"""maryland plan's planner against the tests' own phase-plane integration (SciPy's ODE
solver on the generated inverse dynamics, not the planner's coefficients or passes), its
bang-bang property, its limits at every sample, the paths and their timing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from maryland import Armature, Motor, Params, Robot
from maryland.runtime.errors import InputError, ParameterError
from maryland.runtime.model.params import Friction
from maryland.runtime.sim.setup.paths import BlendedPath, TimedPath, line_path
from maryland.runtime.sim.setup.trajectory import trajectory_from_tables
from maryland.runtime.studies.planning import PlanLimits, plan

FRICTION_ROBOT = Path(__file__).parents[3] / "scripts" / "maryland-friction.toml"
#: The line the references time: 0.2 m across the workspace at the paper's height.
START, END = np.array([-0.1, 0.02, 0.3]), np.array([0.1, -0.02, 0.28])
VOLTAGE = 24.0
#: An armature whose back-EMF binds within the line (K_b 0.5 V s/rad).
ARMATURE = Motor(armature=Armature(R=1.0, L=1e-3, K_t=0.5, K_b=0.5))


@pytest.fixture(scope="module")
def robot() -> Robot:
    """scripts/maryland-friction.toml with ten times its friction (so that friction is a
    tenth of the torque: a planner that left it out would be seen)."""
    built = Params.from_toml(FRICTION_ROBOT)
    return Robot(built.replace(friction=Friction(viscous=0.03, coulomb=0.2, static=0.3)))


def _reference_duration(robot: Robot, motor: Motor, voltage: float) -> float:
    """The minimum time of the line START -> END, rest to rest, every motor's voltage
    within +-voltage: the classical phase-plane integration (Bobrow; Shin and McKay),
    full speed ahead from the start, full braking back from the end, the switch where
    the two meet. The bounds on s_ddot come from the generated inverse dynamics with
    friction and the motor's static voltage at each (s, s_dot), two calls each."""
    length = float(np.linalg.norm(END - START))
    e = (END - START) / length

    def bounds(s: float, v: float) -> tuple[float, float]:
        p = START + s * e
        p_dot = e * v
        rest = robot.inverse_dynamics(p, p_dot, np.zeros(3))[0]
        unit = robot.inverse_dynamics(p, p_dot, e)[0]
        w = robot.jacobian(p) @ p_dot
        v0 = motor.static_voltage(rest, w)
        dv = motor.static_voltage(unit, w) - v0  # the voltage per unit s_ddot
        one, other = (-voltage - v0) / dv, (voltage - v0) / dv
        return float(np.minimum(one, other).max()), float(np.maximum(one, other).min())

    def ahead(_t, y):
        return [y[1], bounds(y[0], y[1])[1]]

    def back(_t, y):  # time reversed from the end: sigma = length - s
        return [y[1], -bounds(length - y[0], y[1])[0]]

    def arrived(_t, y):
        return y[0] - length

    arrived.terminal = True
    solutions = [
        solve_ivp(
            f,
            (0, 5),
            [0.0, 0.0],
            events=arrived,
            rtol=1e-11,
            atol=1e-13,
            dense_output=True,
            max_step=1e-3,
        )
        for f in (ahead, back)
    ]
    curves = []
    for solution in solutions:
        t = np.linspace(0, solution.t[-1], 40001)
        s, v = solution.sol(t)
        curves.append((s, v, t))
    (s_f, v_f, t_f), (sigma, v_b, t_b) = curves
    s_b = length - sigma[::-1]

    def gap(s: float) -> float:
        return float(np.interp(s, s_f, v_f) - np.interp(s, s_b, v_b[::-1]))

    switch = brentq(gap, 1e-6, length - 1e-6, xtol=1e-13)
    return float(np.interp(switch, s_f, t_f) + np.interp(switch, s_b, t_b[::-1]))


@pytest.mark.parametrize(
    ("motor", "voltage"), [(Motor(), 3.0), (ARMATURE, VOLTAGE)],
    ids=["ideal-motor-friction", "armature"],
)  # fmt: skip
def test_the_minimum_time_is_the_phase_plane_integrations(robot, motor, voltage):
    """Within 0.5 % of the independent integration (measured 0.01-0.02 %); every
    sample's voltage within the limit; on every interval of the grid a constraint at its
    bound but the one where the profile switches from speeding up to braking (the
    bang-bang optimum of a line). The ideal motor at 3 V, where friction is a sixth of
    the torque."""
    planned = plan(robot, line_path(START, END), PlanLimits(voltage=voltage), motor)
    reference = _reference_duration(robot, motor, voltage)
    assert planned.duration == pytest.approx(reference, rel=5e-3)
    assert planned.peak("voltage") <= voltage * (1 + 1e-9)
    assert planned.peak("voltage") >= voltage * 0.999  # the limit is used, not just kept
    assert sum(name == "none" for name in planned.active) <= 1
    assert all(name.startswith("voltage_") for name in planned.active if name != "none")


def test_planning_without_the_back_emf_exceeds_the_voltage(robot):
    """The same line planned as if the armature had no back-EMF is faster on paper, and
    its motion needs more than the supply: by the full model its samples' voltage
    passes 24 V by far (measured 31 V at 13 rad/s)."""
    full = plan(robot, line_path(START, END), PlanLimits(voltage=VOLTAGE), ARMATURE)
    naive = plan(robot, line_path(START, END), PlanLimits(voltage=VOLTAGE), ARMATURE,
                 ignore=["back-emf"])  # fmt: skip
    assert naive.duration < full.duration
    assert naive.peak("voltage") > 1.2 * VOLTAGE
    assert full.peak("voltage") <= VOLTAGE * (1 + 1e-9)


def test_the_speed_and_acceleration_limits_bind(robot):
    """A platform speed limit of 0.5 m/s and 5 m/s^2: the profile cruises at 0.5 m/s
    (the speed named active there), the samples' speed and acceleration within the
    limits; the duration is the trapezoid's L / v + v / a when the motors are strong."""
    limits = PlanLimits(voltage=VOLTAGE, speed=0.5, acceleration=5.0)
    planned = plan(robot, line_path(START, END), limits, points=2000)
    speed = np.linalg.norm(planned.samples["p_dot"], axis=1)
    acceleration = np.linalg.norm(planned.samples["p_ddot"], axis=1)
    assert speed.max() <= 0.5 * (1 + 1e-9) and speed.max() > 0.499
    assert acceleration.max() <= 5.0 * (1 + 1e-6)
    length = float(np.linalg.norm(END - START))
    assert planned.duration == pytest.approx(length / 0.5 + 0.5 / 5.0, rel=2e-3)
    assert {"speed", "acceleration"} <= set(planned.active)


def test_a_blended_path_keeps_its_curvature_and_a_stop_stops(robot):
    """Corners rounded by 10 mm arcs: the platform's acceleration within the limit through
    the arcs (the curvature's s_dot^2 |p''| counts); the same corners unrounded: the
    platform at rest at each."""
    waypoints = [[-0.1, 0, 0.3], [-0.1, 0, 0.27], [0.1, 0, 0.27], [0.1, 0, 0.3]]
    limits = PlanLimits(voltage=VOLTAGE, acceleration=20.0)
    rounded = plan(robot, BlendedPath(np.array(waypoints), 0.01), limits)
    assert np.linalg.norm(rounded.samples["p_ddot"], axis=1).max() <= 20.0 * (1 + 1e-6)
    stopping = plan(robot, BlendedPath(np.array(waypoints), 0.0), limits)
    at_stops = np.searchsorted(stopping.s, stopping.path.stops)
    assert np.array_equal(stopping.s_dot[at_stops], [0.0, 0.0])
    assert stopping.duration > rounded.duration


def test_the_planned_trajectory_file_is_the_plan(robot):
    """The trajectory file's ``path`` segment evaluates as the plan's samples (to 1e-12)."""
    planned = plan(robot, line_path(START, END), PlanLimits(voltage=VOLTAGE))
    loaded = trajectory_from_tables([planned.timed_path.table()], "plan")
    p, p_dot, _ = loaded.evaluate(planned.samples["t"])
    np.testing.assert_allclose(p, planned.samples["p"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_dot, planned.samples["p_dot"], rtol=0, atol=1e-12)
    assert loaded.duration == pytest.approx(planned.duration, rel=1e-12)


def test_a_timed_path_integrates_its_own_velocity():
    """TimedPath: p_dot is the derivative of p and p_ddot of p_dot (central differences
    to 1e-6 relative) across an arc and a line."""
    path = BlendedPath(np.array([[0, 0, 0.3], [0.05, 0, 0.3], [0.05, 0.05, 0.3]]), 0.01)
    s = np.linspace(0, path.length, 201)
    s_dot = np.sin(np.pi * s / path.length) + 1e-3 * (s > 0) * (s < path.length)
    s_dot[[0, -1]] = 0.0
    timed = TimedPath(path, s, s_dot)
    t = np.linspace(0.01, timed.duration - 0.01, 500)
    h = 1e-6
    _, p_dot, p_ddot = timed.evaluate(t)
    ahead, behind = timed.evaluate(t + h), timed.evaluate(t - h)
    np.testing.assert_allclose((ahead[0] - behind[0]) / (2 * h), p_dot, rtol=0, atol=1e-6)
    jumps = np.searchsorted(timed.times, t + h) != np.searchsorted(timed.times, t - h)
    derivative = (ahead[1] - behind[1]) / (2 * h)
    np.testing.assert_allclose(derivative[~jumps], p_ddot[~jumps], rtol=0, atol=1e-4)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda r: plan(r, line_path([0, 0, 0.3], [0.6, 0, 0.3]), PlanLimits(voltage=24.0)),
         "the path leaves the workspace at s = "),
        (lambda r: plan(r, line_path(START, END), PlanLimits(voltage=0.5)),
         "the motors cannot hold the platform on the path: at s = 0.204939 m"),
        (lambda r: plan(r, line_path(START, END), PlanLimits()),
         "nothing limits the motion's speed"),
        (lambda r: PlanLimits(voltage=-1.0), "voltage limit = -1.0 V must be > 0"),
        (lambda r: PlanLimits(voltage=24.0, margin=1.0), "margin = 1.0: the fraction"),
        (lambda r: line_path(START, START), "waypoints 1 and 2 are the same point"),
        (lambda r: BlendedPath(np.array([START, END, START + np.array([0, 0.3, 0])]), 0.5),
         "does not fit the leg from waypoint"),
    ],
    ids=["workspace", "hold", "unlimited", "negative", "margin", "zero-length", "blend"],
)  # fmt: skip
def test_bad_input_is_named(robot, call, message):
    with pytest.raises((ParameterError, InputError), match=message.replace("(", r"\(")):
        call(robot)


def test_the_margin_keeps_voltage_back(robot):
    """--margin 0.25 of 24 V: the plan uses 18 V, and is slower."""
    full = plan(robot, line_path(START, END), PlanLimits(voltage=VOLTAGE))
    held = plan(robot, line_path(START, END), PlanLimits(voltage=VOLTAGE, margin=0.25))
    assert held.peak("voltage") == pytest.approx(18.0, rel=1e-3)
    assert held.duration > full.duration * math.sqrt(24 / 18) * 0.95


def test_a_speed_limit_above_the_planners_cap_is_refused(robot):
    """The planner's bisections stop at 20 m/s: a limit above would bind there silently."""
    with pytest.raises(ParameterError, match="the planner's speeds stop at 20 m/s"):
        plan(robot, line_path(START, END), PlanLimits(voltage=VOLTAGE, speed=50.0))


@pytest.mark.parametrize(
    ("make", "message"),
    [(lambda: PlanLimits(voltage=True), r"voltage limit = True V must be > 0"),
     (lambda: PlanLimits(voltage=24.0, margin=True), r"margin = True: the fraction"),
     (lambda: BlendedPath(np.array([START, END, [0.0, 0.05, 0.3]]), True),
      r"blend_radius = True m must be finite")],
    ids=["voltage", "margin", "blend-radius"],
)  # fmt: skip
def test_a_truth_value_is_no_limit_or_radius(make, message):
    """True is an int to Python, so it passed for 1 V, a margin of 1 or a 1 m radius."""
    with pytest.raises(ParameterError, match=message):
        make()


def test_a_timed_path_must_stop_at_its_paths_corners():
    """A ``path`` segment whose timing runs through an unrounded corner at speed is
    refused (it would turn the platform's velocity at once)."""
    path = BlendedPath(np.array([[0, 0, 0.3], [0.05, 0, 0.3], [0.05, 0.05, 0.3]]), 0.0)
    s = np.linspace(0.0, path.length, 5)  # the corner at 0.05 is s[2]
    with pytest.raises(ParameterError, match=r"stops at its path's corner s = 0\.05 m"):
        TimedPath(path, s, np.array([0.0, 0.1, 0.2, 0.1, 0.0]))
    TimedPath(path, s, np.array([0.0, 0.1, 0.0, 0.1, 0.0]))  # at rest there: taken
