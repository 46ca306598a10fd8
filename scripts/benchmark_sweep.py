"""Benchmark a large sweep: 100,000 variants of a short run, locally and on a Dask cluster.

Run: ``python scripts/benchmark_sweep.py`` (a minute or two;
``MARYLAND_BENCH_VARIANTS`` sets the size). The design: m_p and K_p by Latin
hypercube over a 0.5 s trajectory (a hold, then a 1.4 cm step). It prints the
rows per second, the peak memory of the process, the time per variant of the
first and the last 10 % of the sweep (their ratio shows whether the cost per
variant grows with the rows written), the time to write a part at the start
and at the end, and whether a 2-worker Dask LocalCluster on loopback gives the
same table.
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Params, load_sweep, paper_gains
from maryland.runtime.studies.sweep import SweepSpec, run_sweep
from maryland.runtime.studies.sweep_store import PART_ROWS, SweepStore

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "100000"))
TRAJECTORY = """
name = "hold-and-step"
[[segment]]
type = "hold"
point = [0.0, 0.0, 0.30]
duration = 0.25
[[segment]]
type = "line"
start = [0.0, 0.0, 0.30]
end = [0.01, 0.0, 0.29]
duration = 0.25
"""
# One controller held for every variant (K_p replaced by the factor): the
# sweep's work is the rows' runs, not their PID designs.
GAINS = ", ".join(repr(float(g)) for g in paper_gains(Params.preset("maryland")).as_array())
SWEEP = f"""
[base]
trajectory = "step.toml"
gains = [{GAINS}]
[design]
kind = "lhs"
samples = {VARIANTS}
seed = 4
[[factor]]
name = "m_p"
distribution = "uniform"
low = 0.3
high = 0.5
[[factor]]
name = "K_p"
distribution = "uniform"
low = 10.0
high = 40.0
"""


def main() -> None:
    from distributed import LocalCluster

    print(machine())
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        (folder / "step.toml").write_text(TRAJECTORY)
        (folder / "sweep.toml").write_text(SWEEP)
        spec = SweepSpec.from_toml(folder / "sweep.toml")
        writes: list[float] = []
        original_flush = SweepStore.flush

        def timed_flush(store: SweepStore) -> None:  # keeps every part's write time
            original_flush(store)
            writes[:] = store.write_times

        SweepStore.flush = timed_flush  # type: ignore[method-assign]
        marks: list[tuple[float, int]] = []
        start = time.perf_counter()
        run_sweep(spec, folder / "local", progress=lambda done, _: marks.append(
            (time.perf_counter(), done)))  # fmt: skip
        elapsed = time.perf_counter() - start
        SweepStore.flush = original_flush  # type: ignore[method-assign]
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        times, done = (np.array(column) for column in zip(*marks, strict=True))
        tenth = VARIANTS // 10
        first = np.searchsorted(done, tenth)
        last = np.searchsorted(done, VARIANTS - tenth)
        # from the first group's end: the start-up (loading the library) is not a variant's cost
        head = (times[first] - times[0]) / (done[first] - done[0])
        tail = (times[-1] - times[last]) / (done[-1] - done[last])
        print(f"\n{VARIANTS:,}-variant sweep of a 0.5 s run (500 RK4 steps), here:")
        print(f"  {elapsed:.1f} s, {VARIANTS / elapsed:,.0f} rows/s, peak RSS {peak:.0f} MiB")
        print(
            f"  time per variant: first 10 % {head * 1e6:.1f} us, last 10 % {tail * 1e6:.1f} us "
            f"(ratio {tail / head:.2f})"
        )
        print(
            f"  {len(writes)} parts of up to {PART_ROWS:,} rows; writing one took (median of 3) "
            f"{np.median(writes[:3]) * 1e3:.1f} ms at the start, "
            f"{np.median(writes[-3:]) * 1e3:.1f} ms at the end"
        )
        local = load_sweep(folder / "local")
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=":0") as cluster:  # fmt: skip
            start = time.perf_counter()
            run_sweep(spec, folder / "dask", scheduler=cluster.scheduler_address)
            dask_time = time.perf_counter() - start
        remote = load_sweep(folder / "dask")
        same = all(
            np.array_equal(
                local[name].to_numpy(zero_copy_only=False),
                remote[name].to_numpy(zero_copy_only=False),
                equal_nan=local.schema.field(name).type == "double",
            )
            for name in local.column_names
        )
        print(
            f"  Dask LocalCluster, 2 workers: {dask_time:.1f} s, {VARIANTS / dask_time:,.0f} "
            f"rows/s; the same table as here: {same}"
        )
    print("targets: peak memory under 1 GiB; last 10 % within 1.2x of the first")


if __name__ == "__main__":
    main()
