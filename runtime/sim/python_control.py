"""The paper's closed loop as python-control systems: the plant (`Robot.nlsys`) and the
continuous PID as its own nonlinear system, joined by `control.interconnect`.

The PID is the continuous one of ``maryland simulate`` (derive/CONVENTIONS.md section
5), the loop graph's own law (`..loop.graph.build_pid_continuous_law`, evaluated by
CasADi): `..loop.graph.CONTINUOUS_LAW`, e = theta_ref - theta1, clipped at the voltage
limit, its integral z held while the clipped voltage would push further (anti-windup);
the reference theta_ref, theta_dot_ref is the inverse kinematics of the run's trajectory
at each time (its last point held at rest after it ends). The motor is tau = K_m V or
the run's armature. ``control.input_output_response`` of the loop then integrates what
``simulate``'s RK4 does at its step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError
from ..loop.graph import build_pid_continuous_law
from ..loop.settings import PIDGains
from ..model.nonlinear_plant import VOLTAGE_NAMES, linearised_as
from ..model.robot import Robot
from .execution.inputs import pid_config
from .setup.settings import RunSettings
from .setup.trajectory import checked_motion

if TYPE_CHECKING:
    import control

#: The PID system's states: the integrals of the joint errors, rad s.
INTEGRAL_NAMES = [f"integral_{i}" for i in (1, 2, 3)]


def closed_loop_nlsys(robot: Robot, settings: RunSettings) -> control.InterconnectedSystem:
    """The run's closed loop (see the module's docstring): no inputs; outputs the plant's
    (theta1_*, theta1_dot_*, p_*) and the voltages; states the plant's, then the PID's
    integrals. Its initial state is `initial_state`.

    Raises
    ------
    InputError
        A run this continuous system does not model: the discrete controller, a coupled
        controller, feedforward, a driver limit.
    """

    controller, motor, gains = settings.controller, settings.motor, settings.controller.gains
    refused = [
        (settings.controller_rate is not None, "the discrete controller (a sampled loop)"),
        (not isinstance(gains, PIDGains), "a coupled controller"),
        (controller.feedforward != "none", "feedforward"),
        (bool(np.isfinite(motor.torque_limit) or np.isfinite(motor.current_limit)),
         "a driver's limit"),
    ]  # fmt: skip
    named = [what for refuse, what in refused if refuse]
    if named:
        raise InputError(f"closed_loop_nlsys models the paper's continuous PID; not {named[0]}")
    system = _loop(robot, settings)
    model = robot.linearised()
    if model is not robot:  # its linearisation follows the rule: without dry friction
        linearised_as(system, _loop(model, settings))
    return system


def _loop(robot: Robot, settings: RunSettings) -> control.InterconnectedSystem:
    """`closed_loop_nlsys` of ``robot`` as it is."""
    import control

    motor = settings.motor
    armature = motor.armature
    plant = (
        robot.nlsys("voltage", K_m=motor.K_m) if armature is None
        else robot.nlsys("voltage", armature=(armature.R, armature.L, armature.K_t, armature.K_b))
    )  # fmt: skip
    trajectory = settings.trajectory

    def reference(t: float) -> tuple[np.ndarray, np.ndarray]:
        """theta_ref and theta_dot_ref at ``t`` (the last point at rest after the end)."""
        moving = t < trajectory.duration
        p, p_dot, _ = checked_motion(trajectory, np.array([min(t, trajectory.duration)]))
        velocity = p_dot[0] if moving else np.zeros(3)
        return robot.ik(p[0])[:, 0], robot.jacobian(p[0]) @ velocity

    pid_law, config, no_feedforward = build_pid_continuous_law(), pid_config(settings), np.zeros(3)

    def law(t: float, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The integral's rate and the voltage at ``t``."""
        theta_ref, theta_dot_ref = reference(t)
        rate, voltage = pid_law(z, theta_ref, theta_dot_ref, u[:3], u[3:6], no_feedforward, config)
        return np.asarray(rate).ravel(), np.asarray(voltage).ravel()

    def update(t: float, z: np.ndarray, u: np.ndarray, params: Any = None) -> np.ndarray:
        return law(t, z, u)[0]

    def output(t: float, z: np.ndarray, u: np.ndarray, params: Any = None) -> np.ndarray:
        return law(t, z, u)[1]

    measured = [*(f"theta1_{i}" for i in (1, 2, 3)), *(f"theta1_dot_{i}" for i in (1, 2, 3))]
    pid = control.nlsys(update, output, states=INTEGRAL_NAMES, inputs=measured,
                        outputs=VOLTAGE_NAMES, name="pid")  # fmt: skip
    outputs = [*plant.output_labels, *VOLTAGE_NAMES]
    return control.interconnect(
        [plant, pid], inplist=[], outlist=outputs, outputs=outputs,
        name=f"{robot.params.name}_closed_loop",
    )  # fmt: skip


def initial_state(robot: Robot, settings: RunSettings) -> np.ndarray:
    """The loop's state at t = 0 as ``simulate`` starts it: at rest on the trajectory's
    first point moved by the initial offset, no current, no integral."""
    p, _, _ = checked_motion(settings.trajectory, np.array([0.0]))
    start = p[0] + np.asarray(settings.initial_offset)
    currents = np.zeros(3) if settings.motor.armature is not None else np.zeros(0)
    return np.concatenate([start, np.zeros(3), currents, np.zeros(3)])
