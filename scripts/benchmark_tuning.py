"""Benchmark the two ways ``maryland tune`` searches, on the paper run under a 24 V limit.

Run: ``python scripts/benchmark_tuning.py`` (about a minute). Interleaved
repeats (median of 3) of:

1. the Latin-hypercube search of the LQR weights (2 rounds of 32 candidates,
   each round one batch through the generated whole-run C);
2. L-BFGS-B on the gains with exact reverse-mode gradients through the run
   (`maryland.runtime.studies.gain_descent`), from the paper's gains;
3. L-BFGS-B on the LQR weights (the Latin hypercube's space), the gradient
   chained through the Riccati equation, from the paper's weights.

Both winners are then rerun alone and compared on the same figures: the
worst-limb RMS joint error (the Latin hypercube's objective), the RMS over
all limbs (the descent's), max |V|, and the winner rerun at a quarter of the
step. The gradient's compiled function is built once before the timing (it
is cached per user, like the run library).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Controller, Robot, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.sim.analysis.gradients import run_cost
from maryland.runtime.studies.gain_descent import descend_gains, descend_weights
from maryland.runtime.studies.weight_search import search_weights

REPEATS = 3
VOLTAGE_LIMIT = 24.0


def main() -> None:
    print(machine())
    robot = Robot.preset("maryland")
    controller = Controller(paper_gains(robot.params), voltage_limit=VOLTAGE_LIMIT)
    settings = RunSettings(paper_trajectory(), controller)
    run_cost(robot, settings)  # build (or load) the compiled gradient once
    timings: dict[str, list[float]] = {"lhs": [], "gains": [], "weights": []}
    for _ in range(REPEATS):
        start = time.perf_counter()
        weights = search_weights(robot.params, settings)
        timings["lhs"].append(time.perf_counter() - start)
        start = time.perf_counter()
        descent = descend_gains(robot, settings)
        timings["gains"].append(time.perf_counter() - start)
        start = time.perf_counter()
        by_weights = descend_weights(robot, settings)
        timings["weights"].append(time.perf_counter() - start)
    found = {
        "lhs": (weights.best.gains, weights.evaluated, f"{weights.failed} failed"),
        "gains": (descent.best, descent.runs, descent.message),
        "weights": (by_weights.best, by_weights.runs, by_weights.message),
    }
    print(f"paper run, voltage limit {VOLTAGE_LIMIT:g} V; wall times median of {REPEATS}")
    paper = simulate(robot, settings).metrics
    print(
        f"paper's gains: worst-limb RMS {paper.worst_rms_error_rad:.4g} rad, all limbs "
        f"{np.sqrt(np.mean(np.square(paper.rms_error_rad))):.4g} rad"
    )
    for method, (gains, runs, status) in found.items():
        tuned_controller = dataclasses.replace(controller, gains=gains)
        tuned = dataclasses.replace(settings, controller=tuned_controller)
        metrics = simulate(robot, tuned).metrics
        finer = simulate(robot, dataclasses.replace(tuned, dt=tuned.dt / 4)).metrics
        worst = metrics.worst_rms_error_rad
        print(
            f"{method:>8}: {runs:3d} runs in {statistics.median(timings[method]):5.2f} s; "
            f"K = ({gains.K_i:.4g}, {gains.K_p:.4g}, {gains.K_d:.4g}); worst-limb RMS "
            f"{worst:.4g} rad ({paper.worst_rms_error_rad / worst:.0f}x the paper's), all limbs "
            f"{np.sqrt(np.mean(np.square(metrics.rms_error_rad))):.4g} rad, max |V| "
            f"{metrics.max_abs_voltage_V:.3g} V, at dt/4 {finer.worst_rms_error_rad:.4g} rad "
            f"({status})"
        )


if __name__ == "__main__":
    main()
