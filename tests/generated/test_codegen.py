"""The committed generated code is current, reproducible and self-describing."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys

import casadi as ca
import pytest
import sympy as sp

from helpers import run_cli
from maryland.derive import codegen
from maryland.derive.to_casadi import SympyToCasadi
from maryland.runtime.model.manifest import C_SOURCE, MANIFEST, load_manifest

COMMITTED = codegen.default_output_dir()


def test_committed_generated_code_is_current():
    assert codegen.check() == []


@pytest.mark.parametrize("seed", ["0", "4242"])
def test_output_is_identical_across_hash_seeds(seed):
    """Each seed regenerates in a fresh interpreter; bytes must equal the committed files."""
    script = (
        "import hashlib, json; from maryland.derive import codegen; "
        "print(json.dumps({k: hashlib.sha256(v).hexdigest() for k, v in codegen.render().items()}))"
    )
    env = {**os.environ, "PYTHONHASHSEED": seed}
    result = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    fresh = json.loads(result.stdout)
    committed = {
        name: hashlib.sha256((COMMITTED / name).read_bytes()).hexdigest() for name in fresh
    }
    assert fresh == committed


def test_check_reports_edits_extra_and_missing_files(tmp_path):
    codegen.generate(tmp_path)
    source = tmp_path / C_SOURCE
    source.write_text(source.read_text().replace("casadi_real a000", "casadi_real edited", 1))
    (tmp_path / "stray.c").write_text("/* not ours */\n")
    (tmp_path / MANIFEST).unlink()
    problems = codegen.check(tmp_path)
    text = "\n".join(problems)
    assert f"{C_SOURCE} differs" in text and "-  casadi_real edited" in text
    assert "not generated, but present" in text and "stray.c" in text
    assert f"missing from {tmp_path}: {MANIFEST}" in text
    assert problems[-1] == "generated code is stale: run `maryland generate` and commit the result"


def test_cli_check_exits_non_zero_with_the_fix(tmp_path):
    codegen.generate(tmp_path)
    (tmp_path / C_SOURCE).write_text("/* stale */\n")
    result = run_cli("generate", "--check", "--out", str(tmp_path))
    assert result.returncode == 1
    assert "run `maryland generate`" in result.stderr


def test_preamble_and_manifest_describe_the_files():
    manifest = json.loads((COMMITTED / MANIFEST).read_text())
    head = (COMMITTED / C_SOURCE).read_text()[:2000]
    assert "Regenerate with: maryland generate" in head and "DO NOT EDIT" in head
    assert f"Input hash: sha256:{manifest['input_hash']}" in head
    assert manifest["input_hash"] == codegen.input_hash()
    assert manifest["versions"] == {"sympy": sp.__version__, "casadi": ca.__version__}
    for name, digest in manifest["files"].items():
        assert hashlib.sha256((COMMITTED / name).read_bytes()).hexdigest() == digest
    for name in ("ik", "fk", "jacobian", "constraint", "inverse_dynamics", "forward_dynamics",
                 "forward_dynamics_constrained", "energy"):  # fmt: skip
        assert manifest["functions"][name]["instructions"] > 0
        assert f"{name}_map" in manifest["functions"]
        assert re.search(rf"\* +{name} +\d+ instructions", head)
    assert manifest["functions"]["forward_dynamics"]["inputs"][0] == {"name": "p", "shape": [3, 1]}
    assert load_manifest().digest == hashlib.sha256((COMMITTED / MANIFEST).read_bytes()).hexdigest()


def test_no_absolute_paths_or_timestamps_in_generated_files():
    for path in COMMITTED.iterdir():
        if path.suffix in (".c", ".json"):
            text = path.read_text()
            assert str(COMMITTED.parent) not in text and os.path.expanduser("~") not in text
            assert not re.search(r"20\d\d-\d\d-\d\d", text)


def test_translation_refuses_undeclared_symbols():
    x, stray = sp.symbols("x stray")
    translate = SympyToCasadi({x: ca.SX.sym("x")})
    with pytest.raises(ValueError, match="symbol stray is not among the declared inputs"):
        translate(x + stray)


def test_the_input_hash_reads_code_not_docstrings_comments_or_layout():
    """A docstring's or comment's edit, or a reformatting, keeps the hash (the generated
    bytes cannot depend on them); a change of code, a string's included, moves it."""
    source = (codegen._PACKAGE_ROOT / "runtime/loop/graph.py").read_bytes()
    text = source.decode()
    docstring_end = text.index('"""', 3) + 3
    edited = '"""Another first line."""' + text[docstring_end:]
    edited = edited.replace("\n\n\n", "\n\n").replace("import math\n", "import math  # why\n")
    assert codegen.code_only(edited.encode()) == codegen.code_only(source)
    f_string = 'def f(a):\n    """Doc."""\n    return f"{a!r} b"\n'
    assert codegen.code_only(f_string.encode()) == b'def f ( a ) : \n > \n return f"{a!r} b" \n <'
    code, string = '(("integral", 3),', '("integral", 3)'
    assert code in text
    for changed in (text.replace(code, '(("integral", 4),'), text.replace(string, '("z", 3)')):
        assert codegen.code_only(changed.encode()) != codegen.code_only(source)
