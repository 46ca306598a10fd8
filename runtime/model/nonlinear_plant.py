"""The plant as a python-control nonlinear input/output system (`Robot.nlsys`).

States p and p_dot (m, m/s; and the armature currents i_1..3, A, where an armature is
modelled), named as `Robot.linearize` names them in task space; inputs the motor torques
tau_1..3 (N m), or the voltages voltage_1..3 (V) through tau = K_m V or the armature;
outputs theta1_1..3 (rad), theta1_dot_1..3 (rad/s: what a PID's derivative reads) and
p_x..p_z (m). The update and output functions call the compiled model's single-point
functions (`Robot.forward_dynamics`, `Robot.ik`, `Robot.jacobian`), a few microseconds a
call.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import InputError
from .linear_plant import INPUT_NAMES, STATE_NAMES

if TYPE_CHECKING:
    import control

    from .params import Params


class PlantModel(Protocol):
    """What the plant's system reads of a robot (`.robot.Robot` is one): its forward
    dynamics, inverse kinematics and Jacobian, and its parameters' name. Named here, not
    imported, so that this module sits below the robot that offers it (`Robot.nlsys`)."""

    params: Params

    def forward_dynamics(self, p: Any, p_dot: Any, tau: Any) -> np.ndarray: ...

    def ik(self, p: Any) -> np.ndarray: ...

    def jacobian(self, p: Any) -> np.ndarray: ...


#: What drives the plant.
PLANT_INPUTS = ("tau", "voltage")
#: The plant's outputs, in order.
OUTPUT_NAMES = [*(f"theta1_{i}" for i in (1, 2, 3)), *(f"theta1_dot_{i}" for i in (1, 2, 3)),
                "p_x", "p_y", "p_z"]  # fmt: skip
VOLTAGE_NAMES = [f"voltage_{i}" for i in (1, 2, 3)]
CURRENT_NAMES = [f"current_{i}" for i in (1, 2, 3)]


def linearised_as(system: Any, linear_model: Any) -> None:
    """Make ``system``'s ``linearize`` (and so ``control.linearize(system, ...)``) that of
    ``linear_model``, the same system of the robot a linearisation takes
    (`.robot.Robot.linearised`: without dry friction); its simulation is unchanged."""
    system.linearize = linear_model.linearize


def plant_nlsys(
    robot: PlantModel,
    inputs: str = "tau",
    K_m: float | None = None,
    armature: tuple[float, float, float, float] | None = None,
) -> control.NonlinearIOSystem:
    """``robot``'s plant as a `control.NonlinearIOSystem` (see the module's docstring).

    Parameters
    ----------
    inputs : {"tau", "voltage"}
    K_m : float, N m/V
        The motor constant of voltage inputs without an armature.
    armature : (R, L, K_t, K_b), optional
        Ohm, H, N m/A, V s/rad: voltage inputs drive L di/dt = V - R i - K_b theta1_dot,
        tau = K_t i, and the currents join the states.
    """
    import control

    if inputs not in PLANT_INPUTS:
        raise InputError(f"inputs = {inputs!r}; valid: {', '.join(PLANT_INPUTS)}")
    if inputs == "tau" and (K_m is not None or armature is not None):
        raise InputError("inputs = 'tau' takes neither K_m nor an armature (the torques drive)")
    if inputs == "voltage" and (K_m is None) == (armature is None):
        raise InputError("inputs = 'voltage' takes K_m (tau = K_m V) or an armature, one")
    states = list(STATE_NAMES["task"]) + (CURRENT_NAMES if armature is not None else [])

    def torque(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        if armature is not None:
            return armature[2] * x[6:9]
        return u if inputs == "tau" else K_m * u

    def update(t: float, x: np.ndarray, u: np.ndarray, params: Any = None) -> np.ndarray:
        p, p_dot = x[:3], x[3:6]
        p_ddot = robot.forward_dynamics(p, p_dot, torque(x, u))
        rates = [p_dot, p_ddot]
        if armature is not None:
            resistance, inductance, _, back_emf = armature
            theta1_dot = robot.jacobian(p) @ p_dot
            rates.append((u - resistance * x[6:9] - back_emf * theta1_dot) / inductance)
        return np.concatenate(rates)

    def output(t: float, x: np.ndarray, u: np.ndarray, params: Any = None) -> np.ndarray:
        p, p_dot = x[:3], x[3:6]
        return np.concatenate([robot.ik(p)[:, 0], robot.jacobian(p) @ p_dot, p])

    return control.nlsys(
        update, output, states=states, inputs=INPUT_NAMES if inputs == "tau" else VOLTAGE_NAMES,
        outputs=OUTPUT_NAMES, name=f"{robot.params.name}_plant",
    )  # fmt: skip
