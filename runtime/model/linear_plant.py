"""The plant linearised at one state, from exact Jacobians of the generated model.

The task-space forward dynamics p_ddot = f(p, p_dot, tau) (the generated
``forward_dynamics``) is differentiated by CasADi's algorithmic
differentiation of its own expression graph (no finite differences):
x = (p, p_dot), x_dot = (p_dot, f), A = d x_dot / d x, B = d x_dot / d tau.
The joint-space form (states theta1, theta1_dot) follows by the local change
of coordinates theta1 = IK(p), theta1_dot = J(p) p_dot, whose Jacobian T is
exact too: A_joint = T A T^-1, B_joint = T B.

`Robot.linearize` is the public entry; this module holds the graph and the
arithmetic so that the closed-loop analyses of ``..sim`` share them.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from .compiled import load_vm_functions
from .manifest import load_manifest

#: The coordinates a linearisation can be expressed in.
COORDINATES = ("task", "joint")
#: Names of the states, inputs and outputs in each coordinate set.
STATE_NAMES = {
    "task": ["p_x", "p_y", "p_z", "p_dot_x", "p_dot_y", "p_dot_z"],
    "joint": [f"theta1_{i}" for i in (1, 2, 3)] + [f"theta1_dot_{i}" for i in (1, 2, 3)],
}
INPUT_NAMES = ["tau_1", "tau_2", "tau_3"]


@functools.cache
def plant_jacobians() -> ca.Function:
    """(x = (p, p_dot), tau, params) -> (A, B, T): x_dot's Jacobians and the joint map's.

    A = d x_dot / d x (6 x 6), B = d x_dot / d tau (6 x 3), T = d (theta1,
    theta1_dot) / d x (6 x 6), all of the generated model's SX graph (loaded
    once per process).
    """
    functions = load_vm_functions(load_manifest())
    p, p_dot, tau = ca.SX.sym("p", 3), ca.SX.sym("p_dot", 3), ca.SX.sym("tau", 3)
    params = ca.SX.sym("params", functions["ik"].nnz_in(1))
    p_ddot, _ = functions["forward_dynamics"](p, p_dot, tau, ca.SX.zeros(3), params)
    x, x_dot = ca.vertcat(p, p_dot), ca.vertcat(p_dot, p_ddot)
    theta1 = functions["ik"](p, params)[0][0, :].T
    theta1_dot = functions["jacobian"](p, params) @ p_dot
    joints = ca.vertcat(theta1, theta1_dot)
    outputs = [ca.jacobian(x_dot, x), ca.jacobian(x_dot, tau), ca.jacobian(joints, x)]
    return ca.Function("plant_jacobians", [x, tau, params], outputs)


def linear_matrices(
    p: np.ndarray, p_dot: np.ndarray, tau: np.ndarray, params: np.ndarray, coordinates: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the plant at (p, p_dot, tau) in ``coordinates`` (`COORDINATES`).

    Parameters
    ----------
    p, p_dot, tau : ndarray, shape (3,)
        m, m/s, N m.
    params : ndarray
        The parameter vector (`Params.vector`).

    Returns
    -------
    A : ndarray, shape (6, 6), 1/s and 1/s^2
    B : ndarray, shape (6, 3), 1/(kg s^2) (task) or 1/(kg m^2 s^2) (joint)
    C : ndarray, shape (3, 6)
        The position rows: p (task) or theta1 (joint).
    """
    A, B, T = (np.array(m) for m in plant_jacobians()(np.r_[p, p_dot], tau, params))
    if coordinates == "joint":
        A, B = T @ A @ np.linalg.inv(T), T @ B
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    return A, B, C
