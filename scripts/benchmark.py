"""Benchmark the generated model: prints the machine, then medians and ratios.

Run: ``python scripts/benchmark.py`` (about a minute). All figures of one run
are measured in that run, so the ratios compare like with like; README quotes
a run of this script. Timings are medians over repeats; the machine is noisy.

Measured:
1. ns per point of ``ik``, ``inverse_dynamics``, ``forward_dynamics`` inside
   the compiled map (1e5 points), raw (the generated ``<name>_map`` through
   ``Function.buffer()``) and through ``Robot`` (N, 3) arrays;
2. us per single call from Python (``Robot`` methods);
3. the same expressions through SymPy ``lambdify`` (NumPy, vectorised and per
   call) and through CasADi's plain ``f(*args)`` call, as ratios;
4. baked (constant-folded) vs generic, and CasADi VM vs compiled;
5. ``maryland generate`` from scratch (derivation + codegen) and the C compile.
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from maryland import Params, Robot
from maryland.derive import model, symbols
from maryland.runtime.model import baked, compiled
from maryland.runtime.model.fastcall import BufferedFunction
from maryland.runtime.model.manifest import C_SOURCE
from maryland.runtime.sim.execution import whole_run_c

POINTS = 100_000
REPEATS = 11


def median_time(function, number: int, repeats: int = REPEATS) -> float:
    """Median seconds per call of ``function`` over ``repeats`` runs of ``number`` calls.

    One untimed run first: caches, branch predictors and CPU clocks settle.
    """
    timeit.timeit(function, number=number)
    return statistics.median(timeit.repeat(function, number=number, repeat=repeats)) / number


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    compiler = compiled.find_compiler()
    compiler_id = compiled._compiler_identity(compiler) if compiler else "none"
    lanes = whole_run_c.batch_lanes()
    levels = ", ".join(sorted(whole_run_c.cpu_levels())) or "baseline x86-64 or other"
    return (
        f"machine: {cpu}, {os.cpu_count()} cores ({levels}), {platform.system()} "
        f"{platform.release()}\n"
        f"python {platform.python_version()}, numpy {np.__version__}, casadi {ca.__version__}, "
        f"sympy {sp.__version__}, compiler: {compiler_id}\n"
        f"model flags {' '.join(compiled.CFLAGS)}; whole-run C on {lanes} lanes: "
        f"{' '.join(whole_run_c.build_flags(lanes, whole_run_c.libmvec_usable(lanes)))}"
    )


def states(count: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "p": rng.uniform([-0.08, -0.08, 0.18], [0.08, 0.08, 0.42], size=(count, 3)),
        "p_dot": rng.normal(0, 0.3, size=(count, 3)),
        "p_ddot": rng.normal(0, 2.0, size=(count, 3)),
        "tau": rng.normal(0, 1.0, size=(count, 3)),
        "f_ext": np.zeros((count, 3)),
    }


def raw_map_ns_per_point(robot: Robot, name: str, s: dict[str, np.ndarray]) -> float:
    """The generated map alone: fill the 256-point buffers once, time the trigger."""
    function = robot.model.functions[f"{name}_map"]
    size = robot.model.manifest.batch_size
    call = BufferedFunction(function, points=size, bound={"params": robot.params.vector()})
    for key in function.name_in():
        if key != "params":
            call.inputs[key][:] = s[key][:size]
    calls = POINTS // size
    return median_time(call, calls) / size * 1e9


ARGS = {
    "ik": ("p",),
    "inverse_dynamics": ("p", "p_dot", "p_ddot", "f_ext"),
    "forward_dynamics": ("p", "p_dot", "tau", "f_ext"),
}


def robot_ns_per_point(robot: Robot, name: str, s: dict[str, np.ndarray]) -> float:
    method = getattr(robot, name)
    args = [s[key] for key in ARGS[name]]
    return median_time(lambda: method(*args), 1, repeats=5) / POINTS * 1e9


def single_call_us(robot: Robot, name: str, s: dict[str, np.ndarray]) -> float:
    method = getattr(robot, name)
    args = [s[key][0].copy() for key in ARGS[name]]
    return median_time(lambda: method(*args), 20_000) * 1e6


def casadi_plain_call_us(robot: Robot, name: str, s: dict[str, np.ndarray]) -> float:
    function = robot.model.functions[name]
    args = [s[key][0] for key in ARGS[name]] + [robot.params.vector()]
    return median_time(lambda: function(*args), 2_000) * 1e6


class LambdifiedModel:
    """forward_dynamics through SymPy lambdify (NumPy): how most users would write it.

    The derivation's pieces are lambdified; IK, J and the KKT solve are NumPy.
    Works on one point (arrays (3,)) or on N points at once (arrays (N, 3)).
    """

    def __init__(self) -> None:
        d = model.derive()
        q_args = (list(symbols.q), list(symbols.q_dot), list(symbols.params))
        self.theta1 = sp.lambdify(
            (list(symbols.p), list(symbols.params)), [limb.theta1 for limb in d.ik]
        )
        # Flattened entry lists: NumPy's printer cannot build one array from a
        # matrix whose entries mix scalars and arrays.
        self.shapes = {}
        self.pieces = {}
        for name, matrix in (
            ("M", d.eom.mass_matrix),
            ("bias", d.eom.bias),
            ("Gq", d.eom.constraint_jacobian),
            ("gamma", d.eom.constraint_bias),
        ):
            self.shapes[name] = matrix.shape
            plain = matrix.xreplace(d.eom.intermediates)  # in q only, as a user would write
            self.pieces[name] = sp.lambdify(q_args, list(plain))

    def _evaluate(self, name: str, q, q_dot, params, count: int) -> np.ndarray:
        """Lambdified matrix ``name`` at ``count`` points, shape (count, rows, cols)."""
        entries = self.pieces[name](q, q_dot, params)
        flat = np.array([np.broadcast_to(np.asarray(x, dtype=float), (count,)) for x in entries])
        return flat.T.reshape(count, *self.shapes[name])

    def forward_dynamics(self, p, p_dot, tau, params) -> np.ndarray:
        p, p_dot, tau = (np.atleast_2d(x) for x in (p, p_dot, tau))
        count = p.shape[0]
        theta1 = np.array([np.broadcast_to(x, (count,)) for x in self.theta1(p.T, params)]).T
        q = np.hstack([p, theta1]).T
        Gq = self._evaluate("Gq", q, np.zeros((6, count)), params, count)
        J = -np.linalg.solve(Gq[:, :, 3:], Gq[:, :, :3])
        q_dot = np.hstack([p_dot, np.einsum("nij,nj->ni", J, p_dot)]).T
        M = self._evaluate("M", q, q_dot, params, count)
        bias = self._evaluate("bias", q, q_dot, params, count)[:, :, 0]
        gamma = self._evaluate("gamma", q, q_dot, params, count)[:, :, 0]
        kkt = np.zeros((count, 9, 9))
        kkt[:, :6, :6], kkt[:, :6, 6:], kkt[:, 6:, :6] = M, np.swapaxes(Gq, 1, 2), Gq
        rhs = np.hstack([np.hstack([np.zeros((count, 3)), tau]) - bias, -gamma])
        return np.linalg.solve(kkt, rhs[..., None])[:, :3, 0]


def generation_seconds() -> tuple[float, float]:
    """(derivation + codegen into a temp folder, C compile into a temp cache), seconds."""
    with tempfile.TemporaryDirectory() as scratch:
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "maryland.runtime.cli", "generate", "--out", scratch],
            check=True, capture_output=True,
        )  # fmt: skip
        generate = time.perf_counter() - start
        start = time.perf_counter()
        compiled.compile_source(Path(scratch) / C_SOURCE, Path(scratch) / "lib.so")
        return generate, time.perf_counter() - start


def main() -> None:
    print(machine())
    params = Params.preset("maryland")
    robot = Robot(params, backend="compiled")
    s = states(POINTS)
    for name in ARGS:  # a discarded pass: the first seconds of load run slower here
        raw_map_ns_per_point(robot, name, s)
    print(f"\n1. compiled map over {POINTS:.0e} points, ns per point (median of {REPEATS})")
    print(f"   {'function':<18} {'raw map':>10} {'Robot (N,3)':>12}")
    raw = {}
    for name in ARGS:
        raw[name] = raw_map_ns_per_point(robot, name, s)
        print(f"   {name:<18} {raw[name]:>10.0f} {robot_ns_per_point(robot, name, s):>12.0f}")

    print("\n2. one call from Python, us (median)")
    plain = {}
    single = {}
    for name in ARGS:
        single[name] = single_call_us(robot, name, s)
        plain[name] = casadi_plain_call_us(robot, name, s)
        print(
            f"   {name:<18} Robot {single[name]:6.2f}   CasADi f(*args) {plain[name]:6.1f}"
            f"   ratio {plain[name] / single[name]:5.1f}x"
        )

    print("\n3. forward_dynamics through SymPy lambdify (NumPy), same run")
    lam = LambdifiedModel()
    vector = params.vector()
    reference = robot.forward_dynamics(s["p"][:1000], s["p_dot"][:1000], s["tau"][:1000])
    check = lam.forward_dynamics(s["p"][:1000], s["p_dot"][:1000], s["tau"][:1000], vector)
    error = np.abs(check - reference).max()
    vectorised = median_time(
        lambda: lam.forward_dynamics(s["p"], s["p_dot"], s["tau"], vector), 1, repeats=3
    )
    one = [s[k][0] for k in ("p", "p_dot", "tau")]
    per_call = median_time(lambda: lam.forward_dynamics(*one, vector), 500)
    print(f"   (agrees with the compiled model to {error:.1e} m/s^2)")
    print(
        f"   vectorised over {POINTS:.0e} points: {vectorised / POINTS * 1e9:8.0f} ns per point, "
        f"{vectorised / POINTS * 1e9 / raw['forward_dynamics']:5.0f}x the compiled map"
    )
    print(
        f"   one call:                  {per_call * 1e6:8.1f} us,          "
        f"{per_call * 1e6 / single['forward_dynamics']:5.0f}x Robot.forward_dynamics"
    )

    print("\n4. variants, forward_dynamics")
    baked.build(params)
    baked_robot = Robot(params, backend="baked")
    vm_robot = Robot(params, backend="casadi-vm")
    baked_map = raw_map_ns_per_point(baked_robot, "forward_dynamics", s)
    baked_single = single_call_us(baked_robot, "forward_dynamics", s)
    vm_single = single_call_us(vm_robot, "forward_dynamics", s)
    vm_map = raw_map_ns_per_point(vm_robot, "forward_dynamics", s)
    generic_map = raw_map_ns_per_point(robot, "forward_dynamics", s)
    print(
        f"   baked:   map {baked_map:6.0f} ns/point ({generic_map / baked_map:4.2f}x generic "
        f"{generic_map:.0f}), one call {baked_single:5.2f} us"
    )
    print(
        f"   CasADi VM: map {vm_map:6.0f} ns/point ({vm_map / generic_map:5.1f}x slower), "
        f"one call {vm_single:5.2f} us ({vm_single / single['forward_dynamics']:4.1f}x slower)"
    )

    print("\n5. regeneration from scratch")
    generate, compile_time = generation_seconds()
    print(
        f"   maryland generate: {generate:5.1f} s, C compile: {compile_time:5.1f} s, "
        f"total {generate + compile_time:5.1f} s"
    )


if __name__ == "__main__":
    main()
