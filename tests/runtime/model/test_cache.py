"""The per-user build cache: concurrent builds, corrupt entries, no compiler."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from maryland import ModelBuildError
from maryland.runtime.model import compiled
from maryland.runtime.model.manifest import C_SOURCE, load_manifest

BUILD_AND_USE = """
import numpy as np
from maryland import Params
from maryland.runtime.model.compiled import load_model
model = load_model("compiled")
theta, _ = model.functions["ik"](np.array([0, 0, 0.35]), Params.preset("maryland").vector())
print(model.library, float(theta[0, 0]))
"""


def test_two_processes_building_at_once_both_succeed(tmp_path):
    env = {"MARYLAND_CACHE_DIR": str(tmp_path), "PATH": os.environ["PATH"]}
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", BUILD_AND_USE],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [process.communicate(timeout=300) for process in processes]
    for process, (stdout, stderr) in zip(processes, outputs, strict=True):
        assert process.returncode == 0, stderr
        assert float(stdout.split()[1]) == pytest.approx(0.6153617, abs=1e-6)  # 35.2576 deg
    assert outputs[0][0].split()[0] == outputs[1][0].split()[0]
    leftovers = [p.name for p in tmp_path.rglob(".build-*")]
    assert leftovers == []


def test_corrupt_cache_entry_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("MARYLAND_CACHE_DIR", str(tmp_path))
    manifest = load_manifest()
    library = compiled.build_library(manifest)
    good = library.read_bytes()
    library.write_bytes(good[: len(good) // 2])  # truncated: the stamp no longer matches
    assert not compiled.is_intact(library)
    assert compiled.build_library(manifest) == library and library.read_bytes() == good


def test_a_foreign_file_with_a_matching_stamp_is_rebuilt_on_load(tmp_path, monkeypatch):
    monkeypatch.setenv("MARYLAND_CACHE_DIR", str(tmp_path))
    manifest = load_manifest()
    library = compiled.build_library(manifest)
    library.write_bytes(b"not a shared library")
    compiled.atomic_write_bytes(
        library.with_name(library.name + ".sha256"),
        (compiled.hashlib.sha256(b"not a shared library").hexdigest() + "\n").encode(),
    )
    model = compiled.load_model.__wrapped__("compiled")
    assert model.backend == "compiled" and compiled.is_intact(library)


def test_without_a_compiler_the_vm_is_used_with_one_warning(monkeypatch):
    monkeypatch.setattr(compiled, "find_compiler", lambda: None)
    with pytest.warns(
        RuntimeWarning, match=r"no C compiler found .* CasADi's virtual machine .* slower"
    ):
        model = compiled.load_model.__wrapped__("auto")
    assert model.backend == "casadi-vm"
    with pytest.raises(ModelBuildError, match="cannot compile the generated model"):
        compiled.load_model.__wrapped__("compiled")


def test_a_failing_compiler_falls_back_with_its_message(tmp_path, monkeypatch):
    monkeypatch.setenv("MARYLAND_CACHE_DIR", str(tmp_path))
    fake = tmp_path / "cc"
    fake.write_text(
        "#!/bin/sh\n"
        '[ "$1" = --version ] && echo fake-cc 1.0 && exit 0\n'
        "echo 'fatal: broken' >&2; exit 3\n"
    )
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    with pytest.warns(RuntimeWarning, match=r"failed on .* \(exit 3\): fatal: broken"):
        model = compiled.load_model.__wrapped__("auto")
    assert model.backend == "casadi-vm"


def test_an_edited_generated_file_is_detected(tmp_path):
    shutil.copytree(load_manifest().directory, tmp_path / "generated")
    source = tmp_path / "generated" / C_SOURCE
    source.write_text(source.read_text() + "\n/* edited */\n")
    with pytest.raises(
        ModelBuildError, match=r"does not match MANIFEST.json \(edited or corrupt\)"
    ):
        load_manifest(tmp_path / "generated").artefact(C_SOURCE)


def test_a_first_use_compile_is_said_at_a_terminal(tmp_path):
    """The command line at a terminal says what a first use compiles (a silent minute
    looks like a hang: before, nothing); elsewhere nothing is printed (logging's INFO of
    "maryland", which the command attaches to stderr only at a terminal)."""
    script = (
        "import io, sys\n"
        "from maryland.runtime.cli.main import _announce_to\n"
        "from maryland.runtime.model.compiled import load_model\n"
        "said = io.StringIO()\n"
        "if sys.argv[1] == 'terminal':\n"
        "    _announce_to(said)\n"
        "load_model('compiled')\n"
        "print(repr(said.getvalue()))\n"
    )
    for where, expected in (("terminal", "note: compiling maryland_model.c into the build "
                             "cache (once per machine and version)\n"), ("pipe", "")):  # fmt: skip
        env = {"MARYLAND_CACHE_DIR": str(tmp_path / where), "PATH": os.environ["PATH"]}
        done = subprocess.run([sys.executable, "-c", script, where], env=env, text=True,
                              capture_output=True, timeout=300)  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip() == repr(expected) and "note:" not in done.stderr
