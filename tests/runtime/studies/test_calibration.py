"""Calibration from measured poses against a synthetic truth of the tests' own (the
independent NumPy IK, `helpers.independent_model`): a built robot's lengths, angles and
encoder zeros recovered within their standard errors, and the positions it is sent to
reached within the measurement's accuracy."""

from __future__ import annotations

import ctypes
import math
import re

import numpy as np
import pytest

from helpers import compile_shared, run_cli
from helpers.calibration_truth import (
    POSITION_SD,
    POSITIONING_RMS,
    measured,
    positioning_rms,
    random_poses,
    true_robot,
)
from maryland import PARAM_NAMES, ParameterError, Params, Robot
from maryland.runtime.studies.calibration import (
    CALIBRATION_NAMES,
    Measurements,
    calibrate,
    entries_of,
)


def combination_errors(result, truth: Params, drawing: Params) -> dict[str, float]:
    """(estimate - truth) / standard error of each estimated entry, compared as the model
    sees it: e_i with d_i held at the drawing through d_i + e_i, h_i with r_i through
    h_i - r_i, f_i with s_i through f_i - s_i."""
    true = dict(zip(CALIBRATION_NAMES, entries_of(truth), strict=True))
    held = dict(zip(CALIBRATION_NAMES, entries_of(drawing), strict=True))
    errors = {}
    for name, estimate in result.estimates.items():
        if name.startswith("frame_"):
            continue
        key, limb = name.rsplit("_", 1)
        target = true[name]
        if key == "e":
            target = true[f"d_{limb}"] + true[name] - held[f"d_{limb}"]
        elif key in ("h", "f"):
            other = {"h": "r", "f": "s"}[key]
            target = true[name] - true[f"{other}_{limb}"] + held[f"{other}_{limb}"]
        errors[name] = (estimate.value - target) / estimate.standard_error
    return errors


def test_a_built_robot_is_recovered_and_reaches_its_positions():
    """60 random poses, the base frame: every identifiable entry within 3 standard errors
    of the truth, and the positions commanded through the calibrated IK within 20 um RMS
    of where the true robot goes (the drawing's: millimetres)."""
    rng = np.random.default_rng(1)
    truth, drawing = true_robot(), Params.preset("maryland")
    result = calibrate(measured(truth, random_poses(60, rng), rng), drawing)
    assert result.rank == len(result.estimates) == 21
    errors = combination_errors(result, truth, drawing)
    assert max(abs(z) for z in errors.values()) < 3.0, errors
    identity = (np.eye(3), np.zeros(3))
    before = positioning_rms(drawing, identity, truth, identity, np.random.default_rng(5))
    after = positioning_rms(result.params, identity, truth, identity, np.random.default_rng(5))
    assert before > 1e-3 and after < POSITIONING_RMS, (before, after)
    # the residual is the noise: 3-D RMS sqrt(3) 20 um, less the fitted share
    assert result.rms_after == pytest.approx(math.sqrt(3) * POSITION_SD, rel=0.15)
    assert set(result.held) == {f"{key}_{i}" for key in "drs" for i in (1, 2, 3)}


