"""The paper's single-link model and LQR-PID tuning: CONVENTIONS.md check values, known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maryland import ParameterError
from maryland.runtime.sim.design.single_link import (
    PIDGains,
    SingleLinkModel,
    error_state_space_many,
    lqr_pid,
    lqr_pid_many,
)


def test_model_md_check_values(maryland_params):
    model = SingleLinkModel.from_params(maryland_params)
    assert model.alpha == pytest.approx(0.019576, abs=5e-7)
    assert model.beta == pytest.approx(0.79669, abs=5e-6)
    assert model.omega_n == pytest.approx(5.3644, abs=5e-5)
    assert model.zeta == 0.0
    tuning = lqr_pid(model)
    gains = tuning.gains
    assert (gains.K_i, gains.K_p, gains.K_d) == pytest.approx((10.000, 16.780, 10.033), abs=5e-4)
    poles = sorted(tuning.poles, key=lambda z: z.real)
    assert poles[0] == pytest.approx(-505.66, abs=5e-3)
    assert sorted([poles[1], poles[2]], key=lambda z: z.imag) == pytest.approx(
        [-0.8666 - 0.4992j, -0.8666 + 0.4992j], abs=5e-4
    )
    assert all(p.real < 0 for p in tuning.poles)


@pytest.mark.parametrize(
    ("Q", "R", "c_d"),
    [((1, 1, 1), 0.01, 0.0), ((4, 2, 0.5), 0.1, 0.0), ((100, 1, 1), 1.0, 0.02)],
)  # fmt: skip
def test_the_closed_loop_poles_satisfy_chang_letovs_identity(maryland_params, Q, R, c_d):
    """The project's LQR-PID against a known answer that needs no Riccati solver: for the
    error model x' = A x + B u with open-loop polynomial D_o(s) = s (s^2 + 2 zeta w s + w^2)
    and x = (int e, e, e_dot) reached from u by -g (1, s, s^2) / D_o(s), g = K_m / alpha,
    the optimal closed loop's polynomial D_c satisfies (Chang-Letov's root locus)
    D_c(s) D_c(-s) = D_o(s) D_o(-s) + g^2 (Q1 - Q2 s^2 + Q3 s^4) / R,
    and its roots are the stable half of that polynomial's."""
    model = SingleLinkModel.from_params(maryland_params, c_d=c_d)
    gains = lqr_pid(model, Q=Q, R=R).gains
    w, zeta, g = model.omega_n, model.zeta, model.motor_constant / model.alpha
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(w**2), -2 * zeta * w]])
    B = np.array([[0.0], [0.0], [-g]])
    poles = np.linalg.eigvals(A + B @ np.array([[gains.K_i, gains.K_p, gains.K_d]]))  # u = -K x
    closed = np.real(np.poly(poles))  # s^3 + ..., highest power first
    mirrored = closed * np.array([-1.0, 1.0, -1.0, 1.0])  # D_c(-s)
    open_loop = np.array([1.0, 2 * zeta * w, w**2, 0.0])
    weights = g**2 / R * np.array([Q[2], 0.0, -Q[1], 0.0, Q[0]])
    right = np.polymul(open_loop, open_loop * np.array([-1.0, 1.0, -1.0, 1.0]))
    right = np.polyadd(right, weights)
    left = np.polymul(closed, mirrored)
    np.testing.assert_allclose(left, right, rtol=1e-9, atol=1e-9 * np.abs(right).max())
    assert all(p.real < 0 for p in poles)


@pytest.mark.parametrize(("Q", "R"), [((1, 1, 1), 0.01), ((4, 2, 0.5), 0.1), ((100, 1, 1), 1.0)])
def test_integral_gain_is_sqrt_q1_over_r(maryland_params, Q, R):
    """A's first column is zero, so the (1,1) Riccati entry gives K_i = sqrt(Q1 / R)."""
    tuning = lqr_pid(SingleLinkModel.from_params(maryland_params), Q=Q, R=R)
    assert tuning.gains.K_i == pytest.approx(math.sqrt(Q[0] / R), rel=1e-9)
    assert all(p.real < 0 for p in tuning.poles)


def test_damping_enters_zeta(maryland_params):
    model = SingleLinkModel.from_params(maryland_params, c_d=0.01)
    assert model.zeta == pytest.approx(0.01 / (2 * model.alpha * model.omega_n))
    A, _ = model.error_state_space()
    assert A[2, 2] == pytest.approx(-0.01 / model.alpha)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"Q": (1, -1, 1)}, "positive semi-definite"),
        ({"Q": (1, 1)}, "must be 3 finite numbers"),
        ({"Q": (1, math.nan, 1)}, "must be 3 finite numbers"),
        ({"R": 0.0}, r"R = 0 \(weight\) must be a positive"),
        ({"R": -1.0}, r"R = -1 "),
    ],
)
def test_bad_weights_are_refused(maryland_params, kwargs, message):
    with pytest.raises(ParameterError, match=message):
        lqr_pid(SingleLinkModel.from_params(maryland_params), **kwargs)


@pytest.mark.parametrize("bad", [(-1.0, 1.0, 1.0), (1.0, math.nan, 1.0), (1.0, 1.0, math.inf)])
def test_bad_gains_are_refused(bad):
    with pytest.raises(ParameterError, match="must be a finite number >= 0"):
        PIDGains(*bad)


def test_the_batched_design_is_python_controls_at_many_models_and_weights(maryland_params):
    """lqr_pid_many against lqr_pid (python-control) over masses, motors, damping and
    weights spanning the tuner's box: within python-control's own accuracy (its Riccati
    residual is 1e-11 relative for the extreme weights), and to round-off for the paper's."""
    rng = np.random.default_rng(3)
    count = 40
    models = [
        SingleLinkModel.from_params(
            maryland_params.replace(m_p=rng.uniform(0.3, 0.6), m_a=rng.uniform(0.1, 0.3)),
            c_d=rng.uniform(0.0, 0.05),
            motor_constant=rng.uniform(0.5, 1.5),
        )
        for _ in range(count)
    ]
    Q = 10.0 ** rng.uniform(-2, 4, size=(count, 3))
    R = 10.0 ** rng.uniform(-3, 0, size=count)
    expected = np.array(
        [lqr_pid(m, Q=q, R=r).gains.as_array() for m, q, r in zip(models, Q, R, strict=True)]
    )
    A, B = error_state_space_many(
        *(
            np.array([getattr(m, name) for m in models])
            for name in ("alpha", "beta", "c_d", "motor_constant")
        )
    )
    got = lqr_pid_many(A, B, Q, R)
    assert got == pytest.approx(expected, rel=1e-9)
    paper = lqr_pid_many(
        *error_state_space_many(models[0].alpha, models[0].beta, 0.0, 0.99),
        np.ones((1, 3)),
        np.array([0.01]),
    )
    reference = lqr_pid(
        SingleLinkModel(models[0].alpha, models[0].beta, 0.0, 0.99)
    ).gains.as_array()
    assert paper[0] == pytest.approx(reference, rel=1e-13)
