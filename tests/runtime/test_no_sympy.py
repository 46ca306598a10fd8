"""The runtime never imports SymPy, and the command's start imports no heavy library it
may not need: every ``maryland`` command would pay their import time."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import sys, numpy as np
import maryland.runtime.cli.main
heavy = ("sympy", "scipy.linalg", "scipy.integrate", "control", "matplotlib", "distributed",
         "pyarrow.compute", "pyarrow.dataset")
loaded = [name for name in heavy if name in sys.modules]
assert not loaded, f"imported at start: {loaded}"
import maryland
robot = maryland.Robot.preset("maryland")
robot.forward_dynamics(np.array([0, 0, 0.3]), np.zeros(3), np.zeros(3))
robot.fk(robot.ik([0, 0, 0.3])[:, 0])
assert "sympy" not in sys.modules, sorted(m for m in sys.modules if m.startswith("sympy"))[:5]
print("ok")
"""


def test_runtime_and_cli_do_not_import_sympy_nor_heavy_libraries_at_start():
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
