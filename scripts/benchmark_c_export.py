"""Time the C export's functions over the paper run's states: ns per call, median and worst.

Run: ``python scripts/benchmark_c_export.py`` (about 20 s). Exports the
``maryland`` preset (`maryland.runtime.interop.c_export`), compiles it with
``cc -std=c99 -O2`` and a POSIX timing harness, and times each function at
every 10th state of the paper run (discrete PID at 1 kHz): per state the mean
of `REPEATS` back-to-back calls; reported are the median over the states and
the worst state, beside the function's SX instruction count (the operation
count a firmware author budgets with). Wall-clock on a shared machine: the
worst case includes interrupts and is an upper bound, not a guarantee.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import (
    Controller,
    Robot,
    RunSettings,
    Sampling,
    paper_gains,
    paper_trajectory,
    simulate,
)
from maryland.runtime.interop.c_export import config_initializer, export_c
from maryland.runtime.model.compiled import load_vm_functions
from maryland.runtime.model.manifest import load_manifest
from maryland.runtime.sim.execution.inputs import constants_vector, reference_inputs

REPEATS = 50
EVERY = 10
VOLTAGE_LIMIT = 24.0  # V: the timed PID's saturation (the paper run's voltages stay inside)

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "maryland_export.h"

static double now_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e9 + ts.tv_nsec;
}

static int compare(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

int main(int argc, char **argv) {
  long n = atol(argv[2]);
  double *s = malloc(sizeof(double) * 15 * n), *times = malloc(sizeof(double) * n);
  FILE *in = fopen(argv[1], "rb");
  if (!in || fread(s, sizeof(double), 15 * n, in) != (size_t)(15 * n)) return 1;
  const maryland_params *P = &maryland_default_params;
  maryland_pid_config config = @CONFIG@;
  double out[9], lam[3], sink = 0.0;
  const char *names[] = {"ik", "fk", "jacobian", "inverse_dynamics", "forward_dynamics",
                         "pid_step"};
  for (int f = 0; f < 6; ++f) {
    for (long k = 0; k < n; ++k) {
      const double *p = s + 15 * k, *p_dot = p + 3, *tau = p + 6, *theta1 = p + 9,
                   *theta_ref = p + 12;
      maryland_pid_state state = {{0}, {0}, {0}};
      double start = now_ns();
      for (int r = 0; r < REPEATS; ++r) {
        switch (f) {
          case 0: maryland_ik(P, p, out); break;
          case 1: maryland_fk(P, theta1, out); break;
          case 2: maryland_jacobian(P, p, out); break;
          case 3: maryland_inverse_dynamics(P, p, p_dot, tau, NULL, out, lam); break;
          case 4: maryland_forward_dynamics(P, p, p_dot, tau, NULL, out, lam); break;
          default: maryland_pid_step(&config, &state, theta_ref, theta1, NULL, out); break;
        }
        sink += out[0];
      }
      times[k] = (now_ns() - start) / REPEATS;
    }
    qsort(times, n, sizeof(double), compare);
    printf("%s %.1f %.1f\n", names[f], times[n / 2], times[n - 1]);
  }
  return sink == 12345.678;  /* keeps the calls */
}
"""


def main() -> None:
    print(machine())
    robot = Robot.preset("maryland")
    controller = Controller(
        paper_gains(robot.params), sampling=Sampling(rate=1000.0), voltage_limit=VOLTAGE_LIMIT
    )
    settings = RunSettings(paper_trajectory(), controller)
    run = simulate(robot, settings)
    structure = reference_inputs(robot, settings).structure
    config = dict(zip(structure.constants.names, constants_vector(structure, settings),
                      strict=True))  # fmt: skip
    rows = slice(None, None, EVERY)
    theta_ref = robot.ik(run.p_ref[rows])[:, :, 0]
    states = np.hstack([run.p[rows], run.p_dot[rows], run.tau[rows], run.theta1[rows], theta_ref])
    counts = {
        name: load_vm_functions(load_manifest())[name].n_instructions()
        for name in ("ik", "fk", "jacobian", "inverse_dynamics", "forward_dynamics")
    }
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        for name, data in export_c(robot.params).items():
            (folder / name).write_bytes(data)
        (folder / "timing.c").write_text(
            HARNESS.replace("REPEATS", str(REPEATS)).replace("@CONFIG@", config_initializer(config))
        )
        (folder / "states.bin").write_bytes(np.ascontiguousarray(states).tobytes())
        subprocess.run(
            ["cc", "-std=c99", "-O2", "timing.c", "maryland_export.c", "-lm", "-o", "timing"],
            cwd=folder, check=True,
        )  # fmt: skip
        output = subprocess.run(
            ["./timing", "states.bin", str(len(states))], cwd=folder, check=True,
            capture_output=True, text=True,
        ).stdout  # fmt: skip
    print(
        f"the C export (cc -std=c99 -O2), {len(states)} states of the paper run (every "
        f"{EVERY}th step), mean of {REPEATS} calls each:"
    )
    print(f"{'function':<18} {'SX instructions':>15} {'median ns':>10} {'worst ns':>9}")
    for line in output.splitlines():
        name, median, worst = line.split()
        count = counts.get(name, "-")
        print(f"{name:<18} {count:>15} {float(median):10.0f} {float(worst):9.0f}")


if __name__ == "__main__":
    main()
