"""The benchmark scripts name modules that exist: a moved module breaks a test, not a rerun."""

from __future__ import annotations

import ast
import importlib.util
import itertools
from pathlib import Path

import pytest

SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "scripts").glob("*.py"))


def _named_modules(path: Path) -> set[str]:
    """The maryland modules a script imports or runs with ``python -m``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("maryland"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.startswith("maryland"))
        elif isinstance(node, ast.List):  # [sys.executable, "-m", "maryland....", ...]
            values = [e.value if isinstance(e, ast.Constant) else None for e in node.elts]
            names.update(v for flag, v in itertools.pairwise(values) if flag == "-m")
    return names


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_every_module_a_script_names_exists(script):
    missing = [n for n in sorted(_named_modules(script)) if importlib.util.find_spec(n) is None]
    assert not missing, f"{script.name} names missing modules: {missing}"


def test_the_check_sees_the_modules_scripts_run():
    runs = [n for s in SCRIPTS for n in _named_modules(s) if n.endswith(".cli")]
    assert "maryland.runtime.cli" in runs
