"""The whole-run C printer (derive/run_c.py) against CasADi on small graphs and on the step.

The printed point maps (the lanes version, and the one-parameter-set version that
puts W points in the lanes) are compiled for W = 1 (libm, and libmvec's packed
calls where the CPU has AVX2), 2, 4 and 8 lanes (libm lane by lane, and
libmvec where the CPU runs it) and evaluated against CasADi's VM on seeded
points, every operation the printer knows among them. Tolerance 1e-14
relative: libmvec's sin, cos and atan2 are within 4 ulp of libm's.
"""

from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np
import pytest

from helpers import compile_shared
from maryland.derive import run_c
from maryland.runtime.loop.graph import build_step
from maryland.runtime.loop.structure import LoopStructure
from maryland.runtime.sim.execution.whole_run_c import cpu_levels

LEVELS = cpu_levels()
BUILDS = [
    (lanes, libmvec)
    for lanes in (1, 2, 4, 8)
    for libmvec in (False, True)
    if not libmvec or ("x86-64-v4" if lanes == 8 else "x86-64-v3") in LEVELS
]


def _every_operation() -> ca.Function:
    """(point (4), params (2)) -> out: every operation the printer knows, some twice."""
    x = ca.SX.sym("x", 4)
    p = ca.SX.sym("p", 2)
    a, b, c, d = ca.vertsplit(x)
    k, m = ca.vertsplit(p)
    outputs = [
        a + b, a - b, a * b, a / b, c / b, d / b,  # b divides three times: one reciprocal
        a / 3.0, ca.sqrt(ca.fabs(a) + 1.0), ca.fabs(c), -d, a**2, 2 * b,
        ca.sin(a), ca.cos(b), ca.sin(c), ca.atan2(a, b), ca.atan2(c, d), ca.atan2(-a, k),
        ca.fmin(a, b), ca.fmax(c, m), ca.if_else(a < b, c, 0.0), ca.if_else(a <= k, d, 0.0),
        ca.logic_and(a > 0, b > 0), ca.logic_or(a > 0, b < 0), ca.logic_not(c > 0),
        a == b, a != b,
    ]  # fmt: skip
    return ca.Function("every_operation", [x, p], [ca.vertcat(*outputs)], ["x", "p"], ["out"])


def _flags(lanes: int, libmvec: bool) -> list[str]:
    level = "x86-64-v4" if lanes == 8 and "x86-64-v4" in LEVELS else "x86-64-v3"
    isa = [f"-march={level}"] if level in LEVELS else []
    return [
        *isa,
        "-fno-math-errno",
        f"-DMARYLAND_LANES={lanes}",
        f"-DMARYLAND_LIBMVEC={int(libmvec)}",
    ]


@pytest.mark.parametrize(("lanes", "libmvec"), BUILDS)
def test_printed_point_map_matches_casadi(tmp_path, lanes, libmvec):
    function = _every_operation()
    source = run_c.render([], [(function, None)], "/* test */\n")
    library = compile_shared(
        source, tmp_path, _flags(lanes, libmvec) + (["-lmvec"] if libmvec else []), "ops"
    )
    rng = np.random.default_rng(lanes)
    points = rng.uniform(-2, 2, size=(50, 4))
    points[:5, 1] = points[:5, 0]  # equal pairs for ==, <=, fmin
    params = rng.uniform(-1, 1, size=(lanes, 2))
    out = np.empty((50, function.nnz_out(0), lanes))
    first_bad = np.empty(lanes, dtype=np.int64)
    double_p, long_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_long)
    call = library.maryland_points_every_operation
    call.argtypes = [ctypes.c_long, double_p, double_p, double_p, long_p]
    lane_params = np.ascontiguousarray(params.T)
    call(50, points.ctypes.data_as(double_p), lane_params.ctypes.data_as(double_p),
         out.ctypes.data_as(double_p), first_bad.ctypes.data_as(long_p))  # fmt: skip
    assert (first_bad == -1).all()  # every output finite, nothing bounded
    for lane in range(lanes):
        expected = np.array(function.map(50)(points.T, params[lane])).T
        assert out[:, :, lane] == pytest.approx(expected, rel=1e-14, abs=1e-15)


