"""Benchmark a robustness study against the plain sweep of the same design.

Run: ``python scripts/benchmark_robustness.py`` (about a minute;
``MARYLAND_BENCH_VARIANTS`` sets the size, default 10,000). The real robot's
controller (discrete at 1 kHz, 14-bit encoders, noise, one sample late) over a
0.5 s run (the paper trajectory's first half second), m_p, K_m and the viscous
friction uncertain (Latin hypercube); the criterion: the platform more than 13 mm
off its path. It times the study
(`run_sweep` then `assess`: the rows, then their failure probability) and the
plain sweep of the same design, each into a fresh folder, three times
interleaved, and prints the rows per second of each, their ratio (median of the
pairs) and the study's result.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland.runtime.studies.robustness import RobustnessSpec, assess
from maryland.runtime.studies.sweep import run_sweep

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "10000"))
REPEATS = 3
STUDY = f"""
[base]
preset = "maryland"
duration = 0.5
mode = "discrete"
rate = 1000.0
encoder_counts = 16384
noise_std = 5e-5
delay_samples = 1
gains = [10.0, 16.78, 3.0]
derivative_filter = 0.002
[design]
kind = "lhs"
samples = {VARIANTS}
seed = 5
[[factor]]
name = "m_p"
distribution = "uniform"
low = 0.3
high = 0.6
[[factor]]
name = "K_m"
distribution = "uniform"
low = 0.8
high = 1.1
[[factor]]
name = "viscous"
distribution = "uniform"
low = 0.0
high = 0.01
[[criterion]]
metric = "max_position_distance_m"
above = 0.013
"""


def main() -> None:
    print(machine())
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        (folder / "study.toml").write_text(STUDY)
        spec = RobustnessSpec.from_toml(folder / "study.toml")
        run_sweep(spec.sweep, folder / "warm")  # the builds compiled, the reference cached
        study, sweep, result = [], [], None
        for k in range(REPEATS):
            start = time.perf_counter()
            result = assess(run_sweep(spec.sweep, folder / f"study-{k}"), spec)
            study.append(VARIANTS / (time.perf_counter() - start))
            start = time.perf_counter()
            run_sweep(spec.sweep, folder / f"sweep-{k}")
            sweep.append(VARIANTS / (time.perf_counter() - start))
    ratio = statistics.median(s / p for s, p in zip(study, sweep, strict=True))
    print(f"\n{VARIANTS:,} variants of a 0.5 s run of the real robot's controller, here:")
    print(f"  robustness study {statistics.median(study):8.0f} rows/s (median of {REPEATS})")
    print(f"  plain sweep      {statistics.median(sweep):8.0f} rows/s")
    print(f"  study over sweep, median of the pairs' ratios: {ratio:.3f}x")
    assert result is not None
    low, high = result.interval
    print(
        f"failure probability {result.probability:.4f} ({result.failures} of "
        f"{result.variants}), 95 % Wilson [{low:.4f}, {high:.4f}]; influence: "
        + ", ".join(f"{name} {score:.3f}" for name, score in result.influence)
    )


if __name__ == "__main__":
    main()
