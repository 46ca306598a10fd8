"""Writing files: an OS error names the file the user asked for, never a temporary one."""

from __future__ import annotations

import errno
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
