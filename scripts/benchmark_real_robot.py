"""Benchmark the real robot's effects: the paper run with them and without, one run and many.

Run: ``python scripts/benchmark_real_robot.py`` (a few minutes;
``MARYLAND_BENCH_VARIANTS`` sets the Monte Carlo's size, default 512). The paper
run (maryland preset, paper trajectory, the paper's LQR-PID gains, 1 ms), the
ideal robot against the same robot with joint friction (`FRICTION`: every part
of the law at work, the static hump included), interleaved, medians:

1. one run: `maryland.simulate`'s compiled call (the scalar build; the ideal
   robot runs its frictionless specialisation, the rough one the general step);
2. the Monte Carlo of the paper run (m_a, m_b, m_p, I_m within +-10 %, Latin
   hypercube, the gains held) on the CPU's vector build over both cores, in
   runs per second.

It prints each figure, the ratios (targets: one run with the effects within
1.3x of the ideal one, the Monte Carlo at >= 0.8x the ideal rate) and what the
friction does to the tracking.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Controller, Robot, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.model.params import PARAM_NAMES, Friction
from maryland.runtime.sim.executor import execute
from maryland.runtime.sim.run_inputs import prepare_batch, reference_inputs
from maryland.runtime.sim.run_library import batch_lanes
from maryland.runtime.studies.designs import Design

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "512"))
REPEATS = 15
FRICTION = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
MASSES = (("m_a", 0.184), ("m_b", 0.085), ("m_p", 0.413), ("I_m", 0.00434))
#: The targets of the real-robot issue: with the effects over without.
ONE_RUN_TARGET, MONTE_CARLO_TARGET = 1.3, 0.8


def monte_carlo(robot: Robot, settings: RunSettings):
    """The batch of `VARIANTS` mass variants of ``robot`` (its friction kept)."""
    design = Design.from_mapping({
        "design": {"kind": "lhs", "samples": VARIANTS, "seed": 1},
        "factor": [{"name": name, "distribution": "uniform", "low": 0.9 * value,
                    "high": 1.1 * value} for name, value in MASSES],
    })  # fmt: skip
    params = np.tile(robot.params.vector(), (VARIANTS, 1))
    rows = design.rows(0, VARIANTS)
    for k, (name, _) in enumerate(MASSES):
        params[:, PARAM_NAMES.index(name)] = rows[:, k]
    reference = reference_inputs(robot, settings)  # masses do not move a reference without ff
    return prepare_batch([reference], np.zeros(VARIANTS, dtype=int), params, settings)


def main() -> None:
    print(machine())
    ideal = Robot.preset("maryland", backend="compiled")
    rough = Robot(ideal.params.replace(friction=FRICTION), backend="compiled")
    settings = RunSettings(paper_trajectory(), Controller(paper_gains(ideal.params)))
    robots = {"ideal": ideal, "friction": rough}
    results = {name: simulate(robot, settings) for name, robot in robots.items()}  # warm
    calls: dict[str, list[float]] = {name: [] for name in robots}
    for _ in range(REPEATS):  # interleaved: the machine's drift hits both alike
        for name, robot in robots.items():
            calls[name].append(simulate(robot, settings).metrics.simulation_call_wall_time_s)
    call = {name: statistics.median(v) for name, v in calls.items()}
    batches = {name: monte_carlo(robot, settings) for name, robot in robots.items()}
    lanes = batch_lanes()
    for batch in batches.values():
        execute(batch, threads=2, traces=False, lanes=lanes)  # warm
    rates: dict[str, list[float]] = {name: [] for name in robots}
    for _ in range(5):
        for name, batch in batches.items():
            start = time.perf_counter()
            out = execute(batch, threads=2, traces=False, lanes=lanes)
            rates[name].append(VARIANTS / (time.perf_counter() - start))
            assert all(f is None for f in out.failures), name
    rate = {name: statistics.median(v) for name, v in rates.items()}

    steps = results["ideal"].t.size - 1
    print(f"\npaper run, {steps} RK4 steps of 1 ms; friction {FRICTION}")
    print(f"1. one run, the compiled call (median of {REPEATS}, interleaved):")
    for name in robots:
        print(f"   {name:9s} {call[name] * 1e3:8.2f} ms")
    # the ratio of each interleaved pair, then their median: the machine's phases cancel
    one_run = statistics.median(
        f / i for f, i in zip(calls["friction"], calls["ideal"], strict=True)
    )
    print(
        f"   with friction over ideal, median of the pairs' ratios: {one_run:.2f}x "
        f"(target <= {ONE_RUN_TARGET}x)"
    )
    print(f"2. Monte Carlo, {VARIANTS} mass variants, {lanes} lanes on 2 threads (median of 5):")
    for name in robots:
        print(f"   {name:9s} {rate[name]:8.1f} runs/s")
    mc = statistics.median(f / i for f, i in zip(rates["friction"], rates["ideal"], strict=True))
    print(
        f"   with friction over ideal, median of the pairs' ratios: {mc:.2f}x the rate "
        f"(target >= {MONTE_CARLO_TARGET}x)"
    )
    print("what friction does to the paper run:")
    for name, result in results.items():
        m = result.metrics
        print(
            f"   {name:9s} RMS joint error {max(m.rms_error_rad):.5f} rad, max platform error "
            f"{m.max_position_distance_m * 1e3:.2f} mm, max |V| {m.max_abs_voltage_V:.3f} V"
        )


if __name__ == "__main__":
    main()