def test_unknown_operations_are_named():
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="OP_LOG"):
        run_c.read_graph(ca.Function("f", [x], [ca.log(x)]))
    with pytest.raises(TypeError, match="not an SX function"):
        y = ca.MX.sym("y")
        run_c.read_graph(ca.Function("g", [y], [y * 2]))


def test_the_step_shares_reciprocals_and_packs_its_calls():
    """The paper's step (the ideal robot's): 317 divisions become about 70, the limbs'
    atan2 go in threes."""
    step = build_step(LoopStructure("continuous", False, ideal=True))
    program = run_c.read_graph(step)
    divisions = sum(1 for i in program if i.op == ca.OP_DIV)
    body = run_c.step_body(program, ("x", "u", "p", "c"), ("x_next", "y"))
    assert divisions > 300 and body.count(" / ") < 80
    assert body.count("ATAN2_X3(") == 4 and "ATAN2(" not in body.replace("ATAN2_X3(", "")


@pytest.mark.parametrize(("lanes", "libmvec"), BUILDS)
def test_points_along_give_each_point_what_the_lanes_version_gives(tmp_path, lanes, libmvec):
    """One parameter set with W points a call (entry-major points at a stride, a tail of
    spare lanes, a strided copy of the first outputs): bit for bit the parameter-set lanes'
    numbers, and the same first point out of bounds."""
    function = _every_operation()
    bounded = slice(0, 1)  # a + b within [-1, 1]
    source = run_c.render([], [(function, bounded)], "/* test */\n")
    library = compile_shared(
        source, tmp_path, _flags(lanes, libmvec) + (["-lmvec"] if libmvec else []), "along"
    )
    rng = np.random.default_rng(10 + lanes)
    n, width = 2 * lanes + 3, function.nnz_out(0)  # a last call with spare lanes
    points = rng.uniform(-0.4, 0.4, size=(n, 4))
    points[n - 4, :2] = 0.8  # the first point out of bounds
    params = rng.uniform(-1, 1, size=2)
    double_p, long_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_long)
    lanes_call = library.maryland_points_every_operation
    lanes_call.argtypes = [ctypes.c_long, double_p, double_p, double_p, long_p]
    expected = np.empty((n, width, lanes))
    expected_bad = np.empty(lanes, dtype=np.int64)
    lane_params = np.ascontiguousarray(np.repeat(params[:, None], lanes, axis=1))
    lanes_call(n, points.ctypes.data_as(double_p), lane_params.ctypes.data_as(double_p),
               expected.ctypes.data_as(double_p), expected_bad.ctypes.data_as(long_p))  # fmt: skip
    wider = np.full((4, n + 5), np.nan)  # the points as columns 2 .. n + 1 of a wider array
    wider[:, 2 : n + 2] = points.T
    out = np.empty((n, width))
    rows = np.full((n, 10), -1.0)  # its columns 3 .. 6 get each point's first 4 outputs
    first_bad = np.empty(1, dtype=np.int64)
    along = library.maryland_points_every_operation_along
    along.argtypes = [ctypes.c_long, double_p, ctypes.c_long, double_p, double_p, double_p,
                      ctypes.c_long, ctypes.c_long, long_p]  # fmt: skip
    along(n, wider[:, 2:].ctypes.data_as(double_p), wider.shape[1],
          params.ctypes.data_as(double_p), out.ctypes.data_as(double_p),
          rows[:, 3:].ctypes.data_as(double_p), rows.shape[1], 4,
          first_bad.ctypes.data_as(long_p))  # fmt: skip
    assert np.array_equal(out, expected[:, :, 0])
    assert first_bad[0] == expected_bad[0] == n - 4
    assert np.array_equal(rows[:, 3:7], out[:, :4])
    assert (rows[:, :3] == -1).all() and (rows[:, 7:] == -1).all()
    rows[:] = -1.0  # the outputs not kept (out NULL): the copies and the bad point alone
    along(n, wider[:, 2:].ctypes.data_as(double_p), wider.shape[1],
          params.ctypes.data_as(double_p), None, rows[:, 3:].ctypes.data_as(double_p),
          rows.shape[1], 4, first_bad.ctypes.data_as(long_p))  # fmt: skip
    assert np.array_equal(rows[:, 3:7], out[:, :4]) and first_bad[0] == n - 4
