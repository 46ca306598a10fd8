"""Benchmark a calibration: 60 poses, every identifiable entry, in-process and as a command.

Run: ``python scripts/benchmark_calibration.py`` (under a minute). A robot whose limbs'
lengths are 0.1 to 1 mm and whose angles and encoder zeros 0.2 to 0.8 deg off the
drawing, 60 random reachable poses, 2e-5 rad on the readings and 20 um on the positions;
`maryland.runtime.studies.calibration.calibrate` from the drawing with ``estimate =
"geometry"``, frame base (21 unknowns) and fit (24): the first call (it builds the
constraint's derivatives) and the median of the repeats after it; then ``maryland
calibrate`` in fresh processes (start-up, file and outputs included), median. With the
base frame, also the positions sent through the drawing's and the calibrated IK against
where the built robot goes (its FK).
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

POSES, REPEATS, COMMAND_REPEATS = 60, 9, 3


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


def measurements(truth: Params) -> Measurements:
    rng = np.random.default_rng(1)
    poses = random_poses(POSES, seed=3)
    readings = truth.readings(Robot(truth).ik(poses)[..., 0])
    return Measurements(readings + rng.normal(0, 2e-5, readings.shape),
                        poses + rng.normal(0, 20e-6, poses.shape))  # fmt: skip


def positioning_rms(model: Params, truth: Params, count: int = 200) -> float:
    """Positions sent through ``model``'s IK (each encoder servoed to the reading it
    gives) against where ``truth`` goes (its FK of the true angles), RMS m (3-D)."""
    asked = random_poses(count, seed=2)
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


if __name__ == "__main__":
    main()
