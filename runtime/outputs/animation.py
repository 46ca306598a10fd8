"""3D animation of a run: base, limbs, parallelograms, platform, desired and actual paths.

Geometry (derive/CONVENTIONS.md sections 1-2, limb frame i = base frame turned by phi_i):
A_i = (r, s, 0); B_i = A_i + a (cos theta1, 0, sin theta1); the parallelogram
lies in the plane of u_i = (cos(theta1 + theta2), 0, sin(theta1 + theta2)) and
y_i, its near short side d along u_i from B_i, its rods of length b along
sin theta3 u_i + cos theta3 y_i, its far short side e before C_i. Each short
side is drawn `SHORT_SIDE_FRACTION` b wide along y_i: the width is not a
model parameter (Tsai's point-mass model does not depend on it).

The camera looks from the azimuth (`camera_azimuth`) at which no limb's
parallelogram is seen edge-on, at `CAMERA_ELEVATION`; an inset draws the
task-space error |p_ref - p| in mm with the current time marked, since on
the robot's scale a few millimetres cannot be seen.

GIF is written with Pillow (comes with Matplotlib); MP4 needs an ffmpeg
executable, on PATH or from ``imageio-ffmpeg`` (``pip install 'maryland[video]'``).
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from ..errors import ParameterError
from ..fileio import atomic_output
from ..model.params import Params
from ..model.robot import Robot

#: Drawn width of the parallelogram's short sides, as a fraction of b.
SHORT_SIDE_FRACTION = 0.25

#: The camera's elevation above the base plane, degrees.
CAMERA_ELEVATION = 20.0

FORMATS = (".gif", ".mp4")
#: Frames per second of video, and simulated seconds per second of video, unless told otherwise.
DEFAULT_FPS = 20
DEFAULT_SPEED = 1.0


@dataclass(frozen=True)
class LimbPoints:
    """Base-frame points of every limb at N instants, each shape (N, 3 limbs, 3), m.

    ``corners`` has shape (N, 3 limbs, 4, 3): the parallelogram's corners in
    drawing order (near side, then far side reversed).
    """

    A: np.ndarray
    B: np.ndarray
    near: np.ndarray  # middle of the near short side (d along u from B)
    far: np.ndarray  # middle of the far short side
    C: np.ndarray
    corners: np.ndarray


def limb_points(params: Params, p: np.ndarray, theta: np.ndarray) -> LimbPoints:
    """Points of the mechanism for platform positions ``p`` (N, 3) m and IK angles (N, 3, 3) rad."""
    rotations = np.array(
        [[[math.cos(f), -math.sin(f), 0], [math.sin(f), math.cos(f), 0], [0, 0, 1]]
         for f in params.phi]
    )  # fmt: skip
    theta1, theta2, theta3 = theta[..., 0], theta[..., 1], theta[..., 2]
    zeros, ones = np.zeros_like(theta1), np.ones_like(theta1)
    link = np.stack([np.cos(theta1), zeros, np.sin(theta1)], axis=-1)
    u = np.stack([np.cos(theta1 + theta2), zeros, np.sin(theta1 + theta2)], axis=-1)
    y = np.stack([zeros, ones, zeros], axis=-1)
    rod = np.sin(theta3)[..., None] * u + np.cos(theta3)[..., None] * y

    def base(local: np.ndarray) -> np.ndarray:  # limb frame vectors -> base frame
        return np.einsum("lij,...lj->...li", rotations, local)

    def per_limb(lengths: tuple[float, float, float]) -> np.ndarray:  # (3, 1): limb l's
        return np.asarray(lengths)[:, None]

    A = base(np.broadcast_to(np.column_stack([params.r, params.s, np.zeros(3)]), link.shape))
    B = A + base(per_limb(params.a) * link)
    near = B + base(per_limb(params.d) * u)
    far = near + base(per_limb(params.b) * rod)
    C = far + base(per_limb(params.e) * u)
    half = base(SHORT_SIDE_FRACTION * per_limb(params.b) / 2 * y)
    corners = np.stack([near - half, near + half, far + half, far - half], axis=-2)
    return LimbPoints(A=A, B=B, near=near, far=far, C=C, corners=corners)


def camera_azimuth(points: LimbPoints, elevation: float = CAMERA_ELEVATION) -> float:
    """The azimuth (deg, Matplotlib's convention) that sees every parallelogram most face-on.

    Maximises, over whole degrees, the smallest |cos| between the viewing
    direction and the parallelograms' normals at the first frame (a value near
    0 is a parallelogram seen edge-on, as a line).
    """
    corners = points.corners[0]  # (3 limbs, 4, 3)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    azimuths = np.radians(np.arange(360.0))
    up = math.radians(elevation)
    views = np.column_stack(
        [math.cos(up) * np.cos(azimuths), math.cos(up) * np.sin(azimuths),
         np.full(azimuths.size, math.sin(up))]
    )  # fmt: skip
    facing = np.abs(views @ normals.T).min(axis=1)
    return float(np.degrees(azimuths[int(np.argmax(facing))]))


def frame_times(t_end: float, fps: int, speed: float) -> np.ndarray:
    """Simulated times (s) of the frames: ``fps`` frames per second of video at ``speed``x."""
    for key, value in (("fps", fps), ("speed", speed)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{key} = {value!r} must be positive")
    count = math.floor(t_end * fps / speed + 1e-9) + 1
    return np.arange(count) * speed / fps


def _ffmpeg() -> str:
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ParameterError(
            "MP4 needs ffmpeg: install it, or pip install 'maryland[video]' (imageio-ffmpeg); "
            "or write a .gif"
        ) from None
    return str(imageio_ffmpeg.get_ffmpeg_exe())


def render_animation(
    params: Params,
    t: np.ndarray,
    p: np.ndarray,
    p_ref: np.ndarray,
    out: Path,
    fps: int = DEFAULT_FPS,
    speed: float = DEFAULT_SPEED,
    title: str = "",
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Render the run (t (N,), s; p, p_ref (N, 3), m) to ``out`` (.gif or .mp4), atomically.

    ``fps`` frames (a whole number) per second of video, ``speed`` simulated
    seconds per second of video; ``progress(frame, frames)`` is called as each
    frame is rendered.

    Returns
    -------
    int
        The number of frames written.
    """
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise ParameterError(f"animation file {out} must end in {' or '.join(FORMATS)}")
    writer_name = "pillow" if out.suffix.lower() == ".gif" else "ffmpeg"
    times = frame_times(float(t[-1]), fps, speed)
    rows = np.minimum(np.searchsorted(t, times - 1e-12), t.size - 1)
    frames_p = p[rows]
    points = limb_points(params, frames_p, Robot(params).ik(frames_p))

    import matplotlib
    from matplotlib import animation
    from mpl_toolkits.mplot3d import Axes3D

    from .plots import plt  # plots selects the Agg backend

    if writer_name == "ffmpeg":
        matplotlib.rcParams["animation.ffmpeg_path"] = _ffmpeg()
    figure = plt.figure(figsize=(6.4, 6.4), dpi=80)
    axis = cast(Axes3D, figure.add_axes((0.0, 0.22, 1.0, 0.74), projection="3d"))
    everything = np.concatenate(
        [points.A.reshape(-1, 3), points.corners.reshape(-1, 3), points.C.reshape(-1, 3), p_ref]
    )
    low, high = everything.min(axis=0), everything.max(axis=0)
    centre, span = (low + high) / 2, (high - low).max() / 2 * 1.05
    axis.set(xlim=(centre[0] - span, centre[0] + span), ylim=(centre[1] - span, centre[1] + span),
             zlim=(centre[2] - span, centre[2] + span), xlabel="x [m]", ylabel="y [m]",
             zlabel="z [m]")  # fmt: skip
    axis.set_title(title, fontsize="medium")
    axis.set_box_aspect((1, 1, 1))
    axis.view_init(elev=CAMERA_ELEVATION, azim=camera_azimuth(points))
    base = np.vstack([points.A[0], points.A[0, :1]])
    axis.plot(*base.T, color="0.4", linewidth=3)
    axis.plot(*p_ref.T, "--", color="0.5", linewidth=1, label="desired path")
    (actual,) = axis.plot([], [], [], color="tab:green", linewidth=1.5, label="actual path")
    links = [axis.plot([], [], [], color="tab:red", linewidth=3)[0] for _ in range(3)]
    brackets = [axis.plot([], [], [], color="0.2", linewidth=2)[0] for _ in range(6)]
    parallelograms = [axis.plot([], [], [], color="goldenrod", linewidth=1.5)[0] for _ in range(3)]
    (platform,) = axis.plot([], [], [], color="tab:purple", linewidth=3, label="platform")
    clock = axis.text2D(0.02, 0.95, "", transform=axis.transAxes)
    axis.legend(loc="upper right", fontsize=8)

    error_mm = np.linalg.norm(p_ref - p, axis=1) * 1e3
    inset = figure.add_axes((0.12, 0.06, 0.83, 0.14))
    inset.plot(t, error_mm, color="tab:green", linewidth=1)
    inset.set_xlim(t[0], t[-1])
    inset.set_ylim(0.0, max(float(error_mm.max()) * 1.1, 1e-3))
    inset.set_xlabel("t [s]", fontsize=8, labelpad=1)
    inset.set_ylabel("|p_ref - p|\n[mm]", fontsize=8)
    inset.tick_params(labelsize=7)
    now = inset.axvline(t[0], color="k", linewidth=0.8)

    def draw(frame: int) -> list:
        def line(artist, *pts: np.ndarray) -> None:
            xyz = np.array(pts)
            artist.set_data_3d(xyz[:, 0], xyz[:, 1], xyz[:, 2])

        for limb in range(3):
            line(links[limb], points.A[frame, limb], points.B[frame, limb])
            line(brackets[2 * limb], points.B[frame, limb], points.near[frame, limb])
            line(brackets[2 * limb + 1], points.far[frame, limb], points.C[frame, limb])
            corners = points.corners[frame, limb]
            line(parallelograms[limb], *corners, corners[0])
        line(platform, *points.C[frame], points.C[frame, 0])
        history = p[: rows[frame] + 1]
        actual.set_data_3d(history[:, 0], history[:, 1], history[:, 2])
        clock.set_text(f"t = {times[frame]:6.2f} s, error {error_mm[rows[frame]]:5.2f} mm")
        now.set_xdata([times[frame]])
        return [*links, *brackets, *parallelograms, platform, actual, clock, now]

    movie = animation.FuncAnimation(figure, draw, frames=times.size, blit=False)
    try:
        with atomic_output(out) as tmp:
            movie.save(str(tmp), writer=writer_name, fps=fps, progress_callback=progress)
    finally:
        plt.close(figure)
    return int(times.size)
