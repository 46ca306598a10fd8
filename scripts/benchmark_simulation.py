"""Benchmark the closed-loop paper run: prints the machine, medians and ratios.

Run: ``python scripts/benchmark_simulation.py`` (a minute or two). Ways to
simulate the same loop (maryland preset, paper trajectory, the paper's
LQR-PID gains, continuous controller, RK4), interleaved, medians:

1. `maryland.simulate`: the generated whole-run C, scalar build, at 1 ms;
2. the same with ``--dt auto`` (`choose_step`), with its step, and its max
   tracking error against the adaptive reference (DOP853, rtol 1e-10);
3. CasADi's C for the step in one chunked ``mapaccum`` call (the engine
   before the generated C), at 1 ms;
4. a Python loop calling the compiled single step once per step;
5. SciPy ``solve_ivp`` (RK45) over a SymPy-``lambdify``-ed model, how most
   users would write it: run on the first seconds only (it is slow) and
   compared per simulated second.

It also prints the one-off costs of a first run (building the whole-run
function, compiling the step) that the call figure excludes.
"""

from __future__ import annotations

import statistics
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import LambdifiedModel, machine

from maryland import Controller, Robot, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.loop.graph import build_step
from maryland.runtime.loop.structure import LoopStructure
from maryland.runtime.model.compiled import compile_cached
from maryland.runtime.model.fastcall import BufferedFunction
from maryland.runtime.sim.analysis.adaptive_reference import simulate_adaptive
from maryland.runtime.sim.analysis.step_choice import choose_step
from maryland.runtime.sim.execution.inputs import constants_vector, initial_states, reference_inputs

SCIPY_WINDOW = 2.0  # s of simulated time for the lambdify + solve_ivp baseline


