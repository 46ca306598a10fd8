"""The Gymnasium vector environment's steps per second, timed.

Run: ``python scripts/benchmark_envs.py`` (about a minute).

`maryland.envs.MarylandVectorEnv` of the ``track`` task (the paper trajectory, 1 ms
steps, one RK4 step each) at N = 1, 64, 1024 and 8192 environments, on one thread and
on two (the plant's call split in two, this thread stepping one half): environment
steps per second (N per ``step`` call), the median of ``ROUNDS`` rounds, the one- and
two-thread rounds interleaved. Then the same for the real robot's sensing (14-bit
encoder, 1e-4 rad noise, one step of delay) at N = 1024, and the generated call alone
at N = 1024 (what the Python around it costs). Target: >= 1e6 steps/s at N = 1024.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from benchmark import machine

from maryland.envs import MarylandVectorEnv

#: Environments per vector environment.
SIZES = (1, 64, 1024, 8192)
#: Rounds per configuration (medians), and environment steps per round, at least.
ROUNDS, STEPS_PER_ROUND = 7, 20_000
TARGET_N, TARGET_RATE = 1024, 1e6
#: The real robot's sensing and timing, as options.
REAL = {"encoder_counts": 2**14, "noise_std": 1e-4, "delay_steps": 1}


def _round(env: MarylandVectorEnv, actions: np.ndarray) -> float:
    """Environment steps per second of one round of ``env.step``."""
    calls = max(20, STEPS_PER_ROUND // env.num_envs)
    began = time.perf_counter()
    for k in range(calls):
        env.step(actions[k % len(actions)])
    return calls * env.num_envs / (time.perf_counter() - began)


def rates(n: int, options: dict) -> dict[int, list[float]]:
    """Steps per second per round, by thread count, the thread counts interleaved."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.02, 0.02, (16, n, 3))  # small: no episode ends in a round
    envs = {threads: MarylandVectorEnv(n, threads=threads, **options) for threads in (1, 2)}
    for env in envs.values():
        env.reset(seed=0)
        _round(env, actions)  # warm: the library loaded, the pool started
    measured: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(ROUNDS):
        for threads, env in envs.items():
            env.reset(seed=0)
            measured[threads].append(_round(env, actions))
    return measured


def main() -> None:
    print(machine())
    print(f"environment steps per second, median of {ROUNDS} rounds (one thread | two)")
    at_target = 0.0
    for n in SIZES:
        measured = rates(n, {})
        one, two = (statistics.median(measured[t]) for t in (1, 2))
        at_target = one if n == TARGET_N else at_target
        print(f"  N = {n:>5}: {one:10.3g} | {two:10.3g}   (two / one {two / one:.2f})")
    measured = rates(TARGET_N, REAL)
    one, two = (statistics.median(measured[t]) for t in (1, 2))
    print(f"  N = {TARGET_N:>5}, real robot's sensing: {one:10.3g} | {two:10.3g}")
    env = MarylandVectorEnv(TARGET_N)
    env.reset(seed=0)
    batch = env._batch
    voltage = np.zeros((TARGET_N, 3))
    calls = []
    for _ in range(ROUNDS):
        began = time.perf_counter()
        for _ in range(100):
            batch._library.environment_step(
                batch.state, voltage, batch._param_vector, batch._constants, 1
            )
        calls.append(100 * TARGET_N / (time.perf_counter() - began))
    print(f"  N = {TARGET_N:>5}, the generated call alone (one thread): "
          f"{statistics.median(calls):.3g}")  # fmt: skip
    verdict = "met" if at_target >= TARGET_RATE else "NOT met"
    print(f"target >= {TARGET_RATE:.0e} steps/s at N = {TARGET_N}: {at_target:.3g}, {verdict}")


if __name__ == "__main__":
    main()
