"""Mistakes a new user makes on the command line: each is one line that says what to do.

Every case checks the exit status, that stderr is one line without a traceback,
and that nothing was written where the run would have written.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from helpers import run_cli as run
from maryland.runtime.cli.status import BROKEN_PIPE, USER_ERROR, WORK_FAILED
from maryland.runtime.version import PACKAGE_VERSION

SWEEP = (
    '[base]\n[design]\nkind = "random"\nsamples = 4\nseed = 2\n'
    '[[factor]]\nname = "K_p"\ndistribution = "uniform"\nlow = 10.0\nhigh = 30.0\n'
)


def _one_line_error(result: subprocess.CompletedProcess, message: str) -> None:
    assert result.returncode == USER_ERROR, result.stderr
    assert message in result.stderr, result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ("--rate", "250"),
            "rate = 250 Hz is for mode = discrete (the continuous PID has no rate)",
        ),
        (
            ("--derivative-filter", "0.01"),
            "derivative_filter = 0.01 s is for mode = discrete (the continuous PID "
            "differentiates exactly)",
        ),
        (("--gains", "1", "2", "3", "--Q", "1", "1", "1"), "give one or the other"),
        (("--gains", "1", "2", "3", "--R", "0.1"), "give one or the other"),
        (("--gains", "1", "2", "3", "--c-d", "0.1"), "give one or the other"),
        (("--mode", "discrete"), "a discrete controller needs its rate in Hz"),
        (("--design-pose", "0", "0", "0.3"), "design_pose is where controller = lqr-coupled"),
        (("--controller", "lqr-coupled", "--gains", "1", "2", "3"), "give one or the other"),
        (("--dt", "0.001", "--mode", "discrete", "--rate", "300"), "e.g. rate = "),
        (
            ("--seed", "3"),
            "--seed 3 picks the measurement noise's draws, but the run has no "
            "noise: give --noise-std (with --mode discrete), or leave --seed out",
        ),
    ],
)
def test_an_option_that_would_do_nothing_is_an_error(tmp_path, args, message):
    result = run("simulate", "--out", str(tmp_path / "out"), *args)
    _one_line_error(result, message)
    assert not (tmp_path / "out").exists()


def test_the_suggested_rate_is_accepted_and_the_rate_used_printed(tmp_path):
    refused = run("simulate", "--mode", "discrete", "--rate", "300", "--out", str(tmp_path))
    suggested = refused.stderr.split("e.g. rate = ")[1].split(" Hz")[0]
    assert suggested == "333.333333333"
    for rate in (suggested, "333.333"):  # within 1e-9 of 3 steps, and its 6-digit rounding
        result = run(
            "simulate", "--mode", "discrete", "--rate", rate, "--duration", "0.2",
            "--no-plots", "--out", str(tmp_path / rate),
        )  # fmt: skip
        if rate == "333.333":  # 1e-6 off a whole number of steps: still refused
            _one_line_error(result, "must be a whole number of steps")
        else:
            assert result.returncode == 0, result.stderr
            assert "discrete PID at 333.333333333 Hz (every 3 steps)" in result.stdout


@pytest.mark.parametrize("command", ["simulate", "tune", "workspace", "sweep"])
def test_an_unwritable_out_is_refused_before_the_work(tmp_path, command):
    (tmp_path / "a_file").write_text("mine\n")
    args = [command, "--out", str(tmp_path / "a_file" / "out")]
    if command == "sweep":
        (tmp_path / "s.toml").write_text(SWEEP)
        args.insert(1, str(tmp_path / "s.toml"))
    result = run(*args)
    _one_line_error(result, f"--out {tmp_path / 'a_file' / 'out'}: {tmp_path / 'a_file'} is a file")
    assert result.stdout == ""  # tune: refused before its search, not after
    assert (tmp_path / "a_file").read_text() == "mine\n"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--min-disk-margin", "3"), "min_disk_margin (--min-disk-margin) = 3.0: it must be "
         "above 0 and below 2"),
        (("--min-delay-margin", "0"), "min_delay_margin_s (--min-delay-margin) = 0.0 s"),
        (("--max-chatter", "-0.1"), "max_chatter_V (--max-chatter) = -0.1 V: it must be > 0"),
        (("--points", "0"), "points (--points) = 0: the poses along the trajectory, >= 1"),
        (("--method", "gradient", "--candidates", "8"), "--candidates 8 is for --method lhs; "
         "--method gradient does not read it: leave it out, or give --method lhs"),
        (("--max-runs", "5"), "--max-runs 5 is for --method gradient; --method lhs does not "
         "read it"),
    ],
)  # fmt: skip
def test_a_bad_tuning_limit_is_refused_before_the_search(tmp_path, args, message):
    result = run("tune", *args, "--out", str(tmp_path / "out"))
    _one_line_error(result, message)
    assert result.stdout == "" and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("command", "example"),
    [(["export-mjcf"], "maryland.xml"), (["export-fmu"], "robot.fmu"),
     (["excite", "--names", "m_p"], "excitation.toml")],
)  # fmt: skip
def test_a_one_file_out_names_the_file_to_give_or_the_file_in_the_way(tmp_path, command, example):
    """Every command that writes one file: a folder given is refused naming a file in it,
    a file above it is named (before: export-mjcf said only "cannot write ...: File
    exists"), before any work."""
    result = run(*command, "--out", str(tmp_path))
    _one_line_error(result, f"--out {tmp_path} is a folder: give the file's name (--out "
                    f"{tmp_path / example})")  # fmt: skip
    (tmp_path / "a_file").write_text("mine\n")
    result = run(*command, "--out", str(tmp_path / "a_file" / example))
    _one_line_error(result, f"the folder {tmp_path / 'a_file'} is a file, not a folder")
    assert result.stdout == "" and (tmp_path / "a_file").read_text() == "mine\n"


def test_an_out_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "a_file").write_text("mine\n")
    result = run("simulate", "--out", str(tmp_path / "a_file"))
    _one_line_error(result, "is a file, not a folder: choose a folder")
    assert (tmp_path / "a_file").read_text() == "mine\n"


