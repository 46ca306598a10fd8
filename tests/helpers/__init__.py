"""Test helpers shared across the test folders (found through pytest's ``pythonpath``).

A workspace box and seeded random states inside it, and the command line run
in a fresh interpreter. Fixtures are in ``conftest.py``; the independent NumPy
model the simulation is checked against is `helpers.independent_model`.
"""

from __future__ import annotations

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


def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    """``maryland ARGS`` in a fresh interpreter (run in ``cwd``), output captured (5 min cap)."""
    return subprocess.run(
        [sys.executable, "-m", "maryland.runtime.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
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
