"""Animation: the drawn mechanism closes on the platform; files have the expected frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image, ImageSequence

from helpers import random_states, run_cli
from maryland.runtime.errors import ParameterError
from maryland.runtime.outputs.animation import (
    CAMERA_ELEVATION,
    camera_azimuth,
    frame_times,
    limb_points,
    render_animation,
)

SHORT_RUN = """
[[segment]]
type = "line"
start = [0.0, 0.0, 0.35]
end = [0.03, 0.0, 0.32]
duration = 1.0
"""


@pytest.mark.parametrize("robot_name", ["maryland", "zero_offset", "falcon"])
def test_drawn_limbs_end_on_the_platform_joints(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    p = random_states(5, 50)["p"] * (0.3 if robot_name == "falcon" else 1.0)
    if robot_name == "falcon":
        p[:, 2] = 0.10 + 0.2 * (p[:, 2] - 0.18)  # inside the Falcon's smaller workspace
    p = p[robot.reachable(p)]
    assert p.shape[0] > 10
    points = limb_points(robot.params, p, robot.ik(p))
    g = robot.params
    for limb, phi in enumerate(g.phi):
        c, s = math.cos(phi), math.sin(phi)
        h, f = g.h[limb], g.f[limb]
        expected = p + np.array([c * h - s * f, s * h + c * f, 0.0])
        assert np.allclose(points.C[:, limb], expected, atol=1e-12)
    a, b = np.array(g.a), np.array(g.b)  # per limb
    assert np.allclose(np.linalg.norm(points.B - points.A, axis=-1), a, atol=1e-12)
    assert np.allclose(np.linalg.norm(points.far - points.near, axis=-1), b, atol=1e-12)
    sides = points.corners[:, :, 2] - points.corners[:, :, 1]
    assert np.allclose(np.linalg.norm(sides, axis=-1), b, atol=1e-12)  # a parallelogram


@pytest.mark.parametrize(
    ("robot_name", "z"), [("maryland", 0.35), ("zero_offset", 0.3), ("falcon", 0.12)]
)
def test_the_camera_sees_every_parallelogram_face_on(robot_name, z, request):
    """Not one edge-on: each one's normal is well off the image plane (|cos| > 0.45)."""
    robot = request.getfixturevalue(robot_name)
    p = np.array([[0.0, 0.0, z]])
    points = limb_points(robot.params, p, robot.ik(p))
    corners = points.corners[0]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)

    def facing(azimuth: float, elevation: float) -> float:
        a, e = math.radians(azimuth), math.radians(elevation)
        view = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        return float(np.abs(normals @ view).min())

    chosen = facing(camera_azimuth(points), CAMERA_ELEVATION)
    assert chosen > 0.45
    assert chosen > facing(-60.0, 30.0)  # Matplotlib's default view


def test_frame_times():
    assert frame_times(1.0, 10, 1.0).size == 11
    assert frame_times(18.283, 20, 2.0).size == 183
    with pytest.raises(ParameterError, match="fps = 0"):
        frame_times(1.0, 0, 1.0)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("short-run")
    trajectory = folder / "short.toml"
    trajectory.write_text(SHORT_RUN)
    result = run_cli("simulate", "--trajectory", str(trajectory), "--out", str(folder / "out"),
                     "--no-plots")  # fmt: skip
    assert result.returncode == 0, result.stderr
    return folder / "out"


def test_animate_writes_a_gif_with_one_frame_per_time(short_run):
    result = run_cli("animate", str(short_run), "--fps", "10")
    assert result.returncode == 0, result.stderr
    with Image.open(short_run / "animation.gif") as gif:
        assert gif.format == "GIF" and gif.size == (512, 512)
        assert sum(1 for _ in ImageSequence.Iterator(gif)) == 11  # 1 s at 10 fps, both ends


def test_animate_writes_an_mp4(short_run):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")  # CI installs it (test extra)
    out = short_run / "run.mp4"
    result = run_cli("animate", str(short_run), "--fps", "10", "--speed", "0.5", "--out", str(out))
    assert result.returncode == 0, result.stderr
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 21


def test_animate_refuses_a_folder_without_a_run(tmp_path):
    result = run_cli("animate", str(tmp_path))
    assert result.returncode == 2
    assert "results.npz not found" in result.stderr
    bad = run_cli("animate", str(tmp_path), "--out", str(tmp_path / "x.avi"))
    assert bad.returncode == 2


def test_rendering_reports_progress_and_draws_the_error_inset(tmp_path, maryland):
    t = np.linspace(0.0, 1.0, 101)
    p_ref = np.column_stack([0.03 * t, 0 * t, 0.35 - 0.03 * t])
    p = p_ref + np.array([0.0, 0.0, -0.004])  # 4 mm below its reference
    seen = []
    frames = render_animation(
        maryland.params, t, p, p_ref, tmp_path / "a.gif", fps=5,
        progress=lambda frame, total: seen.append((frame, total)),
    )  # fmt: skip
    assert frames == 6 and seen == [(i, 6) for i in range(6)]
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 6