@pytest.mark.parametrize("size", ["0", "-3"])
def test_a_bad_group_size_is_refused_without_stray_files(tmp_path, size):
    (tmp_path / "s.toml").write_text(SWEEP)
    result = run(
        "sweep", str(tmp_path / "s.toml"), "--group-size", size, "--out", "sw", cwd=tmp_path
    )
    _one_line_error(result, f"group_size = {size} must be a positive whole number")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_a_parameter_file_in_millimetres_is_refused(tmp_path):
    from maryland import Params

    text = Params.preset("maryland").to_toml().replace("a = 0.2032", "a = 203.2")
    (tmp_path / "mm.toml").write_text(text)
    result = run("ik", "0", "0", "0.35", "--params", str(tmp_path / "mm.toml"))
    _one_line_error(result, "geometry.a = 203.2 m is implausible")
    assert "lengths are in metres (203.2 mm would be 0.2032 m)" in result.stderr


def test_output_into_a_closed_pipe_stops_quietly():
    child = subprocess.Popen(
        [sys.executable, "-m", "maryland.runtime.cli", "info"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    child.stdout.close()  # `maryland info | head -0`: the reader is gone before the first line
    assert child.wait(timeout=120) == BROKEN_PIPE
    assert child.stderr.read() == b""
    child.stderr.close()


def test_version():
    result = run("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"maryland {PACKAGE_VERSION}"


def test_an_mjcf_timestep_above_the_stable_one_warns(tmp_path):
    result = run("export-mjcf", "--timestep", "1", "--out", str(tmp_path / "m.xml"))
    assert result.returncode == 0, result.stderr
    assert "warning: --timestep 1 s is above 0.0002 s" in result.stderr
    assert (tmp_path / "m.xml").exists()
    quiet = run("export-mjcf", "--timestep", "1e-4", "--out", str(tmp_path / "n.xml"))
    assert quiet.returncode == 0 and quiet.stderr == ""


def test_lqr_weights_that_leave_a_pole_unstabilised_warn():
    result = run("gains", "--Q", "0", "0", "0")
    assert result.returncode == 0, result.stderr
    assert "K_i = 0 V/(rad s), K_p = 0 V/rad, K_d = 0 V s/rad" in result.stdout  # no "-0"
    assert "warning: a closed-loop pole at Re = 0 1/s is not in the left half-plane" in (
        result.stderr
    )
    assert run("gains").stderr == ""


def test_fk_quotes_the_angles_as_given_and_names_a_singular_pose():
    boundary = run("fk", "90", "90", "90")
    _one_line_error(
        boundary, "theta1 = (90, 90, 90) deg: the platform is on the workspace boundary"
    )
    assert "just outside [-1, 1]" in boundary.stderr and "cos theta2 = 1," not in boundary.stderr
    folded = run("fk", "-90", "-90", "-90")
    assert folded.returncode == 0, folded.stderr
    assert "p = (0.000000000, 0.000000000, 0.082600000) m" in folded.stdout
    assert "note: a singular pose, cond(J) = " in folded.stderr
    assert "singular" not in run("fk", "35.25763", "35.25763", "35.25763").stdout


def _subcommands() -> list[str]:
    from maryland.runtime.cli.main import build_parser

    parser = build_parser()
    (commands,) = [a for a in parser._actions if a.dest == "command"]
    return sorted(commands.choices)


@pytest.mark.parametrize("command", [None, *_subcommands()])
def test_every_help_text_renders(command):
    """argparse formats help with %: a stray "1 %" would crash --help."""
    from maryland.runtime.cli.main import build_parser

    parser = build_parser()
    target = (
        parser
        if command is None
        else next(a for a in parser._actions if a.dest == "command").choices[command]
    )
    assert target.format_help()


NOT_UTF8 = b'name = "caf\xe9"\n'  # Latin-1, as an old editor saves it


@pytest.mark.parametrize(
    ("command", "file_text", "message"),
    [
        (("simulate", "--params"), NOT_UTF8,
         "parameter file {} is not UTF-8 text (byte 0xe9 at offset 11)"),
        (("simulate", "--trajectory"), NOT_UTF8, "trajectory file {} is not UTF-8 text"),
        (("ik", "0", "0", "0.3", "--params"), NOT_UTF8, "parameter file {} is not UTF-8"),
        (("sweep",), NOT_UTF8, "sweep file {} is not UTF-8 text"),
        (("sweep",), SWEEP.replace("seed = 2", "seed = 18446744073709551616").encode(),
         "design.seed = 18446744073709551616 must be a whole number in [0, 2**64)"),
        (("sweep",), SWEEP.replace("samples = 4", "samples = 100000000").encode(),
         "the design has 100,000,000 variants (samples = 100,000,000), more than max_variants"),
    ],
)  # fmt: skip
def test_a_bad_file_is_one_line_naming_it_never_an_internal_error(
    tmp_path, command, file_text, message
):
    path = tmp_path / "input.toml"
    path.write_bytes(file_text)
    out = tmp_path / "out"
    if command[0] == "sweep":
        result = run("sweep", str(path), "--out", str(out))
    else:
        result = run(*command, str(path), *(() if command[0] == "ik" else ("--out", str(out))))
    _one_line_error(result, message.format(path))
    assert not out.exists()


@pytest.mark.parametrize(
    ("address", "why"),
    [("notanaddress", "missing port number"), ("http://localhost:8786", "unknown address scheme")],
)
def test_a_bad_scheduler_address_is_refused_before_the_work(tmp_path, address, why):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(SWEEP)
    result = run("sweep", str(sweep), "--scheduler", address, "--out", str(tmp_path / "out"))
    _one_line_error(result, f"--scheduler {address!r} is not a Dask scheduler address ({why}")
    assert not (tmp_path / "out").exists()


def test_a_miscounted_vector_option_says_how_many_it_takes(tmp_path):
    result = run("simulate", "--Q", "1", "1", "1", "1", "--out", str(tmp_path / "out"))
    _one_line_error(result, "argument --Q: takes 3 numbers (Q1 Q2 Q3), got 4: 1 1 1 1")
    assert "(see maryland simulate --help)" in result.stderr
    unknown = run("simulate", "--bogus", "--out", str(tmp_path / "out"))
    _one_line_error(unknown, "maryland simulate: error: unrecognized option --bogus (see")
    assert not (tmp_path / "out").exists()


def test_a_misspelt_option_is_named_with_the_nearest_before_a_missing_one():
    """``plan --cylce adept`` said one of --line, --path, --cycle was required: argparse's
    check of the required group came before the unknown option; now the option is named."""
    _one_line_error(
        run("plan", "--cylce", "adept"),
        "maryland plan: error: unrecognized option --cylce; did you mean --cycle?",
    )
    _one_line_error(
        run("simulate", "--voltage-limt=3"),
        "unrecognized option --voltage-limt; did you mean --voltage-limit?",
    )


def test_a_line_segments_own_duration_is_named(tmp_path):
    line = tmp_path / "line.toml"
    line.write_text(
        '[[segment]]\ntype = "line"\nstart = [0, 0, 0.3]\nend = [0.03, 0.02, 0.26]\nduration = 0\n'
    )
    result = run("simulate", "--trajectory", str(line), "--out", str(tmp_path / "out"))
    _one_line_error(result, "segment[0]: line duration = 0 s must be a positive finite number")


def test_an_animation_under_a_file_names_the_file(tmp_path):
    run("simulate", "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "run"))
    (tmp_path / "afile.txt").write_text("")
    result = run("animate", str(tmp_path / "run"), "--out", str(tmp_path / "afile.txt" / "x.gif"))
    _one_line_error(result, f"the folder {tmp_path / 'afile.txt'} is a file, not a folder")


def test_a_build_cache_that_cannot_be_written_is_named_with_the_way_out(tmp_path):
    (tmp_path / "afile.txt").write_text("")
    cache = tmp_path / "afile.txt" / "cache"
    result = run("simulate", "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "out"),
                 env={"MARYLAND_CACHE_DIR": str(cache)})  # fmt: skip
    _one_line_error(result, f"cannot write the build cache {cache} (Not a directory")
    assert "set MARYLAND_CACHE_DIR to a folder you can write" in result.stderr


def test_a_bad_lane_count_in_the_environment_is_a_user_error():
    result = run("info", env={"MARYLAND_LANES": "7"})
    assert result.returncode == USER_ERROR, result.stderr
    assert "$MARYLAND_LANES = '7'; valid: 1, 2, 4, 8" in result.stderr
    assert "internal error" not in result.stderr


def test_a_mistyped_trajectory_preset_names_the_presets(tmp_path):
    result = run("simulate", "--trajectory", "papr", "--out", str(tmp_path / "out"), cwd=tmp_path)
    _one_line_error(result, "trajectory 'papr' is neither a preset (paper) nor a file")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("x", "shown"),
    [("inf", "p = (inf, 0, 0.35) is not finite"), ("1e308", "p = (1e+308, 0, 0.35)")],
)
def test_an_unreachable_or_infinite_point_is_quoted_whole(x, shown):
    _one_line_error(run("ik", x, "0", "0.35"), shown)


def test_a_run_that_diverged_is_a_failed_work_status_and_writes_no_folder(tmp_path):
    """Status 4, not 2: the input was accepted (the step allowed) and the work ran; the
    reason in one line, no run folder."""
    result = run("simulate", "--gains", "10", "16.78", "400", "--duration", "1",
                 "--allow-unstable-step", "--out", str(tmp_path / "run"))  # fmt: skip
    assert result.returncode == WORK_FAILED == 4, result.stderr
    failure = [line for line in result.stderr.splitlines() if not line.startswith("warning:")]
    assert len(failure) == 1 and "diverged at t = 0.0030 s" in failure[0]
    assert not (tmp_path / "run").exists()


def test_a_negative_number_in_exponent_form_is_a_value_its_check_names(tmp_path):
    """argparse took -1e-4 for an option ("expected one argument"); as -0.0001 it reaches
    the setting's own check."""
    result = run("simulate", "--mode", "discrete", "--rate", "1000", "--noise-std", "-1e-4",
                 "--out", str(tmp_path / "run"))  # fmt: skip
    assert result.returncode == USER_ERROR
    assert (
        result.stderr.strip()
        == "maryland: error: noise_std = -0.0001 rad must be a finite number >= 0"
    )
    assert not (tmp_path / "run").exists()


def test_a_duration_past_the_trajectory_says_its_end_is_held(tmp_path):
    """--duration 20 runs the paper trajectory (18.283 s) and then holds its last point: the
    summary says so, and a run of the trajectory's own length does not."""
    past = run("simulate", "--duration", "20", "--out", str(tmp_path / "past"))
    own = run("simulate", "--duration", "2", "--trajectory", "paper", "--out",
              str(tmp_path / "own"))  # fmt: skip
    assert past.returncode == own.returncode == 0, past.stderr + own.stderr
    assert (
        "the trajectory ends at 18.283 s: its last point is held for the run's last "
        "1.717 s" in past.stdout
    )
    assert "is held" not in own.stdout


def test_the_workspace_map_has_its_own_default_folder_not_simulates(tmp_path):
    """./out is simulate's run folder: a map written there would mix with a run's files."""
    result = run("workspace", "--resolution", "5", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "workspace-out" / "workspace.npz").exists()
    assert not (tmp_path / "out").exists()
