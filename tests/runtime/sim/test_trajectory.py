"""Trajectory pieces, automatic transfers, the paper preset and TOML files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maryland import ParameterError
from maryland.runtime.sim.setup.trajectory import (
    Circle,
    Polynomial,
    Sequence,
    hold,
    line,
    paper_trajectory,
    quintic_transfer,
    trajectory_from_toml,
    trajectory_toml,
)


def _derivatives_by_differences(segment, tau, step=1e-5):
    p = [segment.evaluate(np.array([tau + k * step]))[0][0] for k in (-1, 0, 1)]
    return (p[2] - p[0]) / (2 * step), (p[2] - 2 * p[1] + p[0]) / step**2


@pytest.mark.parametrize(
    "segment",
    [
        Polynomial(np.array([[0, 0, 0.35], [0.1, 0, 0], [0, 0, -0.01], [0.003, 0.001, 0]]), 2.0),
        Circle(
            np.array([0, 0, 0.3]), 0.05, np.array([1, 0, 0]), np.array([0, 0.6, 0.8]), 1.3, 3.0, 0.4
        ),
        line([0, 0, 0.3], [0.05, -0.02, 0.28], 1.5),
    ],
)
def test_velocities_and_accelerations_are_the_derivatives(segment):
    for tau in (0.3, 1.0, 1.4):
        _, p_dot, p_ddot = (m[0] for m in segment.evaluate(np.array([tau])))
        velocity, acceleration = _derivatives_by_differences(segment, tau)
        assert p_dot == pytest.approx(velocity, abs=1e-8)
        assert p_ddot == pytest.approx(acceleration, abs=1e-4)


def test_in_place_evaluation_is_the_closed_forms_bit_for_bit():
    """The segments write in place (no temporaries) with the textbook arithmetic:
    numpy's polyval of the derivatives, the circle's expressions as written."""
    tau = np.linspace(0.0, 2.0, 1001)
    poly = Polynomial(np.array([[0, 0, 0.35], [0.1, -0.0, 0], [0, 0, -0.01], [3e-3, 1e-3, 0]]), 2.0)
    for got, k in zip(poly.evaluate(tau), range(3), strict=True):
        coefficients = np.polynomial.polynomial.polyder(poly.coefficients, k, axis=0)
        assert np.array_equal(got, np.polynomial.polynomial.polyval(tau, coefficients).T)
    circle = Circle(np.array([0, 0, 0.3]), 0.05, np.array([1, 0, 0]), np.array([0, 0.6, 0.8]),
                    1.3, 3.0, 0.4)  # fmt: skip
    angle = circle.angular_velocity * tau + circle.phase
    u, v, w, r = circle.u[:, None], circle.v[:, None], circle.angular_velocity, circle.radius
    radial = np.cos(angle) * u + np.sin(angle) * v
    expected = (circle.center[:, None] + r * radial,
                r * w * (-np.sin(angle) * u + np.cos(angle) * v), -r * w**2 * radial)  # fmt: skip
    for got, want in zip(circle.evaluate(tau), expected, strict=True):
        assert np.array_equal(got, want.T)


def test_a_sequence_writes_into_the_columns_of_a_wider_array_in_any_order():
    trajectory = paper_trajectory()
    t = np.random.default_rng(3).uniform(-1.0, trajectory.duration + 1.0, 500)
    for times in (np.sort(t), t):  # in order: a slice per segment; else the rows of each
        wide = np.full((9, 2 * len(times)), np.nan)[:, ::2]  # entry-major, strided rows
        trajectory.evaluate_into(times, wide[0:3].T, wide[3:6].T, wide[6:9].T)
        for k, (p, p_dot, p_ddot) in enumerate(zip(*trajectory.evaluate(times), strict=True)):
            assert np.array_equal(wide[:, k], np.concatenate([p, p_dot, p_ddot]))
        one_by_one = [trajectory.evaluate(np.array([x]))[0][0] for x in times[:20]]
        assert np.array_equal(wide[0:3, :20].T, one_by_one)


def test_quintic_transfer_matches_both_end_states():
    start = (np.array([0, 0, 0.1]), np.array([0, 0, -0.1]), np.array([0, 0, -0.02]))
    end = (np.array([0, 0.06, 0.3]), np.array([0, 0, 0.06]), np.array([0, -0.06, 0]))
    transfer = quintic_transfer(start, end, 1.0)
    for tau, state in ((0.0, start), (1.0, end)):
        for got, want in zip(
            (m[0] for m in transfer.evaluate(np.array([tau]))), state, strict=True
        ):
            assert got == pytest.approx(want, abs=1e-12)


def test_paper_preset_is_model_md_section_6():
    trajectory = paper_trajectory()
    assert [round(s.duration, 9) for s in trajectory.segments] == [
        5.0,
        1.0,
        round(2 * math.pi, 9),
        1.0,
        5.0,
    ]
    assert trajectory.duration == pytest.approx(12 + 2 * math.pi)
    t = np.array([0.0, 5.0, 6.0, 6.0 + math.pi / 2, 7.0 + 2 * math.pi, trajectory.duration])
    p, p_dot, _ = trajectory.evaluate(t)
    assert p == pytest.approx(
        np.array(
            [[0, 0, 0.35], [0, 0, 0.10], [0, 0.06, 0.30], [0, 0, 0.36], [0, 0, 0.10], [0, 0, 0.35]]
        ),
        abs=1e-12,
    )
    assert p_dot[0] == pytest.approx(np.zeros(3)) and p_dot[-1] == pytest.approx(
        np.zeros(3), abs=1e-15
    )
    # p, p_dot, p_ddot are continuous across every junction (transfers matched them).
    for start in trajectory.starts[1:]:
        before, after = (trajectory.evaluate(np.array([start + d])) for d in (-1e-9, 1e-9))
        for a, b, scale in zip(before, after, (1e-8, 1e-8, 1e-6), strict=True):
            assert np.abs(a - b).max() < scale


def test_after_the_end_the_last_point_is_held_at_rest():
    trajectory = paper_trajectory()
    p, p_dot, p_ddot = trajectory.evaluate(np.array([trajectory.duration + 0.5]))
    assert p[0] == pytest.approx([0, 0, 0.35]) and not p_dot.any() and not p_ddot.any()


def test_sequence_inserts_transfers_only_where_needed():
    a = hold([0, 0, 0.3], 1.0)
    b = hold([0, 0, 0.3], 2.0)
    c = hold([0.02, 0, 0.3], 1.0)
    sequence = Sequence([a, b, c], transfer_duration=0.5)
    assert [s.duration for s in sequence.segments] == [1.0, 2.0, 0.5, 1.0]


def test_a_written_trajectory_file_reads_back_whatever_its_name(tmp_path):
    """`trajectory_toml` escapes its strings: a name with quotes, a backslash and a tab
    reads back as it was (before, the file was not TOML)."""
    name = 'run "B", C:\\logs\t2'
    tables = [{"type": "line", "start": [0.0, 0.0, 0.3], "end": [0.04, 0.0, 0.3], "duration": 1.0}]
    path = tmp_path / "written.toml"
    path.write_text(trajectory_toml(tables, name, 0.5))
    loaded = trajectory_from_toml(path)
    assert loaded.name == name and loaded.transfer_duration == 0.5


def test_toml_round_trip(tmp_path):
    path = tmp_path / "traj.toml"
    path.write_text(
        """
