"""Benchmark the real robot's effects: the paper run with every one of them and without.

Run: ``python scripts/benchmark_real_robot.py`` (about a minute;
``MARYLAND_BENCH_VARIANTS`` sets the Monte Carlo's size, default 512). The
paper run (maryland preset, paper trajectory, the paper's LQR-PID gains, 1 ms,
the continuous PID on the ideal robot) against the same run on the real robot,
every effect on (`REAL`): joint friction with its static hump, a torque-limited
driver, and the discrete PID at 1 kHz reading 14-bit encoders with noise, one
sample late, its derivative filtered and K_d lowered to 3 V s/rad (the paper's
10 does not survive the delay), and against that run with every effect off (``none``:
the same discrete controller on the ideal robot and sensors). Interleaved, medians:

1. one run: `maryland.simulate`'s compiled call (the scalar build; the ideal
   robot runs its ideal specialisation, the real one the general, exact step,
   its noise drawn in the call);
2. the Monte Carlo of the paper run (m_a, m_b, m_p, I_m within +-10 %, Latin
   hypercube, the gains held; the real robot's noise seeded per variant) on the
   CPU's vector build over both cores, in runs per second.

It prints each figure, the ratios (targets: the effects cost at most 1.25x, over the
ideal run and over ``none`` alike: one run within 1.25x of each, the Monte Carlo at
>= 0.8x their rates; over ``none`` the ratio is what the effects alone cost) and what the
effects do to the tracking.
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

from maryland import (
    Controller,
    Motor,
    PIDGains,
    Robot,
    RunSettings,
    Sampling,
    paper_gains,
    paper_trajectory,
    simulate,
)  # fmt: skip
from maryland.runtime.model.params import PARAM_NAMES, Friction
from maryland.runtime.sim.execution.executor import execute
from maryland.runtime.sim.execution.inputs import prepare_batch, reference_inputs
from maryland.runtime.sim.execution.noise import variant_seeds
from maryland.runtime.sim.execution.whole_run_c import batch_lanes
from maryland.runtime.studies.designs import Design

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "512"))
REPEATS = 15
#: Monte Carlo passes per case: the machine's noise (+-10 % a pass here) needs a longer median.
MONTE_CARLO_REPEATS = 11
FRICTION = Friction(viscous=0.003, coulomb=0.02, static=0.03, stribeck_velocity=0.05)
#: The real robot's controller and driver (its joints have `FRICTION`).
REAL = {
    "gains": PIDGains(10.0, 16.78, 3.0), "rate": 1000.0, "derivative_filter": 0.002,
    "encoder_counts": 2**14, "noise_std": 5e-5, "delay_samples": 1, "torque_limit": 5.0,
}  # fmt: skip
MASSES = (("m_a", 0.184), ("m_b", 0.085), ("m_p", 0.413), ("I_m", 0.00434))
#: The targets: the effects cost at most 1.25x, over the paper run as it is (``ideal``)
#: and over the same controller without them (``none``); a rate at least 1 / 1.25.
ONE_RUN_TARGET = 1.25
MONTE_CARLO_TARGET = 1.0 / ONE_RUN_TARGET
#: What the ``none`` ratio is: the effects' own cost, the controller held.
_NONE = "the effects alone, the discrete controller held"


def real_settings(trajectory, effects: bool = True) -> RunSettings:
    """The real robot's run of ``trajectory`` (`REAL`), or its controller alone with the
    sensing and the driver's limit left out."""
    sensing = {name: REAL[name] for name in ("encoder_counts", "noise_std", "delay_samples")}
    sampling = Sampling(REAL["rate"], REAL["derivative_filter"], **(sensing if effects else {}))
    controller = Controller(REAL["gains"], sampling)
    motor = Motor(torque_limit=REAL["torque_limit"]) if effects else Motor()
    return RunSettings(trajectory, controller, motor)


def monte_carlo(robot: Robot, settings: RunSettings):
    """The batch of `VARIANTS` mass variants of ``robot`` (its friction kept), each its own
    noise seed."""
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
    seeds = variant_seeds(1, np.arange(VARIANTS))
    return prepare_batch([reference], np.zeros(VARIANTS, dtype=int), params, settings,
                         seeds=seeds)  # fmt: skip


def main() -> None:
    print(machine())
    ideal = Robot.preset("maryland", backend="compiled")
    rough = Robot(ideal.params.replace(friction=FRICTION), backend="compiled")
    paper = RunSettings(paper_trajectory(), Controller(paper_gains(ideal.params)))
    cases = {
        "ideal": (ideal, paper),
        "none": (ideal, real_settings(paper_trajectory(), effects=False)),
        "real": (rough, real_settings(paper_trajectory())),
    }
    results = {name: simulate(*case) for name, case in cases.items()}  # warm
    calls: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(REPEATS):  # interleaved: the machine's drift hits both alike
        for name, case in cases.items():
            calls[name].append(simulate(*case).metrics.simulation_call_wall_time_s)
    call = {name: statistics.median(v) for name, v in calls.items()}
    batches = {name: monte_carlo(*case) for name, case in cases.items()}
    lanes = batch_lanes()
    for batch in batches.values():
        execute(batch, threads=2, traces=False, lanes=lanes)  # warm
    rates: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(MONTE_CARLO_REPEATS):
        for name, batch in batches.items():
            start = time.perf_counter()
            out = execute(batch, threads=2, traces=False, lanes=lanes)
            rates[name].append(VARIANTS / (time.perf_counter() - start))
            assert all(f is None for f in out.failures), name
    rate = {name: statistics.median(v) for name, v in rates.items()}

    steps = results["ideal"].t.size - 1
    print(f"\npaper run, {steps} RK4 steps of 1 ms; the real robot: friction {FRICTION}, {REAL}")
    print(f"1. one run, the compiled call (median of {REPEATS}, interleaved):")
    for name in cases:
        print(f"   {name:9s} {call[name] * 1e3:8.2f} ms")
    # the ratio of each interleaved pair, then their median: the machine's phases cancel
    for base, target in (
        ("ideal", f"target <= {ONE_RUN_TARGET}x"),
        ("none", f"{_NONE}; target <= {ONE_RUN_TARGET}x"),
    ):
        one_run = statistics.median(r / b for r, b in zip(calls["real"], calls[base], strict=True))
        print(f"   real over {base}, median of the pairs' ratios: {one_run:.2f}x ({target})")
    print(
        f"2. Monte Carlo, {VARIANTS} mass variants, {lanes} lanes on 2 threads "
        f"(median of {MONTE_CARLO_REPEATS}, interleaved):"
    )
    for name in cases:
        print(f"   {name:9s} {rate[name]:8.1f} runs/s")
    for base, target in (
        ("ideal", f"target >= {MONTE_CARLO_TARGET}x"),
        ("none", f"{_NONE}; target >= {MONTE_CARLO_TARGET}x"),
    ):
        mc = statistics.median(r / b for r, b in zip(rates["real"], rates[base], strict=True))
        print(f"   real over {base}, median of the pairs' ratios: {mc:.2f}x the rate ({target})")
    print("what the real robot does to the paper run:")
    for name, result in results.items():
        m = result.metrics
        print(
            f"   {name:9s} RMS joint error {max(m.rms_error_rad):.5f} rad, max platform error "
            f"{m.max_position_distance_m * 1e3:.2f} mm, max |V| {m.max_abs_voltage_V:.3f} V, "
            f"chatter {max(m.rms_voltage_change_V):.3f} V"
        )


if __name__ == "__main__":
    main()
