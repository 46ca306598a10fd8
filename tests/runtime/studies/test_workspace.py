"""Workspace maps: the reach on the axis, the 120-degree symmetry, files and trajectories."""

from __future__ import annotations

import re

import numpy as np
import pytest

from helpers import run_cli
from maryland.runtime.errors import ParameterError
from maryland.runtime.sim.setup.trajectory import line, paper_trajectory
from maryland.runtime.studies.workspace import check_trajectory, compute_workspace

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_reach_on_the_axis_matches_model_md(maryland):
    # CONVENTIONS.md section 2: on p = (0, 0, z), z is reachable from about 0.0826 m to 0.489 m.
    z = np.linspace(0.0, 0.6, 60001)
    reachable = maryland.reachable(np.column_stack([0 * z, 0 * z, z]))
    assert z[reachable].min() == pytest.approx(0.0826, abs=1e-4)
    assert z[reachable].max() == pytest.approx(0.489, abs=1e-3)
    assert np.count_nonzero(np.diff(reachable.astype(int))) == 2  # one interval


def test_map_is_symmetric_under_the_limb_rotation(maryland):
    workspace = compute_workspace(maryland, resolution=25)
    points = workspace.points()
    turn = 2 * np.pi / 3
    rotation = np.array(
        [[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0], [0, 0, 1]]
    )
    inside = workspace.reachable.ravel()
    # Rotating the robot's reachable points by 120 degrees keeps them reachable,
    # and the conditioning is unchanged (J rotates with them).
    rotated = points[inside] @ rotation.T
    assert maryland.reachable(rotated).mean() > 0.999  # grid points on the boundary may flip
    both = maryland.reachable(rotated)
    J = maryland.jacobian(rotated[both])
    s = np.linalg.svd(J, compute_uv=False)
    assert np.allclose(s[:, -1] / s[:, 0], workspace.conditioning.ravel()[inside][both], atol=1e-9)
    assert np.nanmin(workspace.conditioning) >= 0 and np.nanmax(workspace.conditioning) <= 1
    assert np.isnan(workspace.conditioning.ravel()[~inside]).all()


def test_volume_converges_with_the_grid(maryland):
    coarse = compute_workspace(maryland, resolution=31).volume
    fine = compute_workspace(maryland, resolution=61).volume
    assert abs(coarse - fine) / fine < 0.05


def test_volume_is_the_monte_carlo_estimate(maryland):
    """The cell count's volume against the fraction of 200,000 uniform random points of the
    same box that the robot reaches (standard error 0.25 %): within 2 % at 41 points an axis
    (measured 0.6 % above: the cells on the edge count whole), where volumes compared only
    across grids would let a wrong cell volume through."""
    from maryland.runtime.studies.workspace import default_bounds

    bounds = default_bounds(maryland)
    low, high = (np.array(side) for side in zip(*bounds, strict=True))
    points = np.random.default_rng(0).uniform(low, high, (200_000, 3))
    estimate = maryland.reachable(points).mean() * np.prod(high - low)
    volume = compute_workspace(maryland, resolution=41, bounds=bounds).volume
    assert volume == pytest.approx(estimate, rel=0.02)


def test_trajectory_outside_is_marked(maryland):
    inside = check_trajectory(maryland, paper_trajectory())
    assert inside.inside.all() and inside.first_outside is None
    rising = line([0, 0, 0.35], [0, 0, 0.55], 2.0)
    check = check_trajectory(maryland, rising)
    assert not check.inside.all()
    first = check.first_outside
    assert first is not None
    assert check.p[check.t == first][0, 2] == pytest.approx(0.489, abs=2e-3)


def test_bad_resolution_is_refused(maryland):
    with pytest.raises(ParameterError, match="resolution = 2"):
        compute_workspace(maryland, resolution=2)


def test_workspace_command_writes_maps_and_flags_the_trajectory(tmp_path):
    trajectory = tmp_path / "too_high.toml"
    trajectory.write_text(
        '[[segment]]\ntype = "line"\nstart = [0, 0, 0.35]\nend = [0, 0, 0.55]\nduration = 2.0\n'
    )
    out = tmp_path / "out"
    result = run_cli("workspace", "--resolution", "21", "--trajectory", str(trajectory),
                     "--out", str(out))  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "OUTSIDE the workspace, first at t = " in result.stdout
    assert re.search(
        r"reachable volume 0\.0\d+ m\^3 = \d+\.?\d* L \(\d+ grid points\)", result.stdout
    )
    for name in ("workspace_slices.png", "workspace_3d.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000
    with np.load(out / "workspace.npz") as saved:
        assert saved["reachable"].shape == (21, 21, 21)
        assert saved["reachable"].any() and not saved["reachable"].all()


def test_the_pictures_label_the_projection_and_give_the_volume(maryland, monkeypatch):
    from maryland.runtime.outputs import workspace_plots
    from maryland.runtime.sim.setup.trajectory import paper_trajectory
    from maryland.runtime.studies.workspace import check_trajectory

    drawn = []
    monkeypatch.setattr(
        workspace_plots, "png_bytes", lambda figure, tight=True: drawn.append(figure) or b""
    )
    workspace = compute_workspace(maryland, resolution=15)
    path = check_trajectory(maryland, paper_trajectory())
    workspace_plots.render_workspace(workspace, "maryland", path)
    slices, cloud = drawn
    labels = [t.get_text() for t in slices.axes[0].get_legend().get_texts()]
    assert labels == ["trajectory, projected onto each plane"]
    litres = f"{workspace.volume * 1e3:.3g} L"
    assert litres in slices.get_suptitle() and litres in cloud.axes[0].get_title()
    bar = cloud.axes[1].collections[0]
    assert bar.get_alpha() in (None, 1.0)  # the colour bar is opaque, unlike the cloud
