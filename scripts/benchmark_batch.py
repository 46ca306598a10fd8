"""Benchmark many runs: the paper run's Monte Carlo by engine and through ``maryland sweep``.

Run: ``python scripts/benchmark_batch.py`` (a few minutes; ``MARYLAND_BENCH_VARIANTS``
sets the Monte Carlo's size, default 1000). The paper run (18,283 RK4 steps of
1 ms) with m_a, m_b, m_p and I_m within +-10 % (Latin hypercube), three ways,
on one thread and on two (each after a warm-up):

1. CasADi's C for the step (the chunked ``mapaccum`` path, the engine before
   the generated whole-run C): a quarter of the variants, it is slow;
2. the generated whole-run C, scalar build (W = 1);
3. the generated whole-run C, the CPU's vector build (W lanes).

Then the whole command, as a user runs it: ``maryland sweep`` on the same
design at dt = 1 ms and with ``--dt auto``, in fresh processes, and its
marginal rate: the extra variants of the same Monte Carlo four times the size
over the extra wall time (the start-up, the one-time loads and the step choice
cancel; with ``--dt auto`` each size gets the step of its own extreme
variants, which it prints: a smaller step for the larger design makes the
marginal rate an underestimate). Medians of interleaved repeats. Results must
agree across the engines.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import Controller, Params, RunSettings, paper_gains, paper_trajectory
from maryland.runtime.model.params import PARAM_NAMES
from maryland.runtime.sim.execution.executor import execute
from maryland.runtime.sim.execution.inputs import prepare_batch, reference_inputs_many
from maryland.runtime.sim.execution.whole_run_c import batch_lanes
from maryland.runtime.studies.designs import Design

VARIANTS = int(os.environ.get("MARYLAND_BENCH_VARIANTS", "1000"))
REPEATS = 5  # of each whole command: a marginal rate is a difference of two wall times
MASSES = (("m_a", 0.184), ("m_b", 0.085), ("m_p", 0.413), ("I_m", 0.00434))


def sweep_file(samples: int) -> str:
    factors = "".join(
        f'\n[[factor]]\nname = "{name}"\ndistribution = "uniform"\n'
        f"low = {0.9 * value!r}\nhigh = {1.1 * value!r}\n"
        for name, value in MASSES
    )
    # The base's gains held for every variant: the batch's controller, so the sweep
    # does the batch's work (without them each variant designs its own PID).
    gains = ", ".join(repr(float(g)) for g in paper_gains(Params.preset("maryland")).as_array())
    return (
        f'[base]\npreset = "maryland"\ntrajectory = "paper"\ngains = [{gains}]\n\n'
        f'[design]\nkind = "lhs"\nsamples = {samples}\nseed = 1\n{factors}'
    )


def batch_of(count: int, of: int):
    """The first ``count`` variants of the ``of``-variant Monte Carlo, as one batch."""
    params = Params.preset("maryland")
    design = Design.from_mapping(tomllib.loads(sweep_file(of)))
    vectors = np.tile(params.vector(), (count, 1))
    for column, (name, _) in zip(design.table()[:count].T, MASSES, strict=True):
        vectors[:, PARAM_NAMES.index(name)] = column
    settings = RunSettings(paper_trajectory(), Controller(paper_gains(params)))
    (reference,) = reference_inputs_many([params], settings)
    return prepare_batch([reference], np.zeros(count, dtype=int), vectors, settings)


def rate(batch, **options) -> tuple[float, np.ndarray]:
    """Runs per second of ``execute(batch, **options)`` (after a warm-up) and the metrics."""
    execute(batch, traces=False, **options)
    start = time.perf_counter()
    output = execute(batch, traces=False, **options)
    return len(batch) / (time.perf_counter() - start), output.metrics


def command_seconds(source: Path, out: Path, dt: str | None) -> tuple[float, float, str]:
    """The whole command's wall time, the run phase it reports (s) and its step."""
    command = [sys.executable, "-m", "maryland.runtime.cli", "sweep", str(source), "--out",
               str(out), "--no-plots", *(["--dt", dt] if dt else [])]  # fmt: skip
    start = time.perf_counter()
    result = subprocess.run(command, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    step = result.stderr.split("dt auto: ")[1].split(" (")[0] if dt else "1 ms"
    return wall, float(result.stdout.split("this run ")[1].split(" s")[0]), step


def main() -> None:
    print(machine())
    lanes = batch_lanes()
    full, quarter = batch_of(VARIANTS, VARIANTS), batch_of(max(VARIANTS // 4, 16), VARIANTS)
    print(
        f"\n{VARIANTS}-variant Monte Carlo of the paper run (18,283 RK4 steps of 1 ms each), warm:"
    )
    print(f"  {'engine':<40} {'1 thread':>12} {'2 threads':>12}   runs/s")
    rows = [
        ("CasADi C, chunked mapaccum (before)", quarter, {"engine": "casadi"}),
        ("generated C, scalar (W = 1)", full, {"lanes": 1}),
        (f"generated C, {lanes} lanes", full, {"lanes": lanes}),
    ]
    metrics, rates = {}, {}
    for label, batch, options in rows:
        one, metrics[label] = rate(batch, threads=1, **options)
        two, _ = rate(batch, threads=2, **options)
        rates[label] = (one, two)
        print(f"  {label:<40} {one:12.1f} {two:12.1f}   ({two / one:.2f}x on two threads)")
    base = rates[rows[0][0]][1]
    for label, _, _ in rows[1:]:
        print(f"  {label} over CasADi's C, two threads: {rates[label][1] / base:.1f}x")
    count = len(quarter)
    reference = metrics[rows[0][0]][:count, :9]
    agreement = max(
        float(np.abs(metrics[label][:count, :9] - reference).max() / np.abs(reference).max())
        for label, _, _ in rows[1:]
    )
    print(f"  metrics agree with CasADi's C to {agreement:.1e} relative")

    sizes = (VARIANTS, 4 * VARIANTS)
    print(
        f"\nmaryland sweep, whole command (median of {REPEATS}, interleaved): marginal rate "
        f"= {sizes[1] - sizes[0]} / (t({sizes[1]} variants) - t({sizes[0]} variants))"
    )
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        sources = {n: folder / f"monte-carlo-{n}.toml" for n in sizes}
        for n, source in sources.items():
            source.write_text(sweep_file(n))
        for dt in (None, "auto"):
            times: dict[int, list] = {n: [] for n in sizes}
            for repeat in range(REPEATS):
                for n in sizes:
                    times[n].append(command_seconds(sources[n], folder / f"{dt}-{n}-{repeat}", dt))
            wall = {n: statistics.median(t for t, _, _ in times[n]) for n in sizes}
            run_phase = statistics.median(r for _, r, _ in times[sizes[0]])
            step = {n: "/".join(sorted({s for _, _, s in times[n]})) for n in sizes}
            marginal = (sizes[1] - sizes[0]) / (wall[sizes[1]] - wall[sizes[0]])
            print(
                f"  {'--dt auto' if dt else 'dt = 1 ms':<10}"
                + ",".join(f" {n} variants (step {step[n]}) {wall[n]:5.2f} s" for n in sizes)
                + f": marginal {marginal:5.0f} runs/s"
            )
            print(
                f"{'':12}the {sizes[0]}-variant command's run phase, with its one-time "
                f"loads: {run_phase:4.2f} s"
            )
    print("targets: >= 600 runs/s at dt = 1 ms, >= 1500 runs/s with --dt auto (marginal)")


if __name__ == "__main__":
    main()
