"""maryland: SymPy -> CasADi -> C model of the Maryland (Tsai-Stamper) manipulator.

The runtime API needs no SymPy::

    from maryland import Robot
    robot = Robot.preset("maryland")
    theta = robot.ik([0.0, 0.0, 0.35])          # (3, 3): limbs x (theta1, theta2, theta3)
    p_ddot = robot.forward_dynamics(p, p_dot, tau)

Conventions, equations and errata: MODEL.md (see README).
"""

from maryland.runtime.errors import (
    DivergenceError,
    ForwardKinematicsError,
    InputError,
    MarylandError,
    MissingDynamicsError,
    ModelBuildError,
    ParameterError,
    UnreachableError,
)
from maryland.runtime.params import PARAM_NAMES, PRESET_NAMES, Params
from maryland.runtime.robot import Robot

__all__ = [
    "PARAM_NAMES",
    "PRESET_NAMES",
    "DivergenceError",
    "ForwardKinematicsError",
    "InputError",
    "MarylandError",
    "MissingDynamicsError",
    "ModelBuildError",
    "ParameterError",
    "Params",
    "Robot",
    "UnreachableError",
]
