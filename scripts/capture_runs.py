"""Capture the numbers of the paper run in every mode, motor and engine, a batch, a sweep's
group and the environments, to compare two checkouts bit for bit.

Run: ``python scripts/capture_runs.py --out before.npz`` in one checkout (its venv),
``python scripts/capture_runs.py --out after.npz`` in another, then
``python scripts/capture_runs.py --compare before.npz after.npz``: every array is
compared bit for bit (NaN equal to NaN), and each that differs is printed with its
largest difference. A refactoring that must not move a number passes with
"all N arrays equal". About a minute; both captures on the same machine (the lanes and
the compiler's contractions are the machine's).

What it captures (only public entry points, so that it runs on older checkouts too):

- `simulate` of the paper run (18.28 s, 1 ms) continuous and discrete at 1 kHz, with the
  ideal motor and an armature, each on the generated whole-run C, CasADi's C and CasADi's
  VM (the VM and CasADi's C on 2 s of it); the real robot's run (friction, encoders,
  noise, delay, a derivative filter, a torque limit) and its armature twin with a current
  limit; gravity and computed-torque feedforward; the coupled LQR; a voltage limit;
- `simulate_batch` over five payload masses (a run kept whole);
- a sweep's group (`evaluate_group`) over K_m and the voltage limit, discrete;
- 200 steps of a vector environment of five (real-robot sensing, a fixed PD driving it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

#: The traces of a run that are compared.
TRACES = ("t", "p", "p_dot", "p_ref", "theta_ref", "theta1", "error", "voltage", "tau",
          "lam", "residual", "position_error")  # fmt: skip
#: The real robot of the README's example (friction in the parameter file).
FRICTION_PARAMS = Path(__file__).resolve().parent / "maryland-friction.toml"
REAL = {
    "params": FRICTION_PARAMS, "mode": "discrete", "rate": 1000.0, "gains": (10.0, 16.78, 3.0),
    "derivative_filter": 0.002, "encoder_counts": 16384, "noise_std": 5e-5,
    "delay_samples": 1, "seed": 7,
}  # fmt: skip
ARMATURE = (1.0, 1e-3, 0.99, 0.05)
#: Each case: its name, the RunSpec keywords, the engines that run it.
ALL_ENGINES = ("generated", "casadi", "casadi-vm")
CASES = (
    ("continuous", {}, ALL_ENGINES),
    ("discrete", {"mode": "discrete", "rate": 1000.0}, ALL_ENGINES),
    ("continuous_armature", {"armature": ARMATURE}, ALL_ENGINES),
    ("discrete_armature", {"mode": "discrete", "rate": 1000.0, "armature": ARMATURE},
     ALL_ENGINES),
    ("voltage_limit", {"voltage_limit": 1.0}, ("generated", "casadi")),
    ("discrete_500Hz_filter", {"mode": "discrete", "rate": 500.0, "derivative_filter": 0.004,
                               "voltage_limit": 24.0}, ("generated", "casadi")),
    ("gravity", {"feedforward": "gravity"}, ("generated", "casadi")),
    ("computed_torque", {"feedforward": "computed-torque", "mode": "discrete",
                         "rate": 1000.0}, ("generated", "casadi")),
    ("coupled", {"controller": "lqr-coupled"}, ("generated", "casadi")),
    ("real_robot", {**REAL, "torque_limit": 5.0}, ALL_ENGINES),
    ("real_robot_armature", {**REAL, "armature": ARMATURE, "current_limit": 20.0},
     ("generated", "casadi")),
    ("offset_scaled", {"initial_offset": (0.002, -0.001, 0.0), "trajectory_scale": 0.8},
     ("generated",)),
)  # fmt: skip
#: Engines slower than the generated C run this much of the paper run, s.
SHORT = 2.0


def capture() -> dict[str, np.ndarray]:
    """Every array of the cases, by ``case/engine/trace`` name."""
    from maryland import RunSpec, Variant, simulate, simulate_batch

    arrays: dict[str, np.ndarray] = {}

    def keep(prefix: str, result) -> None:
        for trace in TRACES:
            arrays[f"{prefix}/{trace}"] = np.asarray(getattr(result, trace))
        columns = result.metrics.columns()
        arrays[f"{prefix}/metrics"] = np.array(list(columns.values()))

    for name, options, engines in CASES:
        for engine in engines:
            duration = None if engine == "generated" else SHORT
            run = RunSpec(**options, duration=duration).resolve()
            keep(f"{name}/{engine}", simulate(run.robot, run.settings, engine=engine))
            print(f"  {name} on {engine}", file=sys.stderr)

    for name, options in (("batch", {}), ("batch_real", REAL)):
        run = RunSpec(**options, duration=4.0).resolve()
        masses = (0.3, 0.36, 0.413, 0.47, 0.52)
        variants = [Variant(run.robot.params.replace(m_p=m), seed=k)
                    for k, m in enumerate(masses)]  # fmt: skip
        outcomes = simulate_batch(variants, run.settings, keep=[2])
        rows = [list(o.metrics.columns().values()) for o in outcomes]
        arrays[f"{name}/metrics"] = np.array(rows)
        keep(f"{name}/kept", outcomes[2].result)
        print(f"  {name}", file=sys.stderr)

    arrays.update(_sweep_group())
    arrays.update(_environments())
    return arrays


def _sweep_group() -> dict[str, np.ndarray]:
    """A sweep's group of 12 variants (K_m, voltage_limit; discrete, the gains designed per
    variant), its metric columns."""
    import pyarrow as pa

    from maryland.runtime.studies.sweep import SweepSpec, evaluate_group

    data = {
        "base": {"mode": "discrete", "rate": 1000.0, "duration": 3.0},
        "design": {"kind": "lhs", "samples": 12, "seed": 3},
        "factor": [
            {"name": "K_m", "distribution": "uniform", "low": 0.8, "high": 1.2},
            {"name": "voltage_limit", "distribution": "uniform", "low": 1.0, "high": 3.0},
        ],
    }
    spec = SweepSpec.from_mapping(data, Path("."))
    table = evaluate_group(spec, np.arange(12))
    numeric = [pa.types.is_integer, pa.types.is_floating]
    names = [n for n in table.column_names
             if any(kind(table.schema.field(n).type) for kind in numeric)]  # fmt: skip
    print("  sweep group", file=sys.stderr)
    return {f"sweep/{n}": table.column(n).to_numpy(zero_copy_only=False) for n in names}


def _environments() -> dict[str, np.ndarray]:
    """200 steps of five environments with the real robot's sensing, a PD on the
    observation choosing the actions: observations and rewards."""
    from maryland import ParameterError
    from maryland.runtime.envs.vector import MarylandVectorEnv

    sensing = {"encoder_counts": 16384, "noise_std": 1e-4}
    try:
        env = MarylandVectorEnv(5, **sensing, delay_samples=1)
    except ParameterError:  # a checkout from before the option took the run's name
        env = MarylandVectorEnv(5, **sensing, delay_steps=1)
    observation, _ = env.reset(seed=11)
    observations, rewards = [observation], []
    for _ in range(200):
        theta, theta_dot = observation[:, :3], observation[:, 3:6]
        reference, reference_dot = observation[:, 6:9], observation[:, 9:12]
        voltage = 16.78 * (reference - theta) + 3.0 * (reference_dot - theta_dot)
        observation, reward, _, _, _ = env.step(voltage / 24.0)
        observations.append(observation)
        rewards.append(reward)
    print("  environments", file=sys.stderr)
    return {"envs/observation": np.array(observations), "envs/reward": np.array(rewards)}


def compare(before: Path, after: Path) -> int:
    """Print what differs between two captures; 0 when every array is equal bit for bit."""
    a, b = np.load(before), np.load(after)
    missing = sorted(set(a.files) ^ set(b.files))
    differ = []
    for key in sorted(set(a.files) & set(b.files)):
        x, y = a[key], b[key]
        same = x.shape == y.shape and np.array_equal(x, y, equal_nan=True)
        if not same:
            gap = np.nanmax(np.abs(x - y)) if x.shape == y.shape else float("nan")
            differ.append(f"{key}: shapes {x.shape} {y.shape}, largest difference {gap:.3g}")
    for line in differ:
        print(f"differs: {line}")
    for key in missing:
        print(f"in one capture only: {key}")
    if differ or missing:
        print(f"{len(differ)} arrays differ, {len(missing)} missing")
        return 1
    print(f"all {len(a.files)} arrays equal, bit for bit")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write this checkout's capture (.npz)")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args()
    if args.compare:
        return compare(*args.compare)
    if args.out is None:
        parser.error("give --out FILE.npz or --compare BEFORE AFTER")
    arrays = capture()
    np.savez(args.out, **arrays)
    print(f"{len(arrays)} arrays -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