name = "square-ish"
transfer_duration = 0.5
[[segment]]
type = "hold"
point = [0, 0, 0.3]
duration = 1.0
[[segment]]
type = "line"
start = [0, 0, 0.3]
end = [0.04, 0, 0.3]
duration = 1.0
[[segment]]
type = "circle"
center = [0, 0, 0.3]
radius = 0.04
u = [1, 0, 0]
v = [0, 1, 0]
angular_velocity = 2.0
duration = 3.14159
[[segment]]
type = "polynomial"
coefficients = [[0, 0, 0.3], [0, 0, 0.01]]
duration = 1.0
"""
    )
    trajectory = trajectory_from_toml(path)
    assert trajectory.name == "square-ish"
    assert len(trajectory.segments) == 6  # transfers into the circle and the polynomial
    p, _, _ = trajectory.evaluate(np.array([0.0, trajectory.duration]))
    assert p[0] == pytest.approx([0, 0, 0.3]) and p[1] == pytest.approx([0, 0, 0.31])


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (
            '[[segment]]\ntype = "spiral"\nduration = 1',
            r"segment\[0\]\.type = 'spiral'; valid types",
        ),
        ('[[segment]]\ntype = "hold"\nduration = 1', r"segment\[0\]\.point is missing"),
        ('[[segment]]\ntype = "hold"\npoint = [0, 0, 0.3]\nduration = -1', r"hold duration = -1 s"),
        (
            '[[segment]]\ntype = "hold"\npoint = [0, 0]\nduration = 1',
            r"hold point = \[0, 0\] must be three",
        ),
        (
            '[[segment]]\ntype = "hold"\npoint = [0, 0, 0.3]\nduration = 1\nspeed = 2',
            r"unknown key segment\[0\]\.speed",
        ),
        (
            '[[segment]]\ntype = "circle"\ncenter = [0, 0, 0.3]\nradius = 0.1\n'
            "u = [1, 0, 0]\nv = [1, 0, 0]\nangular_velocity = 1\nduration = 1",
            "must be orthonormal",
        ),
        ("speed = 3", "unknown key speed"),
        ("", "no \\[\\[segment\\]\\] tables"),
    ],
)
def test_bad_trajectory_files_name_the_problem(tmp_path, body, message):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ParameterError, match=message) as info:
        trajectory_from_toml(path)
    assert str(path) in str(info.value)


class _Own:
    """A user's own trajectory class, with one mistake (``kind``)."""

    name, duration = "mine", 1.0

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def evaluate(self, t):
        n = len(t)
        p = {"(N, 2)": np.zeros((n, 2)), "(3, N)": np.zeros((3, n)),
             "N - 1 rows": np.tile([0.0, 0.0, 0.3], (n - 1, 1))}.get(self.kind)  # fmt: skip
        if p is None:
            p = np.tile([0.0, 0.0, 0.3], (n, 1))
            p[t > 0.5] = np.nan  # "NaN rows": after half its duration
        return p, np.zeros_like(p), np.zeros_like(p)


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("(N, 2)", r"gave p of shape \(4, 2\) \(float64\); it must be \(4, 3\) real numbers"),
        ("(3, N)", r"gave p of shape \(3, 4\)"),
        ("N - 1 rows", r"gave p of shape \(3, 3\)"),
        ("NaN rows", r"gave p = \[nan nan nan\] m at t = 0.6667 s"),
    ],
)
def test_a_users_own_trajectory_is_held_to_the_protocol(kind, message):
    """Named as the trajectory's mistake, not as a point outside the workspace or a NumPy
    broadcasting error, when the settings are made."""
    from maryland import Controller, InputError, PIDGains, RunSettings

    with pytest.raises(
        InputError, match=r"trajectory 'mine': evaluate\(t\) for 4 times " + message
    ):
        RunSettings(_Own(kind), Controller(PIDGains(10.0, 16.8, 10.0)))


def test_a_complex_point_or_a_duration_as_text_is_named(maryland):
    from maryland import Controller, InputError, PIDGains, RunSettings

    with pytest.raises(InputError, match=r"p = .* is complex: give real numbers"):
        maryland.ik(np.array([0.0, 0.0, 0.3 + 1e-3j]))
    with pytest.raises(ParameterError, match=r"duration = '5' s must be a positive finite"):
        RunSettings(paper_trajectory(), Controller(PIDGains(10.0, 16.8, 10.0)), duration="5")
