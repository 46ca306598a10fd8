"""Compare the controllers on the paper run under a 24 V limit: metrics and one plot.

Run: ``python scripts/compare_controllers.py [OUT_DIR]`` (about 10 s; writes
``OUT_DIR/compare_controllers.png``, default ``./compare-out``). Four
controllers on the full nonlinear loop, the same motors and limit:

1. the paper's PID (LQR on the single-link model, Q = I, R = 0.01);
2. the PID tuned by ``maryland tune`` (its Latin-hypercube search of Q, R);
3. the coupled LQR with integral action on the full model linearised at the
   trajectory's start, with the paper's weights;
4. the same coupled design with the tuned weights of 2.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Controller, Robot, RunSettings, paper_gains, paper_trajectory, simulate
from maryland.runtime.fileio import atomic_write_bytes
from maryland.runtime.outputs.plots import compare_errors
from maryland.runtime.sim.design.coupled_lqr import coupled_lqr
from maryland.runtime.studies.weight_search import search_weights

VOLTAGE_LIMIT = 24.0


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("compare-out")
    print(machine())
    robot = Robot.preset("maryland")
    trajectory = paper_trajectory()
    paper = Controller(paper_gains(robot.params), voltage_limit=VOLTAGE_LIMIT)
    start = time.perf_counter()
    tuned = search_weights(robot.params, RunSettings(trajectory, paper)).best
    pose = trajectory.evaluate(np.zeros(1))[0][0]
    controllers = {
        "paper PID": paper.gains,
        "tuned PID": tuned.gains,
        "coupled LQR, Q = I, R = 0.01": coupled_lqr(robot, pose).gains,
        "coupled LQR, tuned Q, R": coupled_lqr(robot, pose, np.diag(tuned.Q), tuned.R).gains,
    }
    print(
        f"paper run, voltage limit {VOLTAGE_LIMIT:g} V; tuned weights Q = diag("
        + ", ".join(f"{v:.4g}" for v in np.diag(tuned.Q))
        + f"), R = {tuned.R:.4g} ({time.perf_counter() - start:.1f} s to find)"
    )
    print(f"{'controller':<30} {'worst RMS [rad]':>16} {'max |e| [rad]':>14} "
          f"{'RMS |p_ref-p| [mm]':>19} {'max [mm]':>9} {'max |V| [V]':>12}")  # fmt: skip
    runs = {}
    for name, gains in controllers.items():
        controller = Controller(gains, voltage_limit=VOLTAGE_LIMIT)
        runs[name] = result = simulate(robot, RunSettings(trajectory, controller))
        m = result.metrics
        print(
            f"{name:<30} {m.worst_rms_error_rad:16.4g} {max(m.max_error_rad):14.4g} "
            f"{m.rms_position_distance_m * 1e3:19.4g} {m.max_position_distance_m * 1e3:9.4g} "
            f"{m.max_abs_voltage_V:12.3g}"
        )
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "compare_controllers.png", compare_errors(runs))
    print(f"wrote {out / 'compare_controllers.png'}")


if __name__ == "__main__":
    main()
