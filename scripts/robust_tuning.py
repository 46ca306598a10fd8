"""The README's robust-tuning comparison: the PID tuned on the ideal model against the PID
tuned on the real robot, without and with a disk-margin limit, by both of ``maryland
tune``'s methods, each design then run on the real robot.

Run: ``python scripts/robust_tuning.py`` (about a minute and a half). The real robot is
``maryland-friction.toml`` beside this script in the real controller: discrete at 1 kHz,
14-bit encoders, angle noise of 1e-4 rad, one sample of delay, the derivative filtered
(2 ms), a 24 V supply. The designs, each as ``maryland tune`` makes it:

1. ideal: the Latin-hypercube search of the LQR weights on the ideal robot and sensors
   (the continuous PID), what the tuner gave before it knew the real robot;
2. lhs, real: the same search on the real robot, no limit;
3. lhs, real, disk >= 0.5: the same with ``--min-disk-margin 0.5``;
4. lhs, real, disk >= 0.7: the same with ``--min-disk-margin 0.7``;
5. lhs, worst of 8, disk >= 0.5: the same as 3 over the 8 variants of
   ``uncertainty.toml`` beside this script (``--uncertainty``: payload, viscous
   friction, K_m), scored by the worst and limited on every one;
6. gradient, real: L-BFGS-B on the gains with exact gradients from K = (10, 16.78, 3);
7. gradient, real, disk >= 0.5: the same with ``--min-disk-margin 0.5``.

For each it prints the tuned gains, those at the search box's edge, the time the tuning
took, and on the nominal real robot: the platform's RMS and max error |p_ref - p| (mm),
the voltage chatter (the largest RMS of a motor's voltage change per sample, V), the max
|V|, and along the trajectory (20 poses) the least disk margin of any loop, the least
delay margin (ms, of any loop or all at once) and the least all-loop disk margin.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import DivergenceError, PIDGains, RunSpec, TuningConstraints, simulate
from maryland.runtime.sim.analysis.margins import DEFAULT_POINTS, margins
from maryland.runtime.studies.gain_descent import GAIN_LOG10_BOUNDS, descend_gains
from maryland.runtime.studies.uncertainty import Uncertainty
from maryland.runtime.studies.weight_search import DEFAULT_BOUNDS, at_box_edge, search_weights

HERE = Path(__file__).resolve().parent
ROBOT, UNCERTAINTY = HERE / "maryland-friction.toml", HERE / "uncertainty.toml"
#: The real controller and robot (``maryland tune``'s 24 V supply made explicit).
REAL = {
    "params": ROBOT, "mode": "discrete", "rate": 1000.0, "encoder_counts": 2**14,
    "noise_std": 1e-4, "delay_samples": 1, "derivative_filter": 0.002,
    "voltage_limit": 24.0, "gains": (10.0, 16.78, 3.0),
}  # fmt: skip
IDEAL = {"voltage_limit": 24.0}
DISK, MORE_DISK = TuningConstraints(min_disk_margin=0.5), TuningConstraints(min_disk_margin=0.7)


def by_weights(spec: dict, constraints=None, uncertain: bool = False):
    """The Latin-hypercube search's gains and the weights at the box's edge."""
    run = RunSpec(**spec).resolve()
    uncertainty = Uncertainty.from_toml(UNCERTAINTY, run.robot, run.settings) if uncertain else None
    result = search_weights(run.robot.params, run.settings, constraints=constraints,
                            uncertainty=uncertainty)  # fmt: skip
    logs = np.log10([*np.diag(result.best.Q), result.best.R])
    return result.best.gains, at_box_edge(("Q1", "Q2", "Q3", "R"), logs, DEFAULT_BOUNDS)


def by_gradient(spec: dict, constraints=None):
    """The descent's gains and the gains at the box's edge."""
    run = RunSpec(**spec).resolve()
    result = descend_gains(run.robot, run.settings, constraints=constraints)
    logs = np.log10(result.best.as_array())
    return result.best, at_box_edge(("K_i", "K_p", "K_d"), logs, [GAIN_LOG10_BOUNDS] * 3)


DESIGNS = {
    "1 ideal": lambda: by_weights(IDEAL),
    "2 lhs, real": lambda: by_weights(REAL),
    "3 lhs, real, disk>=0.5": lambda: by_weights(REAL, DISK),
    "4 lhs, real, disk>=0.7": lambda: by_weights(REAL, MORE_DISK),
    "5 lhs, worst of 8, disk>=0.5": lambda: by_weights(REAL, DISK, uncertain=True),
    "6 gradient, real": lambda: by_gradient(REAL),
    "7 gradient, real, disk>=0.5": lambda: by_gradient(REAL, DISK),
}


def on_the_real_robot(gains: PIDGains) -> str:
    """The design's tracking, chatter and margins on the nominal real robot, or why it
    diverged."""
    run = RunSpec(**{**REAL, "gains": tuple(gains.as_array())}).resolve()
    try:
        m = simulate(run.robot, run.settings).metrics
    except DivergenceError as failed:
        return f"diverges: {failed}"
    report = margins(run.robot, run.settings, points=DEFAULT_POINTS)
    delay = min(min(min(loop.delay_margin_s for loop in pose.loops), pose.common_delay_margin_s)
                for pose in report.poses)  # fmt: skip
    together = min(pose.simultaneous_disk_margin for pose in report.poses)
    return (
        f"{m.rms_position_distance_m * 1e3:6.2f} {m.max_position_distance_m * 1e3:7.2f} "
        f"{max(m.rms_voltage_change_V):8.3f} {m.max_abs_voltage_V:6.1f} "
        f"{report.minimum()['disk_margin']:6.3f} {delay * 1e3:7.2f} {together:6.3f}"
    )


def main() -> None:
    print(machine())
    print(f"on the real robot ({ROBOT.name}, discrete 1 kHz, 14-bit encoders, noise 1e-4 "
          f"rad, 1 sample of delay, 2 ms filter, 24 V); margins at {DEFAULT_POINTS} "
          "poses")  # fmt: skip
    print(f"{'design':29s} {'K_i':>7s} {'K_p':>7s} {'K_d':>6s} {'tune s':>6s} "
          f"{'RMS mm':>6s} {'max mm':>7s} {'chatter':>8s} {'max V':>6s} {'disk':>6s} "
          f"{'dly ms':>7s} {'all':>6s}  at the box")  # fmt: skip
    for name, design in DESIGNS.items():
        start = time.perf_counter()
        gains, at_box = design()
        took = time.perf_counter() - start
        print(
            f"{name:29s} {gains.K_i:7.4g} {gains.K_p:7.4g} {gains.K_d:6.3g} {took:6.1f} "
            f"{on_the_real_robot(gains)}  {', '.join(at_box) or '-'}",
            flush=True,
        )
    print("disk: the least per-loop disk margin (the others closed), what --min-disk-margin "
          "limits; dly: the least delay margin; all: the least all-loop disk margin")  # fmt: skip


if __name__ == "__main__":
    main()
