"""Test helpers shared across the test folders (found through pytest's ``pythonpath``).

A workspace box and seeded random states inside it, and the command line run
in a fresh interpreter. Fixtures are in ``conftest.py``; the independent NumPy
model the simulation is checked against is `helpers.independent_model`.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

#: A box inside the Maryland (with offsets) workspace, away from its boundary, m.
WORKSPACE_LOW = np.array([-0.08, -0.08, 0.18])
WORKSPACE_HIGH = np.array([0.08, 0.08, 0.42])


def random_states(seed: int, count: int) -> dict[str, np.ndarray]:
    """Seeded platform states inside `WORKSPACE_LOW`..`WORKSPACE_HIGH` (SI), each (count, 3)."""
    rng = np.random.default_rng(seed)
    return {
        "p": rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH, size=(count, 3)),
        "p_dot": rng.normal(0.0, 0.3, size=(count, 3)),
        "p_ddot": rng.normal(0.0, 2.0, size=(count, 3)),
        "tau": rng.normal(0.0, 1.0, size=(count, 3)),
        "f_ext": rng.normal(0.0, 2.0, size=(count, 3)),
    }


def run_cli(*args: str, cwd=None, env=None) -> subprocess.CompletedProcess:
    """``maryland ARGS`` in a fresh interpreter (run in ``cwd``, ``env`` added to the
    environment), output captured (5 min cap)."""
    return subprocess.run(
        [sys.executable, "-m", "maryland.runtime.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=None if env is None else {**os.environ, **env},
    )


def compile_shared(source: str, folder, flags: list[str], name: str = "lib"):
    """``source`` (C text) compiled with gcc and ``flags`` into ``folder``, loaded by ctypes."""
    import ctypes
    from pathlib import Path

    folder = Path(folder)
    c_file, library = folder / f"{name}.c", folder / f"{name}.so"
    c_file.write_text(source)
    subprocess.run(
        ["gcc", "-O2", "-fPIC", "-shared", *flags, "-o", str(library), str(c_file), "-lm"],
        check=True,
        capture_output=True,
        text=True,
    )
    return ctypes.CDLL(str(library))


def built_params():
    """The maryland preset as one would be built: each limb's lengths 0.1 to 1 mm off the
    drawing and its base angle 0.2 to 0.8 deg off (the calibration issue's sizes)."""
    import math

    from maryland import Params

    nominal = Params.preset("maryland")
    offsets = {  # m, limb by limb
        "a": (0.0004, -0.0007, 0.0002), "b": (-0.0003, 0.0009, 0.0005),
        "d": (0.0001, -0.0002, 0.0006), "e": (-0.0005, 0.0003, -0.0001),
        "r": (0.0008, -0.0004, 0.0003), "h": (-0.0002, 0.0006, -0.0009),
        "s": (0.0003, -0.0001, 0.0007), "f": (-0.0006, 0.0002, 0.0004),
    }  # fmt: skip
    lengths = {
        key: tuple(x + dx for x, dx in zip(getattr(nominal, key), delta, strict=True))
        for key, delta in offsets.items()
    }
    phi = tuple(x + math.radians(dx) for x, dx in zip(nominal.phi, (0.3, -0.6, 0.8), strict=True))
    return nominal.replace(**lengths, phi=phi, name="maryland-built")


def short_trajectory():
    """A 1 s case inside the workspace: hold at (0, 0, 0.3) m for 0.2 s, then a 0.8 s line."""
    from maryland.runtime.sim.setup.trajectory import Sequence, hold, line

    return Sequence([hold([0, 0, 0.3], 0.2), line([0, 0, 0.3], [0.03, 0.02, 0.26], 0.8)])


def cost_from_metrics(robot, settings, params=None, cost: str = "rms") -> float:
    """A run's cost (`run_gradient`'s) from the generated C's metrics, the reference computed
    for ``robot`` and the plant run with ``params`` (default the robot's): the RMS over the
    three limbs of their RMS joint errors, or the largest max error, rad."""
    from maryland.runtime.loop.metrics import RUN_COLUMNS
    from maryland.runtime.sim.execution.executor import execute
    from maryland.runtime.sim.execution.inputs import prepare_run, reference_inputs

    reference = reference_inputs(robot, settings)
    output = execute(prepare_run(reference, params or robot.params, settings), lanes=1)
    row = dict(zip(RUN_COLUMNS, output.metrics[0], strict=True))
    if cost == "max":
        return max(row[f"max_error_{i}"] for i in (1, 2, 3))
    return float(np.sqrt(np.mean([row[f"rms_error_{i}"] ** 2 for i in (1, 2, 3)])))
