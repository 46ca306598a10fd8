"""The README's worked example, "A real robot": the paper run on a robot with friction,
14-bit encoders, a 1 kHz controller and one sample of delay.

Run: ``python scripts/real_robot.py`` (half a minute; ``--plot FILE`` also draws the
README's figure, default none). Four runs of the paper trajectory, each as
``maryland simulate`` makes it (`RunSpec`), the robot of ``maryland-friction.toml``
beside this script for the real ones:

1. the paper's: the ideal robot, the continuous PID with the paper's LQR gains;
2. the same gains in the real controller: discrete at 1 kHz reading 14-bit encoders
   (16,384 counts a revolution), its voltage one sample late, on the robot with friction;
3. the same with K_d = 3 V s/rad instead of 10.03 and the derivative filtered (2 ms);
4. case 3 on the ideal robot and sensors (what the lower K_d alone costs).

It prints each run's platform error (RMS and max |p_ref - p|, mm), worst RMS joint
error, max |V| and voltage chatter (the RMS of the voltage's change per controller
sample), or why it diverged, and the command line of each.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmark import machine

from maryland import DivergenceError, RunSpec, simulate
from maryland.runtime.cli.options import option_words

ROBOT = Path(__file__).resolve().parent / "maryland-friction.toml"
#: The real controller: 1 kHz, 14-bit encoders, one sample of delay.
REAL = {"mode": "discrete", "rate": 1000.0, "encoder_counts": 2**14, "delay_samples": 1}
SOFTER = {"gains": (10.0, 16.78, 3.0), "derivative_filter": 0.002}
CASES = {
    "1 paper (ideal)": {},
    "2 real, paper gains": {"params": ROBOT, **REAL},
    "3 real, K_d = 3": {"params": ROBOT, **REAL, **SOFTER},
    "4 ideal, K_d = 3": {"mode": "discrete", "rate": 1000.0, **SOFTER},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plot", type=Path, help="write the README's figure here (PNG)")
    args = parser.parse_args()
    print(machine())
    results = {}
    print(f"{'case':22s} {'RMS |e_p| mm':>12s} {'max mm':>8s} {'joint rad':>10s} "
          f"{'max |V|':>8s} {'chatter V':>10s}")  # fmt: skip
    for name, values in CASES.items():
        run = RunSpec(**values).resolve()
        try:
            result = simulate(run.robot, run.settings)
        except DivergenceError as failed:
            print(f"{name:22s} {failed}")
            continue
        results[name] = result
        m = result.metrics
        print(
            f"{name:22s} {m.rms_position_distance_m * 1e3:12.2f} "
            f"{m.max_position_distance_m * 1e3:8.2f} {max(m.rms_error_rad):10.5f} "
            f"{m.max_abs_voltage_V:8.3f} {max(m.rms_voltage_change_V):10.4f}"
        )
    for name, values in CASES.items():
        shown = {k: (str(v.relative_to(Path.cwd())) if isinstance(v, Path) and v.is_relative_to(
            Path.cwd()) else v) for k, v in values.items()}  # fmt: skip
        print(f"  {name}: maryland simulate {' '.join(option_words(shown))}".rstrip())
    if args.plot:
        args.plot.write_bytes(figure(results))
        print(f"wrote {args.plot}")


def figure(results) -> bytes:
    """|p_ref - p| (mm) and motor 1's voltage (V) over the run, for each finished case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from maryland.runtime.outputs.plots import png_bytes

    figure, (error, voltage) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for name, result in results.items():
        distance = (result.position_error**2).sum(axis=1) ** 0.5 * 1e3
        error.plot(result.t, distance, linewidth=0.8, label=name)
        voltage.plot(result.t, result.voltage[:, 0], linewidth=0.6, label=name)
    error.set(ylabel="|p_ref - p| [mm]", title="The paper run on a real robot")
    voltage.set(xlabel="t [s]", ylabel="motor 1 voltage [V]")
    error.legend(fontsize=8)
    return png_bytes(figure)


if __name__ == "__main__":
    main()
