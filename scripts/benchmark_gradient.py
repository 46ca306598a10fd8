"""Time a whole run's cost alone, its reverse-mode gradient and forward mode for the gains.

Run: ``python scripts/benchmark_gradient.py`` (about a minute the first time:
three functions compile into the cache). The paper run (continuous PID,
1 ms): the rolled-out cost (`maryland.runtime.sim.analysis.gradients.cost_graph`)
evaluated alone; with its reverse-mode gradient in all 24 inputs (3 gains, 21
parameters: what `run_cost` uses); and with forward-mode derivatives in the
3 gains only (``casadi.jtimes``, one forward sweep per gain). Interleaved
repeats, medians. The case for reverse mode: it costs one adjoint sweep for
any number of inputs.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Controller, Robot, RunSettings, paper_gains, paper_trajectory
from maryland.runtime.model.compiled import compile_cached
from maryland.runtime.sim.analysis.gradients import cost_gradient, cost_graph, cost_inputs

REPEATS = 5


def main() -> None:
    print(machine())
    robot = Robot.preset("maryland")
    settings = RunSettings(paper_trajectory(), Controller(paper_gains(robot.params)))
    structure, chunks, arguments = cost_inputs(robot, settings)
    inputs, value = cost_graph(structure, chunks, "rms")
    constants = inputs[3]
    seeds = ca.DM.zeros(constants.numel(), 3)
    for k in range(3):  # the gains lead the constants
        seeds[k, k] = 1.0
    functions = {
        "cost alone": compile_cached(ca.Function("bench_cost", inputs, [value])),
        "reverse, 24 inputs": cost_gradient(structure, chunks, "rms"),
        "forward, 3 gains": compile_cached(
            ca.Function("bench_forward", inputs, [value, ca.jtimes(value, constants, seeds)])
        ),
    }
    for function in functions.values():
        function(*arguments)  # warm up
    times: dict[str, list[float]] = {name: [] for name in functions}
    for _ in range(REPEATS):
        for name, function in functions.items():
            start = time.perf_counter()
            function(*arguments)
            times[name].append(time.perf_counter() - start)
    base = statistics.median(times["cost alone"])
    print(f"paper run, {settings.steps} steps of 1 ms, median of {REPEATS} interleaved calls:")
    for name, values in times.items():
        median = statistics.median(values)
        print(f"  {name:<20} {median:7.3f} s  ({median / base:4.1f}x the cost alone)")
    reverse = np.array(functions["reverse, 24 inputs"](*arguments)[1]).ravel()
    forward = np.array(functions["forward, 3 gains"](*arguments)[1]).ravel()
    n_params = arguments[2].size
    gap = np.abs(reverse[n_params : n_params + 3] - forward).max()
    print(f"  the two modes' gain derivatives agree to {gap:.1e}")


if __name__ == "__main__":
    main()
