"""Identification from a logged run (``maryland identify``) and its excitation design
(``maryland excite``), timed.

Run: ``python scripts/benchmark_identification.py`` (about two minutes; the first run on
a machine also compiles the fit's segment function into the cache, timed apart).

1. The log: the paper run (18.28 s at 1 kHz: 18,284 rows) of a robot whose payload,
   rotor inertia and friction differ from ``maryland-friction.toml``'s (m_p 0.45 kg, I_m
   0.005 kg m^2, viscous 0.004 N m s/rad, Coulomb 0.025 N m), in the real controller
   (14-bit encoders, 1e-4 rad of noise, one sample of delay); the angles as it read them.
2. The fit of m_p, I_m, viscous and Coulomb friction from ``maryland-friction.toml``'s
   values (8 %, 13 %, 25 %, 20 % off), wall time the median of 3; the estimates against
   the truth in standard errors. Target: under 30 s.
3. ``excite`` for the same names (48 candidates of 10 s): the Fisher information's
   condition number on its trajectory against the paper trajectory's.
4. Scale: the same fit on 24 such logs (the paper run with 24 noise seeds: 438,816 rows,
   about 7 min of a 1 kHz log), once: wall time and the process's peak resident memory.
   Targets: under 60 s and 1 GB.
"""

from __future__ import annotations

import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from benchmark import machine

from maryland import Params, RunSpec, simulate
from maryland.runtime.cli.identify_commands import EXCITE_VOLTAGE_LIMIT
from maryland.runtime.model.params import Friction
from maryland.runtime.studies.excitation import excite
from maryland.runtime.studies.identification import identify, load_fit_functions
from maryland.runtime.studies.run_log import RunLog

ROBOT = Path(__file__).resolve().parent / "maryland-friction.toml"
REAL = {"mode": "discrete", "rate": 1000.0, "encoder_counts": 2**14, "noise_std": 1e-4,
        "delay_samples": 1, "derivative_filter": 0.002, "gains": (10.0, 16.78, 3.0)}  # fmt: skip
TRUE = {"m_p": 0.45, "I_m": 0.005, "viscous": 0.004, "coulomb": 0.025}
REPEATS = 3
TARGET_S = 30.0
SCALE_LOGS, SCALE_TARGET_S, SCALE_TARGET_MB = 24, 60.0, 1024.0


def main() -> None:
    print(machine())
    start = Params.from_toml(ROBOT)
    friction = Friction(viscous=TRUE["viscous"], coulomb=TRUE["coulomb"], static=0.03,
                        stribeck_velocity=0.05)  # fmt: skip
    truth = start.replace(name="truth", m_p=TRUE["m_p"], I_m=TRUE["I_m"], friction=friction)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "truth.toml"
        path.write_text(truth.to_toml())
        runs = [RunSpec(params=path, seed=seed, **REAL).resolve() for seed in range(SCALE_LOGS)]
    run = runs[0]
    logs = []
    for seeded in runs:
        result = simulate(seeded.robot, seeded.settings)
        logs.append(RunLog(f"paper run, seed {seeded.settings.seed}", result.t, result.voltage,
                           "voltage", result.measured_theta1(), (), ()))  # fmt: skip
    log = logs[0]
    print(f"1. the log: {len(log)} rows over {log.t[-1]:.2f} s (1 kHz), 14-bit encoders, "
          "noise 1e-4 rad, 1 sample of delay")  # fmt: skip
    loaded = time.perf_counter()
    load_fit_functions()
    print(f"   the fit's two functions, compiled or loaded from the cache: "
          f"{time.perf_counter() - loaded:.1f} s (once per machine and version)")  # fmt: skip
    times, fit = [], None
    for _ in range(REPEATS):
        began = time.perf_counter()
        fit = identify([log], start, list(TRUE), K_m=run.settings.motor.K_m)
        times.append(time.perf_counter() - began)
    assert fit is not None
    median = statistics.median(times)
    verdict = "met" if median < TARGET_S else "NOT met"
    print(f"2. the fit of {', '.join(TRUE)}: {median:.1f} s (median of {REPEATS}: "
          f"{', '.join(f'{t:.1f}' for t in times)}), {fit.iterations} iterations, RMS "
          f"residual {fit.rms_fit_rad:.3g} rad; target < {TARGET_S:g} s: {verdict}")  # fmt: skip
    print(f"   {'name':<9}{'start':>10}{'truth':>10}{'estimate':>12}{'error':>10}{'in SE':>8}")
    for name, estimate in fit.estimates.items():
        error = estimate.value / TRUE[name] - 1
        z = (estimate.value - TRUE[name]) / estimate.standard_error
        print(f"   {name:<9}{estimate.start:10.4g}{TRUE[name]:10.4g}{estimate.value:12.6g}"
              f"{error:10.2e}{z:8.2f}")  # fmt: skip
    nominal = RunSpec(params=ROBOT, voltage_limit=EXCITE_VOLTAGE_LIMIT, **REAL).resolve()
    began = time.perf_counter()
    design = excite(nominal.robot, nominal.settings, list(TRUE))
    print(f"3. excite ({design.candidates} candidates of 10 s, {design.dropped} dropped, "
          f"{time.perf_counter() - began:.1f} s): Fisher condition number "
          f"{design.information.condition:.3g} against the paper trajectory's "
          f"{design.reference.condition:.3g} "
          f"({design.reference.condition / design.information.condition:.2f}x lower)")  # fmt: skip
    names = list(TRUE)
    for label, info in (("excitation", design.information), ("paper", design.reference)):
        covariance = np.linalg.inv(info.fisher)
        errors = np.sqrt(np.diag(covariance))
        correlation = covariance / np.outer(errors, errors)
        i, j = np.unravel_index(np.argmax(np.abs(np.triu(correlation, 1))), correlation.shape)
        print(f"   {label:<10} log det (relative) {info.log_det:.4g}; most correlated: "
              f"{names[i]} and {names[j]} {correlation[i, j]:+.3f}")  # fmt: skip
    rows = sum(len(one) for one in logs)
    began = time.perf_counter()
    fit = identify(logs, start, list(TRUE), K_m=run.settings.motor.K_m)
    elapsed = time.perf_counter() - began
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB
    verdict = "met" if elapsed < SCALE_TARGET_S and peak_mb < SCALE_TARGET_MB else "NOT met"
    print(f"4. scale: {len(logs)} logs, {rows} rows: {elapsed:.1f} s, {fit.iterations} "
          f"iterations over every row; the process's peak resident memory {peak_mb:.0f} MB; "
          f"targets < {SCALE_TARGET_S:g} s, < {SCALE_TARGET_MB:g} MB: {verdict}")  # fmt: skip
    for name, estimate in fit.estimates.items():
        z = (estimate.value - TRUE[name]) / estimate.standard_error
        print(f"   {name:<9}{estimate.value:12.6g} +- {estimate.standard_error:.3g} ({z:+.2f} SE "
              "from the truth)")  # fmt: skip


if __name__ == "__main__":
    main()
