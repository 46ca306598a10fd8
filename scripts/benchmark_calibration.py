"""Benchmark a calibration: 60 poses, every identifiable entry, in-process and as a command.

Run: ``python scripts/benchmark_calibration.py`` (under a minute). A robot whose limbs'
lengths are 0.1 to 1 mm and whose angles and encoder zeros 0.2 to 0.8 deg off the
drawing, 60 random reachable poses, 2e-5 rad on the readings and 20 um on the positions;
`maryland.runtime.studies.calibration.calibrate` from the drawing with ``estimate =
"geometry"``, frame base (21 unknowns) and fit (24): the first call (it builds the
constraint's derivatives) and the median of the repeats after it; then ``maryland
calibrate`` in fresh processes (start-up, file and outputs included), median. With the
base frame, also the positions sent through the drawing's and the calibrated IK against
where the built robot goes (its FK). Then the poses: 60 chosen by `choose_poses` from its
3000 random candidates over the workspace, against 60 random ones of the same
candidates: the time, the predicted positioning error and standard errors, and the
positioning error (over the candidates) after calibrations on each, the mean of
`SEEDS` seeded measurements.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Params, Robot
from maryland.runtime.studies.calibration import Measurements, calibrate
from maryland.runtime.studies.calibration_poses import (
    DEFAULT_CANDIDATES,
    DEFAULT_EDGE_MARGIN,
    choose_poses,
    random_candidates,
)

POSES, REPEATS, COMMAND_REPEATS, SEEDS = 60, 9, 3, 5


def built_robot() -> Params:
    drawing = Params.preset("maryland")
    rng = np.random.default_rng(0)
    lengths = {key: tuple(np.array(getattr(drawing, key)) + rng.uniform(-1e-3, 1e-3, 3))
               for key in "abderhsf"}  # fmt: skip
    phi = tuple(np.array(drawing.phi) + np.radians(rng.uniform(-0.8, 0.8, 3)))
    zero = tuple(np.radians(rng.uniform(-0.8, 0.8, 3)))
    return drawing.replace(**lengths, phi=phi, zero_offset=zero)


def random_poses(count: int, seed: int) -> np.ndarray:
    """``count`` random platform positions the drawing's robot reaches, m."""
    rng, drawing, points = np.random.default_rng(seed), Robot.preset("maryland"), []
    while len(points) < count:
        p = rng.uniform([-0.12, -0.12, 0.22], [0.12, 0.12, 0.40])
        if drawing.reachable(p):
            points.append(p)
    return np.array(points)


def measurements(truth: Params, poses: np.ndarray | None = None, seed: int = 1) -> Measurements:
    rng = np.random.default_rng(seed)
    poses = random_poses(POSES, seed=3) if poses is None else poses
    readings = truth.readings(Robot(truth).ik(poses)[..., 0])
    return Measurements(readings + rng.normal(0, 2e-5, readings.shape),
                        poses + rng.normal(0, 20e-6, poses.shape))  # fmt: skip


def positioning_rms(model: Params, truth: Params, asked: np.ndarray | None = None) -> float:
    """Positions sent through ``model``'s IK (each encoder servoed to the reading it
    gives) against where ``truth`` goes (its FK of the true angles), RMS m (3-D); default
    200 random positions."""
    asked = random_poses(200, seed=2) if asked is None else asked
    readings = model.readings(Robot(model).ik(asked)[..., 0])
    reached = Robot(truth).fk(truth.true_angles(readings))
    return float(np.sqrt(np.mean(np.sum((reached - asked) ** 2, axis=1))))


def main() -> None:
    print(machine())
    truth = built_robot()
    data = measurements(truth)
    drawing = Params.preset("maryland")
    for frame in ("base", "fit"):
        start = time.perf_counter()
        result = calibrate(data, drawing, "geometry", frame)
        first = time.perf_counter() - start
        times = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            calibrate(data, drawing, "geometry", frame)
            times.append(time.perf_counter() - start)
        print(f"calibrate, frame {frame}: {len(result.estimates)} unknowns, {POSES} poses: "
              f"first call {first:.3f} s, then median {statistics.median(times):.3f} s of "
              f"{REPEATS}; RMS {result.rms_before * 1e6:.0f} -> "
              f"{result.rms_after * 1e6:.1f} um")  # fmt: skip
        if frame == "base":
            print(f"  positions sent through the IK, 200 poses, RMS error: drawing "
                  f"{positioning_rms(drawing, truth) * 1e6:.0f} um, calibrated "
                  f"{positioning_rms(result.params, truth) * 1e6:.1f} um")  # fmt: skip
    with tempfile.TemporaryDirectory() as folder:
        table = Path(folder) / "poses.csv"
        rows = [",".join(f"{v:.12g}" for v in row)
                for row in np.hstack([data.readings, data.positions])]  # fmt: skip
        table.write_text("theta1_1,theta1_2,theta1_3,x,y,z\n" + "\n".join(rows) + "\n")
        command = [sys.executable, "-m", "maryland.runtime.cli", "calibrate", str(table),
                   "--estimate", "geometry", "--out", str(Path(folder) / "out")]  # fmt: skip
        walls = []
        for _ in range(COMMAND_REPEATS):
            start = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True)
            walls.append(time.perf_counter() - start)
        print(
            f"maryland calibrate (fresh process, outputs written): median "
            f"{statistics.median(walls):.2f} s of {COMMAND_REPEATS}"
        )
    poses_against_random(truth)


def poses_against_random(truth: Params) -> None:
    drawing = Params.preset("maryland")
    start = time.perf_counter()
    choice = choose_poses(drawing, POSES)
    elapsed = time.perf_counter() - start
    pool = random_candidates(Robot(drawing), DEFAULT_CANDIDATES, DEFAULT_EDGE_MARGIN, 0)
    random = pool[np.random.default_rng(1).choice(len(pool), POSES, replace=False)]
    ratio = statistics.median(
        choice.standard_errors[n] / choice.random_standard_errors[n] for n in choice.unknowns
    )
    print(f"calibration-poses: {POSES} of {choice.candidates} candidates in {elapsed:.1f} s; "
          f"predicted positioning {choice.positioning * 1e6:.1f} um against "
          f"{choice.random_positioning * 1e6:.1f} um for {POSES} random candidates; standard "
          f"errors {ratio:.2f} of random's (median)")  # fmt: skip
    region = pool[:200]
    after: dict[str, list[float]] = {"chosen": [], "random": []}
    for seed in range(SEEDS):
        for label, poses in (("chosen", choice.positions), ("random", random)):
            result = calibrate(measurements(truth, poses, seed), drawing)
            after[label].append(positioning_rms(result.params, truth, region))
    chosen, rand = (statistics.mean(after[k]) * 1e6 for k in ("chosen", "random"))
    print(f"  calibrated on each, positions sent through the IK over the candidates, mean of "
          f"{SEEDS}: chosen {chosen:.1f} um, random {rand:.1f} um "
          f"({rand / chosen:.2f}x)")  # fmt: skip


if __name__ == "__main__":
    main()
