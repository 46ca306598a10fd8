"""The Gymnasium vector environment's steps per second, timed.

Run: ``python scripts/benchmark_envs.py`` (about a minute).

`maryland.envs.MarylandVectorEnv` of the ``track`` task (the paper trajectory, 1 ms
steps, one RK4 step each) at N = 1, 64, 1024 and 8192 environments, on one thread and
on two (the plant's call split in two, this thread stepping one half): environment
steps per second (N per ``step`` call), the median of ``ROUNDS`` rounds, the one- and
two-thread rounds interleaved. A PD on the observation (`K_P`, `K_D`, outside the timed
calls) picks the actions, so that the platform follows the trajectory and the rounds
time steps, not resets; the episodes that ended anyway are counted and printed. Then the
same for the real robot's sensing (14-bit encoder, 1e-4 rad noise, one step of delay)
at N = 1024, and the generated call's share of a step at N = 1024 (the rest is Python
and NumPy). Target: >= 1e6 steps/s at N = 1024.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from benchmark import machine

from maryland.envs import MarylandVectorEnv
from maryland.runtime.envs.environment_batch import OBSERVATION

#: Environments per vector environment.
SIZES = (1, 64, 1024, 8192)
#: Rounds per configuration (medians), and environment steps per round, at least.
ROUNDS, STEPS_PER_ROUND = 7, 10_000
TARGET_N, TARGET_RATE = 1024, 1e6
#: The real robot's sensing and timing, as options.
REAL = {"encoder_counts": 2**14, "noise_std": 1e-4, "delay_samples": 1}


#: Episode ends in the timed rounds, by N (printed: the rounds should time steps).
ENDED: dict[int, int] = {}
#: The PD that picks the actions (the paper's K_p, K_d, V/rad and V s/rad), outside the
#: timed calls: it keeps the platform on the trajectory, so that the rounds time steps.
K_P, K_D = 16.78, 10.03


def _round(env: MarylandVectorEnv, observation: np.ndarray) -> tuple[float, np.ndarray]:
    """Environment steps per second of one round of ``env.step`` (only the calls timed),
    and the last observation."""
    calls, ended, spent = max(20, STEPS_PER_ROUND // env.num_envs), 0, 0.0
    scale = env.options.voltage_limit
    for _ in range(calls):
        error = observation[:, OBSERVATION["theta_ref"]] - observation[:, OBSERVATION["theta1"]]
        rate = (observation[:, OBSERVATION["theta_dot_ref"]]
                - observation[:, OBSERVATION["theta1_dot"]])  # fmt: skip
        action = np.clip((K_P * error + K_D * rate) / scale, -1.0, 1.0)
        began = time.perf_counter()
        observation, _, terminated, truncated, _ = env.step(action)
        spent += time.perf_counter() - began
        ended += int(terminated.sum() + truncated.sum())
    ENDED[env.num_envs] = ENDED.get(env.num_envs, 0) + ended
    return calls * env.num_envs / spent, observation


def rates(n: int, options: dict) -> dict[int, list[float]]:
    """Steps per second per round, by thread count, the thread counts interleaved."""
    envs = {threads: MarylandVectorEnv(n, threads=threads, **options) for threads in (1, 2)}
    for env in envs.values():
        _round(env, env.reset(seed=0)[0])  # warm: the library loaded, the pool started
    ENDED.pop(n, None)
    measured: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(ROUNDS):
        for threads, env in envs.items():
            measured[threads].append(_round(env, env.reset(seed=0)[0])[0])
    return measured


class _TimedLibrary:
    """A run library whose ``environment_step`` adds its wall time to ``spent``."""

    def __init__(self, library) -> None:
        self.library, self.spent = library, 0.0

    def environment_step(self, *args, **kwargs):
        began = time.perf_counter()
        observed = self.library.environment_step(*args, **kwargs)
        self.spent += time.perf_counter() - began
        return observed


def main() -> None:
    print(machine())
    print(f"environment steps per second, median of {ROUNDS} rounds (one thread | two)")
    at_target = 0.0
    for n in SIZES:
        measured = rates(n, {})
        one, two = (statistics.median(measured[t]) for t in (1, 2))
        at_target = one if n == TARGET_N else at_target
        print(f"  N = {n:>5}: {one:10.3g} | {two:10.3g}   (two / one {two / one:.2f}; "
              f"episodes ended while timed: {ENDED.get(n, 0)})")  # fmt: skip
    measured = rates(TARGET_N, REAL)
    one, two = (statistics.median(measured[t]) for t in (1, 2))
    print(f"  N = {TARGET_N:>5}, real robot's sensing: {one:10.3g} | {two:10.3g} "
          f"(episodes ended while timed: {ENDED.get(TARGET_N, 0)})")  # fmt: skip
    env = MarylandVectorEnv(TARGET_N)  # the same PD-driven steps, the generated call timed
    timed = _TimedLibrary(env._batch._library)
    env._batch._library = timed  # type: ignore[assignment]
    shares, calls = [], max(20, STEPS_PER_ROUND // TARGET_N)
    for _ in range(ROUNDS):
        timed.spent = 0.0
        rate, _ = _round(env, env.reset(seed=0)[0])
        shares.append(timed.spent / (calls * TARGET_N / rate))
    print(f"  N = {TARGET_N:>5}, one thread: the generated call's share of a step "
          f"{statistics.median(shares):.0%} (the rest: Python and NumPy)")  # fmt: skip
    verdict = "met" if at_target >= TARGET_RATE else "NOT met"
    print(f"target >= {TARGET_RATE:.0e} steps/s at N = {TARGET_N}: {at_target:.3g}, {verdict}")


if __name__ == "__main__":
    main()
