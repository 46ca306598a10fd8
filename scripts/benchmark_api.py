"""Benchmark `maryland.simulate` from Python: its wall time beside its compiled call.

Run: ``python scripts/benchmark_api.py`` (under a minute). The paper run
(maryland preset, paper trajectory, the paper's LQR-PID gains, 1 ms),
interleaved, medians of `REPEATS`:

1. repeated: the same settings again (an optimiser's loop, a notebook's
   rerun): the reference comes from `REFERENCES`;
2. first call with a new trajectory: the paper trajectory with its circle's
   radius new at every call (0.06 (1 + k 1e-9) m), so that nothing is cached:
   the trajectory is evaluated, the point map runs and the inputs are
   assembled.

For each, the wall time of the `simulate` call, the compiled call's own
(`Metrics.simulation_call_wall_time_s`, the same call's) and their ratio; and
the first call's wall time over the repeated run's compiled call of the same
pair (a call with nothing beside it: the first call's step check runs beside
its compiled call, on the other core). The minor page faults of each call
(memory paged in: a cost of its own on a VM).
"""

from __future__ import annotations

import dataclasses
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Controller, Robot, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.sim.execution.inputs import REFERENCES
from maryland.runtime.sim.setup.trajectory import Circle, Sequence

REPEATS = 15
#: The targets of issue 18: wall time over the compiled call's.
REPEATED_TARGET, FIRST_CALL_TARGET = 1.25, 2.0


def new_trajectory(k: int) -> Sequence:
    """The paper trajectory with its circle's radius scaled by 1 + k 1e-9 (a new value)."""
    descent, circle, ascent = paper_trajectory().pieces
    assert isinstance(circle, Circle)
    wider = dataclasses.replace(circle, radius=circle.radius * (1 + k * 1e-9))
    return Sequence([descent, wider, ascent], name=f"paper, radius x (1 + {k}e-9)")


def timed(robot: Robot, settings: RunSettings) -> tuple[float, float, int]:
    """(wall time of `simulate`, the compiled call's), s, and its minor page faults."""
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    start = time.perf_counter()
    result = simulate(robot, settings)
    wall = time.perf_counter() - start
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    return wall, result.metrics.simulation_call_wall_time_s, faults


def main() -> None:
    print(machine())
    robot = Robot.preset("maryland", backend="compiled")
    controller = Controller(paper_gains(robot.params))
    paper = paper_trajectory()
    repeated = RunSettings(paper, controller)
    for _ in range(3):  # warm: builds, loads, the cache's first entry
        simulate(robot, repeated)
        simulate(robot, RunSettings(new_trajectory(-1), controller))
    walls: dict[str, list[float]] = {"repeated": [], "first": []}
    calls: dict[str, list[float]] = {"repeated": [], "first": []}
    faults: dict[str, list[int]] = {"repeated": [], "first": []}
    for k in range(REPEATS):  # interleaved: the machine's drift hits both alike
        fresh = RunSettings(new_trajectory(k + 1), controller)
        for label, settings in (("repeated", repeated), ("first", fresh)):
            wall, call, paged = timed(robot, settings)
            walls[label].append(wall)
            calls[label].append(call)
            faults[label].append(paged)
    print(f"\npaper run, {repeated.steps} RK4 steps of 1 ms; simulate() from Python, median of "
          f"{REPEATS} (interleaved):")  # fmt: skip
    ratios = {}
    for label, text in (("repeated", "1. repeated run"),
                        ("first", "2. first call, new trajectory")):  # fmt: skip
        wall, call = statistics.median(walls[label]), statistics.median(calls[label])
        ratios[label] = statistics.median(
            w / c for w, c in zip(walls[label], calls[label], strict=True)
        )
        paged = statistics.median(faults[label])
        print(f"{text:<32} wall {wall * 1e3:7.2f} ms, its compiled call {call * 1e3:7.2f} ms: "
              f"{ratios[label]:.2f}x; {paged:.0f} page faults")  # fmt: skip
    undisturbed = statistics.median(
        w / c for w, c in zip(walls["first"], calls["repeated"], strict=True)
    )
    print(f"   first call over the repeated run's compiled call: {undisturbed:.2f}x")
    print(f"   ({len(REFERENCES)} references cached)")
    print(
        f"\ntargets: repeated <= {REPEATED_TARGET}x the compiled call (measured "
        f"{ratios['repeated']:.2f}x), first call with a new trajectory <= {FIRST_CALL_TARGET}x "
        f"(measured {ratios['first']:.2f}x)"
    )


if __name__ == "__main__":
    main()
