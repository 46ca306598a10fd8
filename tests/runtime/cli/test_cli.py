"""The command line: outputs, and one-line errors with a non-zero exit."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from helpers import run_cli as run
from maryland import load_sweep
from maryland.runtime.cli.status import INTERRUPTED, TERMINATED


def test_ik_prints_the_check_values():
    result = run("ik", "0", "0", "0.35")
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("35.257630      90.232777      90.000000") == 3


def test_fk_inverts_ik_in_degrees():
    result = run("fk", "35.2576300", "35.2576300", "35.2576300")
    assert result.returncode == 0, result.stderr
    z = float(result.stdout.split("p = (")[1].split(",")[2].split(")")[0])
    assert z == pytest.approx(0.35, abs=1e-7)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("ik", "0", "0", "0.6"), "p = (0, 0, 0.6) m is unreachable: limb 1 is too far"),
        (("ik", "0", "0", "0.3", "--preset", "falcon"), "unreachable"),
        (
            ("fk", "0.8", "-1.4", "-2.75", "--unit", "rad", "--preset", "falcon"),
            "no platform position",
        ),
        (
            ("ik", "0", "0", "0.3", "--params", "/nonexistent.toml"),
            "cannot read parameter file /nonexistent.toml",
        ),
    ],
)
def test_errors_are_one_line_without_traceback(args, message):
    result = run(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_bad_parameter_file_names_key_and_unit(tmp_path):
    from maryland import Params

    text = Params.preset("maryland").to_toml().replace("a = 0.2032", "a = -1.0")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = run("ik", "0", "0", "0.3", "--params", str(path))
    assert result.returncode == 2
    assert "geometry.a = -1.0 m must be positive" in result.stderr


def test_info_and_demo():
    info = run("info")
    assert info.returncode == 0, info.stderr
    assert (
        "forward_dynamics" in info.stdout
        and "input hash" in info.stdout
        and "cache:" in info.stdout
    )
    demo = run("demo")
    assert demo.returncode == 0, demo.stderr
    assert "35.2576" in demo.stdout and "holding torque" in demo.stdout
    falcon = run("demo", "--preset", "falcon", "--z", "0.12")
    assert falcon.returncode == 0 and "no masses" in falcon.stdout


def test_sweep_writes_its_table_and_summary(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        '[base]\nduration = 0.3\n[design]\nkind = "grid"\n'
        '[[factor]]\nname = "K_p"\nvalues = [10.0, 30.0]\n'
    )
    out = tmp_path / "out"
    result = run("sweep", str(sweep), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "2 variants (0 failed)" in result.stdout
    assert (out / "sweep_summary.png").read_bytes().startswith(b"\x89PNG")
    bare = run("sweep", str(sweep), "--out", str(tmp_path / "bare"), "--no-plots", "--dt", "auto")
    assert bare.returncode == 0 and not (tmp_path / "bare" / "sweep_summary.png").exists()
    assert "maryland sweep: dt auto:" in bare.stderr


@pytest.mark.parametrize(
    ("stop", "status"), [(signal.SIGINT, INTERRUPTED), (signal.SIGTERM, TERMINATED)]
)
def test_a_sweep_stopped_by_a_signal_keeps_its_rows_and_resumes(tmp_path, stop, status):
    """Ctrl-C, or SIGTERM (what timeout, schedulers and containers send): the finished
    groups are written, the message says how to resume, and the same command does."""
    total = 3000
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'[base]\n[design]\nkind = "random"\nsamples = {total}\nseed = 2\n'
        '[[factor]]\nname = "K_p"\ndistribution = "uniform"\nlow = 10.0\nhigh = 30.0\n'
    )
    out = tmp_path / "out"
    command = [sys.executable, "-m", "maryland.runtime.cli", "sweep", str(sweep)]
    command += ["--out", str(out), "--no-plots", "--group-size", "16"]
    seen = bytearray()  # the progress line in a log: "N of 3,000 variants" once a group is in
    # A shell's background job inherits SIGINT ignored, and so would the sweep: restore
    # the default, so that the interpreter installs its Ctrl-C handler as in a terminal.
    # Every wait is bounded: a sweep that does not stop fails here with the stacks of its
    # threads (the interpreter's fault handler, on SIGABRT), never hangs the suite.
    child = subprocess.Popen(
        command,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},
    )

    def read_stderr() -> None:
        while chunk := child.stderr.read1(256):
            seen.extend(chunk)

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 120
        while not re.search(rb"[1-9][\d,]* of 3,000 variants", bytes(seen)):
            assert child.poll() is None, seen.decode()
            assert time.monotonic() < end, f"no group finished in 120 s: {seen.decode()}"
            time.sleep(0.02)
        child.send_signal(stop)
        try:
            returned = child.wait(timeout=60)
        except subprocess.TimeoutExpired:
            child.send_signal(signal.SIGABRT)  # the fault handler prints every thread's stack
            child.wait(timeout=30)
            reader.join(timeout=10)
            pytest.fail(f"the sweep did not stop within 60 s of signal {stop}:\n{seen.decode()}")
        reader.join(timeout=30)
        assert returned == status, seen.decode()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stderr.close()
    assert b"the same command resumes" in seen, seen.decode()
    kept = load_sweep(out).num_rows
    assert 0 < kept < total  # stopped part way, what finished was written

    resumed = run(*command[3:])
    assert resumed.returncode == 0, resumed.stderr
    assert f"{total} variants (0 failed)" in resumed.stdout
    variants = load_sweep(out)["variant"].to_numpy()
    assert np.array_equal(np.sort(variants), np.arange(total))
