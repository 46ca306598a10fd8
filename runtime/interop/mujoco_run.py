"""Run the exported MJCF model (`.mjcf`) in MuJoCo, and compare.

For cross-validation and the benchmark: the same robot, the same torque
history or the same PID loop, integrated by MuJoCo instead of our generated
model (`compare_open_loop` is the comparison the test and the benchmark use).
MuJoCo is optional (``pip install 'maryland[mujoco]'``); everything here
imports it on first use and says how to install it when it is missing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from ..errors import MarylandError
from ..loop.graph import rk4
from ..model.params import Params
from ..model.robot import Robot
from . import mjcf


class MujocoUnavailableError(MarylandError, ImportError):
    """MuJoCo is not installed."""


def import_mujoco() -> ModuleType:
    try:
        import mujoco
    except ImportError as exc:
        raise MujocoUnavailableError(
            "MuJoCo is not installed: pip install 'maryland[mujoco]' (or pip install mujoco)"
        ) from exc
    return mujoco


@dataclass
class MujocoRun:
    """A MuJoCo run sampled at every MuJoCo step.

    Attributes
    ----------
    t : ndarray, shape (N + 1,), s
    p : ndarray, shape (N + 1, 3), m
        Platform position.
    theta1 : ndarray, shape (N + 1, 3), rad
        Actuator angles.
    tau : ndarray, shape (N, 3), N m
        Torque applied over each step.
    loop_gap : float, m
        Largest distance between C_i on a limb and on the platform (how far
        MuJoCo's soft loop closures opened).
    wall_time : float, s
        Time spent stepping (the loop, not the model load).
    """

    t: np.ndarray
    p: np.ndarray
    theta1: np.ndarray
    tau: np.ndarray
    loop_gap: float
    wall_time: float


class MujocoRobot:
    """The MJCF model of ``params`` loaded in MuJoCo, assembled at rest on ``p0``.

    Parameters
    ----------
    params : Params
        Robot (masses required).
    p0 : array_like, shape (3,), m
        Initial platform position (at rest).
    timestep : float, s
        MuJoCo's step (default `.mjcf.DEFAULT_TIMESTEP`).
    time_constant : float, s, optional
        Loop-closure softness (default two steps).
    """

    def __init__(
        self,
        params: Params,
        p0: object = mjcf.HOME,
        timestep: float = mjcf.DEFAULT_TIMESTEP,
        time_constant: float | None = None,
    ) -> None:
        self.mujoco = import_mujoco()
        self.model = self.mujoco.MjModel.from_xml_string(mjcf.mjcf(params, timestep, time_constant))
        self.data = self.mujoco.MjData(self.model)
        self.data.qpos[:] = mjcf.home_qpos(params, p0)
        self.mujoco.mj_forward(self.model, self.data)
        self._actuated = np.array([self.model.joint(f"theta1_{i}").qposadr[0] for i in (1, 2, 3)])
        self._limb_sites = [self.data.site(f"C{i}_limb") for i in (1, 2, 3)]
        self._platform_sites = [self.data.site(f"C{i}_platform") for i in (1, 2, 3)]

    @property
    def timestep(self) -> float:
        """MuJoCo's step, s."""
        return float(self.model.opt.timestep)

    def loop_gap(self) -> float:
        """max_i |C_i(limb) - C_i(platform)| now, m."""
        return max(
            float(np.linalg.norm(limb.xpos - platform.xpos))
            for limb, platform in zip(self._limb_sites, self._platform_sites, strict=True)
        )

    def run(
        self,
        steps: int,
        torque: Callable[[int, np.ndarray, np.ndarray], np.ndarray],
        measure_gap: bool = True,
    ) -> MujocoRun:
        """Step ``steps`` times with the torque ``torque(k, theta1, theta1_dot)`` (N m).

        The torque is held over each step (zero-order hold), like a motor
        command; it may depend on the actuator angles and rates (feedback).
        ``measure_gap=False`` skips the per-step loop-gap check (for timing);
        `MujocoRun.loop_gap` is then NaN.
        """
        if not (isinstance(steps, int) and steps >= 1):
            raise MarylandError(f"steps = {steps!r} must be a positive whole number")
        model, data, step = self.model, self.data, self.mujoco.mj_step
        actuated = self._actuated
        p = np.empty((steps + 1, 3))
        theta1 = np.empty((steps + 1, 3))
        tau = np.empty((steps, 3))
        p[0], theta1[0] = data.qpos[:3], data.qpos[actuated]
        gap = self.loop_gap() if measure_gap else math.nan
        unstable = data.warning[self.mujoco.mjtWarning.mjWARN_BADQACC]
        start = time.perf_counter()
        for k in range(steps):
            tau[k] = data.ctrl[:] = torque(k, data.qpos[actuated], data.qvel[actuated])
            step(model, data)
            if unstable.number:  # MuJoCo resets the state and carries on: we stop
                raise MarylandError(
                    f"MuJoCo became unstable at t = {(k + 1) * self.timestep:.4f} s: "
                    "use a smaller timestep"
                )
            p[k + 1], theta1[k + 1] = data.qpos[:3], data.qpos[actuated]
            if measure_gap:
                gap = max(gap, self.loop_gap())
        wall = time.perf_counter() - start
        t = np.arange(steps + 1) * self.timestep
        return MujocoRun(t=t, p=p, theta1=theta1, tau=tau, loop_gap=gap, wall_time=wall)


@dataclass(frozen=True)
class OpenLoopComparison:
    """MuJoCo's platform path against ours under the same torque history (m each)."""

    difference: float  # max over the run of |p_MuJoCo - p_ours|
    loop_gap: float  # `MujocoRun.loop_gap`
    travel: float  # max |p_ours - p_0|: how far the run moved the robot


def open_loop_torques(robot: Robot, steps: int, dt: float) -> np.ndarray:
    """Holding torque at `mjcf.HOME` plus three 0.05 N m sinusoids, per step, shape (steps, 3)."""
    hold, _ = robot.inverse_dynamics(np.array(mjcf.HOME), np.zeros(3), np.zeros(3))
    t = np.arange(steps)[:, None] * dt
    return hold + 0.05 * np.sin(2 * np.pi * np.array([1.0, 1.3, 1.7]) * t + np.array([0, 1, 2]))


def rigid_path(robot: Robot, torques: np.ndarray, dt: float) -> np.ndarray:
    """Platform path (steps + 1, 3), m: RK4 on our forward dynamics from rest at `mjcf.HOME`.

    The torque of each row is held over its step, as MuJoCo holds ``ctrl``.
    """
    x = np.concatenate([mjcf.HOME, np.zeros(3)])
    path = [x[:3]]

    for tau in torques:

        def rates(state: np.ndarray, _: str, tau: np.ndarray = tau) -> np.ndarray:
            return np.concatenate([state[3:], robot.forward_dynamics(state[:3], state[3:], tau)])

        x = rk4(rates, x, dt)
        path.append(x[:3])
    return np.array(path)


def compare_open_loop(
    robot: Robot,
    duration: float = 0.5,
    timestep: float = mjcf.DEFAULT_TIMESTEP,
    time_constant: float | None = None,
) -> OpenLoopComparison:
    """Run `open_loop_torques` for ``duration`` s in MuJoCo and in our model; compare."""
    steps = round(duration / timestep)
    torques = open_loop_torques(robot, steps, timestep)
    run = MujocoRobot(robot.params, timestep=timestep, time_constant=time_constant).run(
        steps, lambda k, theta1, theta1_dot: torques[k]
    )
    ours = rigid_path(robot, torques, timestep)
    return OpenLoopComparison(
        difference=float(np.linalg.norm(run.p - ours, axis=1).max()),
        loop_gap=run.loop_gap,
        travel=float(np.linalg.norm(ours - ours[0], axis=1).max()),
    )
