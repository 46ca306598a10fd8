"""The project's own exp, sin, cos and atan2 (runtime/model/templates/own_maths.c.in).

Against long double (NumPy's, the x87's 64-bit significand: its own error is 2^-11
of a double's ulp), in ulps of the double result, on seeded points where the runs use
them (friction's exponents within +-40, angles within a few radians) and far past:
exp within 1 ulp, sin and cos within 1 ulp, atan2 within 1.5 ulp. The special values
as C's (signed zeros, NaN, overflow). And the reason they exist: the scalar text (the
C export's and the one-lane build's) and the 2-, 4- and 8-lane builds (GCC vectors,
without instruction-set flags; 4 and 8 lanes for x86-64-v3, the 8 split into 256-bit
halves as an AVX2 CPU runs them, on any CPU that has it; 8 for x86-64-v4 where the CPU
has AVX-512) compute the same bits.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from helpers import compile_shared
from maryland.derive import run_c
from maryland.runtime.model.c_printer import SCALAR_MACROS
from maryland.runtime.sim.execution.whole_run_c import cpu_levels

#: out[point][k] = (exp(a), sin(a), cos(a), atan2(a, b))[k], W points a pass.
_HARNESS = r"""
void own_maths(long n, const double *a, const double *b, double *out) {
  for (long i = 0; i < n; i += W) { /* memcpy: NumPy's arrays are not a vector's alignment */
    T x, y, r[4];
    memcpy(&x, a + i, sizeof x);
    memcpy(&y, b + i, sizeof y);
    r[0] = exp_own_(x), r[1] = sin_own_(x), r[2] = cos_own_(x), r[3] = atan2_own_(x, y);
    memcpy(out + 4 * i, r, sizeof r);
  }
}
"""
_SCALAR = "#include <math.h>\n" + SCALAR_MACROS + "#define W 1\n" + _HARNESS
LIMITS = {"exp": 1.0, "sin": 1.0, "cos": 1.0, "atan2": 1.5}
N = 40_000


def _evaluate(library, a: np.ndarray, b: np.ndarray, lanes: int) -> np.ndarray:
    """(len(a), 4): exp(a), sin(a), cos(a), atan2(a, b) from ``library``."""
    n = len(a)
    out = np.empty(4 * n)
    pointer = ctypes.POINTER(ctypes.c_double)
    library.own_maths(
        ctypes.c_long(n), *(np.ascontiguousarray(v).ctypes.data_as(pointer) for v in (a, b)),
        out.ctypes.data_as(pointer),
    )  # fmt: skip
    return out.reshape(n // lanes, 4, lanes).transpose(0, 2, 1).reshape(n, 4)


@pytest.fixture(scope="module")
def scalar(tmp_path_factory):
    folder = tmp_path_factory.mktemp("own_maths")
    return compile_shared(_SCALAR, folder, ["-std=c99", "-Wall", "-Wextra", "-Werror"], "scalar")


def _points(low: float, high: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.uniform(low, high, N)
    b = rng.uniform(low, high, N) * np.where(rng.random(N) < 0.3, 1e-3, 1.0)
    return a, b


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """|got - want| in units of the last place of ``want`` rounded to double."""
    nearest = want.astype(np.float64)
    error = np.abs(got.astype(np.longdouble) - want).astype(np.float64)
    return error / np.spacing(np.abs(nearest))


@pytest.mark.parametrize(
    ("low", "high"), [(-1.0, 1.0), (-4.0, 4.0), (-40.0, 40.0), (-700.0, 700.0)]
)
def test_within_their_error_bounds(scalar, low, high):
    a, b = _points(low, high, seed=int(high))
    got = _evaluate(scalar, a, b, 1)
    al, bl = a.astype(np.longdouble), b.astype(np.longdouble)
    want = {"exp": np.exp(al), "sin": np.sin(al), "cos": np.cos(al), "atan2": np.arctan2(al, bl)}
    for k, (name, reference) in enumerate(want.items()):
        worst = _ulps(got[:, k], reference).max()
        assert worst <= LIMITS[name], f"{name} on [{low}, {high}]: {worst:.3f} ulp"


def test_special_values_as_c_gives_them(scalar):
    zero, nan, inf = 0.0, np.nan, np.inf
    a = np.array([zero, -zero, zero, -zero, 1.0, -1.0, zero, -zero, nan, 1.0, 40.0, -40.0,
                  710.0, -709.0, np.pi, -np.pi / 2, 1e-300])  # fmt: skip
    b = np.array([zero, zero, -zero, -zero, zero, -zero, -1.0, -1.0, 1.0, nan, 1.0, 1.0,
                  1.0, 1.0, 1.0, 1.0, 1.0])  # fmt: skip
    got = _evaluate(scalar, a, b, 1)
    want_atan2 = np.arctan2(a, b)
    np.testing.assert_array_equal(np.signbit(got[:8, 3]), np.signbit(want_atan2[:8]))
    np.testing.assert_array_equal(got[:8, 3], want_atan2[:8])
    assert np.isnan(got[8]).all() and np.isnan(got[9, 3])
    # the friction's clamped exponents (+-40)
    assert _ulps(got[10:12, 0], np.exp(a[10:12].astype(np.longdouble))).max() <= LIMITS["exp"]
    assert got[12, 0] == inf and got[13, 0] == 0.0
    assert abs(got[14, 1]) < 2e-16 and got[15, 2] < 1e-16 and got[16, 1] == 1e-300


def _lane_builds():
    levels = cpu_levels()
    builds = [(lanes, ()) for lanes in (2, 4, 8)]
    if "x86-64-v3" in levels:  # (8 lanes: GCC splits them into 256-bit halves, AVX-512 or not)
        builds += [(lanes, ("-march=x86-64-v3", "-ffp-contract=off")) for lanes in (4, 8)]
    if "x86-64-v4" in levels:
        builds += [(8, ("-march=x86-64-v4", "-mprefer-vector-width=512", "-ffp-contract=off"))]
    return builds


@pytest.mark.parametrize(("lanes", "flags"), _lane_builds(), ids=lambda v: str(v))
def test_every_lane_build_gives_the_scalar_texts_bits(scalar, tmp_path, lanes, flags):
    a, b = _points(-6.0, 6.0, seed=7)
    source = run_c.macros() + _HARNESS
    defines = [f"-DMARYLAND_LANES={lanes}", "-DMARYLAND_LIBMVEC=0", "-DMARYLAND_SHARED_MVEC=0"]
    library = compile_shared(source, tmp_path, [*defines, *flags], f"lanes{lanes}")
    np.testing.assert_array_equal(_evaluate(library, a, b, lanes), _evaluate(scalar, a, b, 1))
