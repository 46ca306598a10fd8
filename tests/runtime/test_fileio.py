"""Writing files: an OS error names the file the user asked for, never a temporary one."""

from __future__ import annotations

import errno
import json
import math
import os

import pytest

from maryland.runtime import fileio
from maryland.runtime.errors import MarylandError, OutputError


def test_a_failed_rename_names_the_final_file_not_the_temporary_one(tmp_path, monkeypatch):
    target = tmp_path / "results.csv"
    target.write_text("previous\n")

    def read_only(source, destination):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(source))

    monkeypatch.setattr(fileio.os, "replace", read_only)
    with pytest.raises(OutputError) as failed:
        fileio.atomic_write_bytes(target, b"new\n")
    assert str(failed.value) == f"cannot write {target}: Read-only file system"
    assert isinstance(failed.value, MarylandError) and isinstance(failed.value, OSError)
    assert target.read_text() == "previous\n"  # left as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]  # no temporary left


def test_an_out_under_a_file_is_found_before_anything_is_created(tmp_path):
    (tmp_path / "a_file").write_text("mine\n")
    with pytest.raises(OutputError, match=r"a_file is a file, not a folder"):
        fileio.writable_folder(tmp_path / "a_file" / "deeper" / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def _strict(text: str):
    """Parse as a strict reader would (jq, JavaScript): no NaN, Infinity or -Infinity."""

    def refuse(constant: str):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_json_files_are_strict_json_with_infinity_as_a_string():
    value = {"limit": math.inf, "low": -math.inf, "unknown": math.nan, "rows": [1.5, (math.inf,)]}
    parsed = _strict(fileio.json_bytes(value).decode())
    assert parsed == {"limit": "inf", "low": "-inf", "unknown": None, "rows": [1.5, ["inf"]]}


def test_a_runs_metrics_and_manifest_are_strict_json(tmp_path):
    """The paper run has no voltage limit: its metrics.json says "inf", not Infinity."""
    from helpers import run_cli

    result = run_cli("simulate", "--duration", "0.5", "--no-plots", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    metrics = _strict((tmp_path / "metrics.json").read_text())
    assert metrics["settings"]["voltage_limit_V"] == "inf"
    _strict((tmp_path / "run.json").read_text())
