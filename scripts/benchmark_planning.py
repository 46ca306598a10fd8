"""Benchmark ``maryland plan``'s planner: 1000 grid points after the first use.

Run: ``python scripts/benchmark_planning.py`` (under a minute). Three plans of
scripts/maryland-friction.toml at 24 V: a 0.2 m line with the ideal motor, the same
line with an armature (R 1 ohm, K_t 0.5 N m/A, K_b 0.5 V s/rad: its back-EMF binds),
and the Adept cycle (scaled into the workspace) with the armature. For each: the
first call in this process (the compiled passes loaded from the build cache, built
there on a machine's first use), then the median of `REPEATS` calls of
`maryland.runtime.studies.planning.plan` and their parts (the path's coefficients, one
reachability pass, the full model's check between grid points), the passes each plan
took, and the velocity limit curve (computed when asked). TOPP-RA's anchor: 1001 grid
points in about 0.3 s (its README); the issue's goal 20 ms.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Armature, Motor, Params, Robot
from maryland.runtime.sim.setup.paths import TimedPath, line_path
from maryland.runtime.studies import planning

REPEATS = 15
ROBOT = Path(__file__).resolve().parent / "maryland-friction.toml"
ARMATURE = Motor(armature=Armature(R=1.0, L=1e-3, K_t=0.5, K_b=0.5))


def median_ms(call, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main() -> None:
    print(machine())
    robot = Robot(Params.from_toml(ROBOT))
    limits = planning.PlanLimits(voltage=24.0)
    line = line_path([-0.1, 0.0, 0.3], [0.1, 0.0, 0.3])
    start = time.perf_counter()
    cycle = planning.adept_cycle(robot)
    print(f"Adept cycle scaled x{cycle.scale:.3g} into the workspace: "
          f"{time.perf_counter() - start:.2f} s")  # fmt: skip
    cases = [("line 0.2 m, ideal motor", line, Motor()), ("line 0.2 m, armature", line, ARMATURE),
             ("Adept cycle, armature", cycle.path, ARMATURE)]  # fmt: skip
    print(f"{'plan':26} {'first':>8} {'median':>8} {'coeffs':>8} {'1 pass':>8} {'check':>8}"
          f" {'passes':>6} {'points':>6} {'duration':>10} {'mvc':>8}")  # fmt: skip
    for name, path, motor in cases:
        start = time.perf_counter()
        plan = planning.plan(robot, path, limits, motor)
        first = 1e3 * (time.perf_counter() - start)
        whole = median_ms(lambda: planning.plan(robot, path, limits, motor))  # noqa: B023
        s = plan.s
        coefficients = median_ms(lambda: planning._grid_coefficients(robot, path, s))  # noqa: B023
        ends = planning._grid_coefficients(robot, path, s)[1]
        one = median_ms(lambda: planning._profile(plan.coefficients, ends, plan.drive, s,  # noqa: B023
                                                  path.stops))  # fmt: skip  # noqa: B023
        timed = TimedPath(path, s, plan.s_dot)
        check = median_ms(lambda: planning._interval_use(robot, motor, limits, timed,  # noqa: B023
                                                         plan.samples))  # fmt: skip  # noqa: B023
        fresh = planning.plan(robot, path, limits, motor)
        start = time.perf_counter()
        _ = fresh.s_dot_limit
        mvc = 1e3 * (time.perf_counter() - start)
        print(f"{name:26} {first:6.1f}ms {whole:6.1f}ms {coefficients:6.1f}ms {one:6.1f}ms "
              f"{check:6.1f}ms {plan.passes:6d} {len(s):6d} {plan.duration * 1e3:8.2f}ms "
              f"{mvc:6.1f}ms")  # fmt: skip
    print("median of", REPEATS, "calls each; 'mvc' the velocity limit curve when first asked")


if __name__ == "__main__":
    main()
