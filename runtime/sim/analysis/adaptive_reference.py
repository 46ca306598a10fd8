"""Adaptive high-accuracy simulation of the continuous closed loop, to check RK4 against.

The same closed-loop right-hand side as the fixed-step runs (controller, motor
and plant of `...loop.graph`, compiled), integrated by SciPy's
``solve_ivp`` (DOP853 by default) to tight tolerances, with the reference
evaluated exactly at every time the integrator asks for. Slow (a Python call
per evaluation) and meant for checking the RK4 runs, not for production.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.integrate import solve_ivp

from ...errors import ParameterError
from ...loop.graph import build_rhs
from ...loop.structure import LoopStructure
from ...model.compiled import compile_cached
from ...model.fastcall import BufferedFunction
from ...model.robot import Robot
from ..execution.inputs import constants_vector, feedforward_voltage, initial_states
from ..setup.settings import RunSettings


@functools.cache
def _rhs(structure: LoopStructure) -> BufferedFunction:
    return BufferedFunction(compile_cached(build_rhs(structure)))


def simulate_adaptive(
    robot: Robot,
    settings: RunSettings,
    t_eval: np.ndarray,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    method: str = "DOP853",
) -> dict[str, np.ndarray]:
    """Integrate the continuous closed loop of ``settings`` adaptively (its step unused).

    Parameters
    ----------
    t_eval : ndarray, shape (N,), s
        Output times (increasing, from 0).
    rtol, atol : float
        ``solve_ivp`` tolerances.

    Returns
    -------
    dict
        ``t`` (N,), ``x`` (N, n_x) states (`LoopStructure.state`),
        ``p`` (N, 3) m, ``theta1`` (N, 3) rad, ``nfev`` (int).
    """
    controller, motor, trajectory = settings.controller, settings.motor, settings.trajectory
    if controller.sampling is not None:
        raise ParameterError("the adaptive reference integrates the continuous controller only")
    robot.params.masses()
    structure = settings.structure
    call = _rhs(structure)
    call.inputs["params"][...] = robot.params.vector()
    call.inputs["constants"][...] = constants_vector(structure, settings)  # h, T unused

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        # One point at a time through Robot's single-point paths (the batched
        # desired_motion would pad each call to a whole chunk).
        p, p_dot, p_ddot = (m[0] for m in trajectory.evaluate(np.array([t])))
        theta_dot_ref = robot.jacobian(p) @ p_dot
        r = call.inputs["r"]
        r[0:3] = robot.ik(p)[:, 0]
        r[3:6] = theta_dot_ref
        r[6:9] = feedforward_voltage(
            robot, motor, controller.feedforward, p, p_dot, p_ddot, theta_dot_ref
        )
        call.inputs["x"][...] = x
        call()
        return call.outputs["x_dot"].copy()

    p0 = trajectory.evaluate(np.array([0.0]))[0][0]
    x0 = initial_states(structure, p0)[0]
    solution = solve_ivp(
        rhs,
        (float(t_eval[0]), float(t_eval[-1])),
        x0,
        method=method,
        t_eval=t_eval,
        rtol=rtol,
        atol=atol,
    )
    if not solution.success:
        raise ParameterError(f"the adaptive integration failed: {solution.message}")
    x = solution.y.T
    theta1 = robot.ik(np.ascontiguousarray(x[:, :3]))[:, :, 0]
    return {"t": solution.t, "x": x, "p": x[:, :3], "theta1": theta1, "nfev": solution.nfev}
