"""Benchmark the paper run in MuJoCo against ours: prints the machine, medians and ratios.

Run: ``python scripts/benchmark_mujoco.py`` (needs ``pip install 'maryland[mujoco]'``;
about a minute). The same closed loop (maryland preset, paper trajectory, the
paper's LQR-PID gains, tau = K_m V) three ways:

1. ours: the one compiled call of `maryland.simulate` (RK4, 1 ms);
2. MuJoCo with the PID in a Python loop at MuJoCo's step
   (`maryland.runtime.interop.mjcf.DEFAULT_TIMESTEP`, the step MuJoCo needs for
   sub-millimetre agreement: see tests/runtime/interop/test_mujoco.py), how a MuJoCo
   user would write it; the integrator state is updated once per step;
3. MuJoCo's own C loop (``mujoco.rollout``) replaying the torques of run 2
   open loop: MuJoCo's speed without Python in the loop.

It also prints how far MuJoCo's platform path is from ours, on the paper run
and on the open-loop cross-validation run of tests/runtime/interop/test_mujoco.py
(`compare_open_loop`) at MuJoCo's default step, with the loop closures'
time constant doubled, at twice the step, and at 5e-4 s.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine
from mujoco import rollout as mujoco_rollout

from maryland import (
    Controller,
    MarylandError,
    Robot,
    RunSettings,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.interop import mjcf
from maryland.runtime.interop.mujoco_run import MujocoRobot, compare_open_loop, import_mujoco
from maryland.runtime.sim.execution.inputs import desired_motion


def main() -> None:
    mujoco = import_mujoco()
    print(machine() + f", mujoco {mujoco.__version__}")
    robot = Robot.preset("maryland", backend="compiled")
    gains = paper_gains(robot.params)
    trajectory = paper_trajectory()
    settings = RunSettings(trajectory, Controller(gains))
    motor = settings.motor

    ours = simulate(robot, settings)
    call = statistics.median(
        simulate(robot, settings).metrics.simulation_call_wall_time_s for _ in range(9)
    )

    dt = mjcf.DEFAULT_TIMESTEP
    steps = round(trajectory.duration / dt)
    times = np.arange(steps + 1) * dt
    p_ref, theta_ref, theta_dot_ref, _ = desired_motion(robot, trajectory, times, "none", motor)
    integral = np.zeros(3)

    def pid(k: int, theta1: np.ndarray, theta1_dot: np.ndarray) -> np.ndarray:
        error = theta_ref[k] - theta1
        integral[...] += dt * error
        error_dot = theta_dot_ref[k] - theta1_dot
        return motor.K_m * (gains.K_i * integral + gains.K_p * error + gains.K_d * error_dot)

    sim = MujocoRobot(robot.params, p0=p_ref[0])
    start = time.perf_counter()
    run = sim.run(steps, pid, measure_gap=False)
    loop_total = time.perf_counter() - start

    replay = MujocoRobot(robot.params, p0=p_ref[0])
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(replay.model, spec))
    mujoco.mj_getState(replay.model, replay.data, state, spec)
    rollouts = []
    for _ in range(3):
        start = time.perf_counter()
        mujoco_rollout.rollout(replay.model, replay.data, state, run.tau[None])
        rollouts.append(time.perf_counter() - start)
    rollout = statistics.median(rollouts)

    # Compare where both runs have samples: our 1 ms grid.
    every = round(1e-3 / dt)
    mj_p = run.p[::every][: ours.p.shape[0]]
    gap = np.linalg.norm(mj_p - ours.p[: mj_p.shape[0]], axis=1)
    print(
        f"\npaper run, {trajectory.duration:.2f} s simulated; ours RK4 at 1 ms, "
        f"MuJoCo (RK4) at {dt:g} s"
    )
    print(f"1. ours, one compiled call:          {call * 1e3:9.2f} ms (median of 9)")
    print(
        f"2. MuJoCo, PID in a Python loop:     {loop_total * 1e3:9.2f} ms ({steps} steps; "
        f"{loop_total / call:6.0f}x ours)"
    )
    print(
        f"3. MuJoCo rollout (C), torques of 2: {rollout * 1e3:9.2f} ms (median of 3; "
        f"{rollout / call:6.1f}x ours)"
    )
    print(
        f"platform paths of 1 and 2 differ by at most {gap.max() * 1e3:.3f} mm "
        f"(RMS {np.sqrt(np.mean(gap**2)) * 1e3:.3f} mm)"
    )

    print(
        "\nopen-loop cross-validation (0.5 s from rest, same torque history), max path difference:"
    )
    dt = mjcf.DEFAULT_TIMESTEP
    cases = (
        (f"step {dt:g} s (default)", dt, None),
        (f"step {dt:g} s, time constant doubled", dt, 2 * mjcf.TIME_CONSTANT_STEPS * dt),
        (f"step {2 * dt:g} s", 2 * dt, None),
        ("step 0.0005 s", 5e-4, None),
    )
    for preset in ("maryland", "maryland-zero-offset"):
        preset_robot = Robot.preset(preset, backend="compiled")
        for label, step, time_constant in cases:
            try:
                found = compare_open_loop(preset_robot, 0.5, step, time_constant)
                figure = f"{found.difference * 1e3:8.4f} mm (loop gap {found.loop_gap:.1e} m)"
            except MarylandError as exc:
                figure = f"failed: {exc}"
            print(f"  {preset:<22} {label:<38} {figure}")


if __name__ == "__main__":
    main()
