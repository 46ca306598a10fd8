"""Benchmark what a diverged variant costs in a batch against one that finishes.

Run: ``python scripts/benchmark_failures.py`` (about a minute; ``MARYLAND_BENCH_VARIANTS``
sets the batch's size, default 2000). The Monte Carlo of `benchmark_real_robot.py`
(masses within +-10 %, each variant its own noise seed) on the robot with its sensing
(14-bit encoders, noise, one sample of delay, 1 kHz; no friction, no driver limit), twice:
with K_d 3 V s/rad and a 2 ms derivative filter (every variant finishes) and with the
paper's K_d 10.03 unfiltered (most diverge: the delay), on the CPU's vector build over
both cores; interleaved, medians. It prints each batch's time, how many diverged and
when (the median divergence step), and the cost of a variant in each, with their ratio
(the issue's target: a failed variant costs no more than an ok one).
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import benchmark_real_robot
from benchmark import machine
from benchmark_real_robot import REAL, monte_carlo, real_settings

from maryland import Motor, PIDGains, Robot, paper_trajectory
from maryland.runtime.loop.metrics import DIVERGED_STEP, RUN_COLUMNS
from maryland.runtime.sim.execution.executor import execute
from maryland.runtime.sim.execution.whole_run_c import batch_lanes

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "2000"))
REPEATS = 5
#: The paper's K_d, V s/rad, which the delay makes diverge.
PAPER_KD = 10.03


def main() -> None:
    print(machine())
    benchmark_real_robot.VARIANTS = VARIANTS
    robot = Robot.preset("maryland", backend="compiled")
    held = dataclasses.replace(real_settings(paper_trajectory()), motor=Motor())
    gains = REAL["gains"]
    unfiltered = dataclasses.replace(held.controller.sampling, derivative_filter=0.0)
    paper = dataclasses.replace(held, controller=dataclasses.replace(
        held.controller, gains=PIDGains(gains.K_i, gains.K_p, PAPER_KD), sampling=unfiltered,
    ))  # fmt: skip
    batches = {"K_d 3": monte_carlo(robot, held), "paper K_d": monte_carlo(robot, paper)}
    times: dict[str, list[float]] = {name: [] for name in batches}
    outputs = {name: execute(batch, threads=2, traces=False) for name, batch in batches.items()}
    for _ in range(REPEATS):
        for name, batch in batches.items():
            start = time.perf_counter()
            outputs[name] = execute(batch, threads=2, traces=False)
            times[name].append(time.perf_counter() - start)
    print(f"{VARIANTS} variants of the paper run with the real sensing, {batch_lanes()} lanes, "
          f"2 threads; median of {REPEATS}")  # fmt: skip
    steps = batches["K_d 3"].steps
    per_ok = statistics.median(times["K_d 3"]) / VARIANTS
    for name in batches:
        diverged = outputs[name].metrics[:, RUN_COLUMNS.index(DIVERGED_STEP)]
        failed = diverged >= 0
        when = (
            f", median at step {np.median(diverged[failed]):.0f} of {steps}" if failed.any() else ""
        )
        print(f"  {name:10} {statistics.median(times[name]):6.2f} s; diverged {int(failed.sum())}"
              f"{when}")  # fmt: skip
    count = (outputs["paper K_d"].metrics[:, RUN_COLUMNS.index(DIVERGED_STEP)] >= 0).sum()
    if count:
        ok = VARIANTS - count
        per_failed = (statistics.median(times["paper K_d"]) - ok * per_ok) / count
        print(f"  a variant: ok {per_ok * 1e3:.3f} ms, failed {per_failed * 1e3:.3f} ms "
              f"({per_failed / per_ok:.2f}x; target <= 1)")  # fmt: skip


if __name__ == "__main__":
    main()