def main() -> None:
    print(machine())
    robot = Robot.preset("maryland", backend="compiled")
    gains = paper_gains(robot.params)
    trajectory = paper_trajectory()
    settings = RunSettings(trajectory, Controller(gains))

    start = time.perf_counter()
    first = simulate(robot, settings)
    first_total = time.perf_counter() - start
    steps = first.t.size - 1
    simulated = first.t[-1]
    start = time.perf_counter()
    choice = choose_step(robot, settings)
    choice_time = time.perf_counter() - start
    auto_run = simulate(robot, choice.settings)
    simulate(robot, settings, engine="casadi")  # warm: builds CasADi's whole-run function
    calls: dict[str, list[float]] = {"generated": [], "auto": [], "casadi": []}
    for _ in range(9):  # interleaved, so that the machine's drift hits all three alike
        for label, run_settings, engine in (
            ("generated", settings, None), ("auto", choice.settings, None),
            ("casadi", settings, "casadi"),
        ):  # fmt: skip
            result = simulate(robot, run_settings, engine=engine)
            calls[label].append(result.metrics.simulation_call_wall_time_s)
    call, auto, casadi = (statistics.median(calls[k]) for k in ("generated", "auto", "casadi"))
    reference = simulate_adaptive(robot, settings, auto_run.t, rtol=1e-10, atol=1e-12)
    worst = np.abs(auto_run.theta_ref - reference["theta1"]).max(axis=0)
    tracking = np.abs(np.array(auto_run.metrics.max_error_rad) - worst).max()
    print(f"\npaper run: {steps} RK4 steps of 1 ms ({simulated:.2f} s simulated)")
    print(
        f"1. generated C, one call:       {call * 1e3:8.2f} ms (median of 9; "
        f"{call / steps * 1e9:.0f} ns/step)"
    )
    print(
        f"2. the same, --dt auto:         {auto * 1e3:8.2f} ms ({choice.settings.steps} steps of "
        f"{choice.dt * 1e3:.3g} ms; choosing it took {choice_time:.2f} s); max tracking error "
        f"{tracking:.1e} rad from the adaptive reference's"
    )
    print(
        f"3. CasADi's C, one call:        {casadi * 1e3:8.2f} ms ({casadi / call:.2f}x the "
        "generated C)"
    )
    print(
        f"   first run in this process:  {first_total:8.2f} s   (compile the run, once per machine)"
    )

    # 4. Python loop over the compiled single step, same inputs as the run.
    structure = LoopStructure("continuous", False)
    step = BufferedFunction(compile_cached(build_step(structure)))
    u = reference_inputs(robot, settings).u  # the run's own per-step inputs, (N + 1, n_u)
    step.inputs["params"][...] = robot.params.vector()
    step.inputs["constants"][...] = constants_vector(structure, settings)
    x0 = initial_states(structure, trajectory.evaluate(np.array([0.0]))[0][0])[0]

    def python_loop() -> np.ndarray:
        x = step.inputs["x"]
        x[...] = x0
        u_buffer, x_next = step.inputs["u"], step.outputs["x_next"]
        for k in range(steps):  # x_0 -> x_N, the run's last row
            u_buffer[...] = u[k]
            step.trigger()
            x[...] = x_next
        return x.copy()

    loop = statistics.median(timeit.repeat(python_loop, number=1, repeat=3))
    final = python_loop()
    print(
        f"4. Python loop, compiled step: {loop * 1e3:8.2f} ms  (median of 3; {loop / call:5.1f}x "
        f"the one call; same final state to {np.abs(final[:3] - first.p[-1]).max():.1e} m)"
    )

    # 5. SciPy over a SymPy-lambdified model, on the first SCIPY_WINDOW seconds.
    lam = LambdifiedModel()
    vector = robot.params.vector()
    model_ik = lam.theta1

    def reference(t: float) -> tuple[np.ndarray, np.ndarray]:
        p, p_dot, _ = (m[0] for m in trajectory.evaluate(np.array([t])))
        delta = 1e-6
        theta = np.array(
            [
                np.asarray(model_ik(q, vector), dtype=float)
                for q in (p, p - delta * p_dot, p + delta * p_dot)
            ]
        )
        return theta[0], (theta[2] - theta[1]) / (2 * delta)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        p, p_dot, integral = x[0:3], x[3:6], x[6:9]
        theta_ref_t, theta_dot_ref_t = reference(t)
        theta1 = np.asarray(model_ik(p, vector), dtype=float)
        J = robot_free_jacobian(p)
        error = theta_ref_t - theta1
        voltage = (
            gains.K_i * integral + gains.K_p * error + gains.K_d * (theta_dot_ref_t - J @ p_dot)
        )
        p_ddot = lam.forward_dynamics(p, p_dot, 0.99 * voltage, vector)[0]
        return np.concatenate([p_dot, p_ddot, error])

    def robot_free_jacobian(p: np.ndarray, delta: float = 1e-6) -> np.ndarray:
        columns = [
            (
                np.asarray(model_ik(p + delta * e, vector), float)
                - np.asarray(model_ik(p - delta * e, vector), float)
            )
            / (2 * delta)
            for e in np.eye(3)
        ]
        return np.column_stack(columns)

    start = time.perf_counter()
    solution = solve_ivp(rhs, (0.0, SCIPY_WINDOW), x0, rtol=1e-6, atol=1e-9)
    scipy_time = time.perf_counter() - start
    per_second_scipy = scipy_time / SCIPY_WINDOW
    per_second_call = call / simulated
    window_index = int(SCIPY_WINDOW / 1e-3)
    agreement = np.abs(solution.y[:3, -1] - first.p[window_index]).max()
    print(
        f"5. SciPy RK45 + SymPy lambdify: {scipy_time:8.2f} s for the first {SCIPY_WINDOW:g} s "
        f"({solution.nfev} evaluations): {per_second_scipy / per_second_call:,.0f}x the one call "
        f"per simulated second (state at {SCIPY_WINDOW:g} s agrees to {agreement:.1e} m)"
    )
    print(
        f"\ntargets: <= 10 ms at 1 ms (measured {call * 1e3:.1f} ms), <= 5 ms with --dt auto "
        f"(measured {auto * 1e3:.1f} ms), its max tracking error within 1e-6 rad of the "
        f"reference's (measured {tracking:.1e} rad)"
    )


if __name__ == "__main__":
    main()
