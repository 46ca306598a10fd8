"""Benchmark many runs: a 1000-variant Monte Carlo of the paper run.

Run: ``python scripts/benchmark_batch.py`` (a few minutes). Masses and rotor
inertia (m_a, m_b, m_p, I_m) uniform within +-10 % of the paper's, LHS design,
the paper trajectory and LQR-PID gains, RK4 at 1 kHz; the same sweep run
locally on 1 thread, locally on 2 threads, and on a Dask LocalCluster of 2
single-threaded worker processes (loopback). Prints runs per second and the
ratios from this run, and checks the three give identical result tables.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland.runtime.studies.sweep import SweepSpec, run_sweep

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "1000"))

SWEEP = f"""
[base]
preset = "maryland"
trajectory = "paper"

[design]
kind = "lhs"
samples = {VARIANTS}
seed = 1
""" + "".join(
    f'\n[[factor]]\nname = "{name}"\ndistribution = "uniform"\n'
    f"low = {0.9 * value!r}\nhigh = {1.1 * value!r}\n"
    for name, value in (("m_a", 0.184), ("m_b", 0.085), ("m_p", 0.413), ("I_m", 0.00434))
)


def _timed(spec: SweepSpec, folder: Path, label: str, **kwargs: object) -> tuple[float, str]:
    """Seconds of the second of two identical sweeps (the first builds and warms)."""
    run_sweep(spec, folder / f"{label}-warm", group_size=16, **kwargs)  # type: ignore[arg-type]
    start = time.perf_counter()
    table = run_sweep(spec, folder / label, group_size=16, **kwargs)  # type: ignore[arg-type]
    return time.perf_counter() - start, table.read_text()


def main() -> None:
    from distributed import LocalCluster

    print(machine())
    timings, tables = {}, {}
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        (folder / "sweep.toml").write_text(SWEEP)
        spec = SweepSpec.from_toml(folder / "sweep.toml")
        for label, threads in (("local, 1 thread", 1), ("local, 2 threads", 2)):
            timings[label], tables[label] = _timed(
                spec, folder, label.replace(" ", ""), threads=threads
            )
        with LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster:
            label = "Dask LocalCluster, 2 workers"
            timings[label], tables[label] = _timed(
                spec, folder, "dask", scheduler=cluster.scheduler_address
            )
    identical = len(set(tables.values())) == 1
    base = timings["local, 1 thread"]
    print(f"\n{VARIANTS}-variant Monte Carlo of the paper run (18,283 RK4 steps each), warm:")
    for label, seconds in timings.items():
        rate = VARIANTS / seconds
        print(f"  {label:<30} {seconds:7.2f} s  {rate:7.1f} runs/s  {base / seconds:5.2f}x")
    print(f"  result tables identical across the three: {identical}")
    best = max(VARIANTS / s for s in timings.values())
    print(f"target: at least 300 runs/s on 2 cores; measured {best:.0f}")


if __name__ == "__main__":
    main()
