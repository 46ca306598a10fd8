"""The runtime never imports SymPy: simulating must not pay its import time."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import sys, numpy as np
import maryland
robot = maryland.Robot.preset("maryland")
robot.forward_dynamics(np.array([0, 0, 0.3]), np.zeros(3), np.zeros(3))
robot.fk(robot.ik([0, 0, 0.3])[:, 0])
import maryland.runtime.cli.main
assert "sympy" not in sys.modules, sorted(m for m in sys.modules if m.startswith("sympy"))[:5]
print("ok")
"""


def test_runtime_and_cli_do_not_import_sympy():
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