def test_an_unregistered_instrument_is_fitted_with_the_geometry():
    """The instrument 1.2 m away, turned 17 deg about z and tilted: its pose fitted too,
    the positions asked in its frame reached within 20 um RMS."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    frame = (Rotation.from_rotvec([0.01, -0.02, 0.3]).as_matrix(), np.array([1.2, -0.4, 0.1]))
    truth, drawing = true_robot(), Params.preset("maryland")
    result = calibrate(measured(truth, random_poses(60, rng), rng, frame), drawing, frame="fit")
    assert result.rank == len(result.estimates) == 24
    assert {"phi_1", "h_1", "f_1"} <= set(result.held)
    after = positioning_rms(result.params, result.frame, truth, frame, np.random.default_rng(5))
    assert after < POSITIONING_RMS


@pytest.mark.slow
def test_the_intervals_cover_the_truth_as_often_as_they_say():
    """Over 40 seeded repeats of the base-frame calibration, the 95 % intervals hold the
    truth (as the model sees it) 95 % of the time: 0.92 to 0.98 of 840 intervals."""
    truth, drawing = true_robot(), Params.preset("maryland")
    inside = []
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        result = calibrate(measured(truth, random_poses(60, rng), rng), drawing)
        t = result.estimates["a_1"].ci95[1] - result.estimates["a_1"].value
        t /= result.estimates["a_1"].standard_error
        inside += [abs(z) <= t for z in combination_errors(result, truth, drawing).values()]
    assert 0.92 <= np.mean(inside) <= 0.98, np.mean(inside)


@pytest.mark.parametrize(
    ("estimate", "frame", "message"),
    [
        (
            "d_2,e_2",
            "base",
            "--estimate d_2 e_2: the model sees limb 2's d and e only through d + e",
        ),
        ("r,h", "base", "--estimate r_1 h_1: the model sees limb 1's r and h only through h - r"),
        ("phi", "fit", "a common turn of the three is the frame's turn about z"),
        ("h,f", "fit", "shifting them together is shifting the frame"),
        ("k_1", "base", "cannot estimate 'k_1'"),
    ],
)
def test_what_the_poses_cannot_separate_is_refused_by_name(estimate, frame, message):
    rng = np.random.default_rng(0)
    data = measured(true_robot(), random_poses(20, rng), rng)
    with pytest.raises(ParameterError, match=re.escape(message)):
        calibrate(data, estimate=estimate, frame=frame)


def test_poses_that_cannot_move_an_entry_are_refused_before_the_fit():
    """Poses on the vertical axis only: the limbs are alike there, the geometry's rank
    falls short, the weakest direction named."""
    rng = np.random.default_rng(0)
    poses = np.column_stack([np.zeros(20), np.zeros(20), np.linspace(0.25, 0.4, 20)])
    with pytest.raises(ParameterError, match=r"cannot separate the 21 unknowns: .* rank"):
        calibrate(measured(true_robot(), poses, rng))


def _write_poses(path, data: Measurements) -> None:
    table = np.hstack([data.readings, data.positions])
    lines = ["theta1_1,theta1_2,theta1_3,x,y,z"]
    lines += [",".join(f"{v:.12g}" for v in row) for row in table]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def poses_file(tmp_path_factory):
    rng = np.random.default_rng(1)
    path = tmp_path_factory.mktemp("calibration") / "poses.csv"
    _write_poses(path, measured(true_robot(), random_poses(60, rng), rng))
    return path


def test_the_command_writes_a_robot_every_command_takes(tmp_path, poses_file):
    out = tmp_path / "out"
    done = run_cli("calibrate", str(poses_file), "--estimate", "geometry", "--holdout", "10",
                   "--out", str(out))  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert re.search(r"10 held-out poses \d+\.\d -> [1-4]\d\.\d um", done.stdout), done.stdout
    calibrated = Params.from_toml(out / "calibrated.toml")
    assert calibrated.zero_offset != (0.0, 0.0, 0.0) and len(set(calibrated.a)) == 3
    import json

    record = json.loads((out / "calibration.json").read_text())
    assert record["rank"] == record["unknowns"] == 21
    assert set(record["estimates"]["zero_offset_2"]) == {
        "value", "standard_error", "ci95", "start", "unit"
    }  # fmt: skip
    assert record["rms_after_m"] < 40e-6 < 1e-3 < record["rms_before_m"]
    assert (out / "calibration.png").stat().st_size > 10_000
    ik = run_cli("ik", "0", "0", "0.35", "--params", str(out / "calibrated.toml"))
    assert ik.returncode == 0, ik.stderr


def test_the_calibrated_robots_firmware_is_its_ik(tmp_path, poses_file):
    """``export-c --bake calibrated.toml``: the firmware's IK is the calibrated robot's,
    and the encoder zeros it is given the calibration's."""
    out = tmp_path / "out"
    assert run_cli("calibrate", str(poses_file), "--estimate", "geometry", "--out",
                   str(out)).returncode == 0  # fmt: skip
    firmware = tmp_path / "c"
    done = run_cli("export-c", "--bake", "--params", str(out / "calibrated.toml"), "--out",
                   str(firmware))  # fmt: skip
    assert done.returncode == 0, done.stderr
    calibrated = Params.from_toml(out / "calibrated.toml")
    header = (firmware / "maryland_export.h").read_text()
    library = compile_shared((firmware / "maryland_export.c").read_text(), firmware,
                             ["-std=c99", f"-I{firmware}"], "firmware")  # fmt: skip
    exported = (ctypes.c_double * len(PARAM_NAMES)).in_dll(library, "maryland_default_params")
    for i, zero in enumerate(calibrated.zero_offset, start=1):
        at = int(re.search(rf"#define MARYLAND_P_ZERO_OFFSET_{i} (\d+)", header).group(1))
        assert exported[at] == zero != 0.0
    robot = Robot(calibrated)
    for p in random_poses(10, np.random.default_rng(7)):
        theta = (ctypes.c_double * 9)()
        assert library.maryland_ik(None, (ctypes.c_double * 3)(*p), theta) == 0
        assert np.allclose(np.array(theta).reshape(3, 3), robot.ik(p), rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("theta1_1,theta1_2,x,y,z\n0,0,0,0,0.3\n", "no column theta1_3"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n", "no measurements"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n0.1,0.2,0.3,0,0,nan\n",
         "row 1 (line 2), column z: 'nan' is not a finite number"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n0.1,0.2,x,0,0,0.3\n",
         "row 1 (line 2), column theta1_3: 'x' is not a finite number"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n0.6,0.6,0.6,0,0,300\n",
         "over 10 m from the base: positions are in metres"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n0.6,0.6,0.6,0,0,0.3\n0.6,0.6,0.6,0,0,0.3\n",
         "line 2 is repeated at"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n0.6,0.6,0.6,0,0,0.3\n0.5,0.6,0.6,0,0,0.3\n",
         "2 rows to fit give 6 equations; 21 unknowns need at least 8 rows"),
        ("theta1_1,theta1_2,theta1_3,x,y,z\n" + "".join(
            f"{3.0 + k / 100},0.6,0.6,0,0,0.3\n" for k in range(9)),
         "line 2: the start robot cannot close its loops at these readings"),
    ],
)  # fmt: skip
def test_bad_measurements_are_one_line_and_write_nothing(tmp_path, text, message):
    path = tmp_path / "poses.csv"
    path.write_text(text)
    out = tmp_path / "out"
    done = run_cli("calibrate", str(path), "--estimate", "geometry", "--out", str(out))
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not out.exists() or not any(out.iterdir())


def test_readings_in_degrees_are_warned(poses_file, tmp_path):
    lines = poses_file.read_text().splitlines()
    first = lines[1].split(",")
    lines[1] = ",".join([str(math.degrees(float(first[0]))), *first[1:]])
    path = tmp_path / "poses.csv"
    path.write_text("\n".join(lines) + "\n")
    done = run_cli("calibrate", str(path), "--estimate", "a", "--out", str(tmp_path / "o"))
    assert "is over 2 pi: the readings are taken in rad (degrees?)" in done.stderr
