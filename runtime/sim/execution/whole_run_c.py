"""The generated whole-run C (``generated/maryland_run.c``), compiled for this CPU and called.

The file holds, per loop structure, a function that runs W lanes (W runs in
lockstep) through a whole run with the metrics accumulated in C
(`derive/run_c.py` writes it). Here it is compiled into the per-user cache
like the model, once per lane count:

======  ==================================  ==============================
W       needs                               flags
======  ==================================  ==============================
8       AVX-512 (x86-64-v4) and libmvec     ``-march=x86-64-v4``, 512-bit
4       AVX2 and FMA (x86-64-v3), libmvec   ``-march=x86-64-v3``
1       nothing (AVX2 + libmvec: packed     ``-march=x86-64-v3`` where the
        sin/cos/atan2 calls)                CPU has it
======  ==================================  ==============================

`batch_lanes` is the widest this CPU runs (``$MARYLAND_LANES`` = 1, 2, 4 or 8
overrides it); single runs use W = 1, since a lane-wide call costs the time
of W runs, but their reference's point map runs in the widest build with W
points a call (`RunLibrary.points_along`), the numbers a batch gets. Where
libmvec (glibc >= 2.35) or the vector build is missing, the scalar build is
used with one warning; where no build works, the caller falls back to
CasADi's path. The functions are called through ctypes, which releases the
GIL, so threads run lane groups on all cores.
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...loop.graph import REFERENCE_MAPS, reference_map_name
from ...loop.metrics import RUN_COLUMNS
from ...loop.structure import (
    ENVIRONMENT_CONSTANTS,
    ENVIRONMENT_FUNCTION,
    ENVIRONMENT_OBSERVED,
    ENVIRONMENT_STATE,
    FEEDFORWARD_REFERENCE,
    LOOP_STRUCTURES,
    OUTPUTS,
    REFERENCE,
    LoopStructure,
)
from ...model import compiled
from ...model.manifest import RUN_SOURCE, Manifest, load_manifest
from ...model.params import PARAM_NAMES
from ..setup.settings import checked_seed

#: Flags of every build: errno-free maths (sqrt inlines and vectorises),
#: contraction of a * b + c into FMA where the CPU has it, and scheduling that
#: minds register pressure (the step is one block of ~3000 operations, which the
#: default scheduler spills; scripts/benchmark_batch.py measures the builds).
BASE_FLAGS = (
    "-O3", "-fPIC", "-shared", "-fno-math-errno", "-ffp-contract=fast", "-fschedule-insns",
    "-fsched-pressure",
)  # fmt: skip
#: Instruction-set flags per x86-64 level.
LEVEL_FLAGS = {
    "x86-64-v4": ("-march=x86-64-v4", "-mprefer-vector-width=512"),
    "x86-64-v3": ("-march=x86-64-v3",),
}
#: /proc/cpuinfo flags each level needs (the compiler's definition of the level).
LEVEL_CPU_FLAGS = {
    "x86-64-v3": {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "movbe", "xsave"},
    "x86-64-v4": {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"},
}
LANE_COUNTS = (1, 2, 4, 8)
#: The point maps of the file and their outputs (`...loop.graph.build_reference`).
POINT_MAPS = {
    reference_map_name(feedforward, friction): FEEDFORWARD_REFERENCE if feedforward else REFERENCE
    for feedforward, friction in REFERENCE_MAPS
}
LIBRARY_NAME = "libmaryland_run.so"
_DOUBLE_P, _LONG_P = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_long)
_SEEDS_P = ctypes.POINTER(ctypes.c_longlong)
#: The key of the library's noise draws (`RunLibrary.noise_draws`).
_NOISE_DRAWS = "noise_draws"
_ITEM = np.dtype(np.float64).itemsize


class RunBuildWarning(RuntimeWarning):
    """The vector build of the whole-run C is not available here: slower, same results."""


def cpu_levels() -> set[str]:
    """The x86-64 levels this CPU has (empty off x86-64 Linux)."""
    if platform.machine() not in ("x86_64", "AMD64"):
        return set()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    flags = next(
        (
            set(line.split(":", 1)[1].split())
            for line in text.splitlines()
            if line.startswith("flags")
        ),
        set(),
    )
    levels = set()
    if LEVEL_CPU_FLAGS["x86-64-v3"] <= flags:
        levels.add("x86-64-v3")
        if LEVEL_CPU_FLAGS["x86-64-v4"] <= flags:
            levels.add("x86-64-v4")
    return levels


def batch_lanes() -> int:
    """Lanes of the batch build: $MARYLAND_LANES, else 8 / 4 / 1 by the CPU."""
    text = os.environ.get("MARYLAND_LANES")
    if text is not None:
        if text not in {str(w) for w in LANE_COUNTS}:
            raise ParameterError(
                f"$MARYLAND_LANES = {text!r}; valid: {', '.join(map(str, LANE_COUNTS))}"
            )
        return int(text)
    levels = cpu_levels()
    return 8 if "x86-64-v4" in levels else 4 if "x86-64-v3" in levels else 1


def libmvec_usable(lanes: int) -> bool:
    """Whether libmvec has a variant this CPU runs for ``lanes`` lanes (AVX2 for W = 1, 4)."""
    levels = cpu_levels()
    return {1: "x86-64-v3" in levels, 2: "x86-64-v3" in levels,
            4: "x86-64-v3" in levels, 8: "x86-64-v4" in levels}[lanes]  # fmt: skip


def build_flags(
    lanes: int,
    libmvec: bool,
    portable: bool = False,
    shared_mvec: bool | None = None,
    level: str | None = None,
) -> tuple[str, ...]:
    """Compiler flags of the build with ``lanes`` lanes for this CPU (no instruction-set
    flags at all when ``portable``: the last resort, for compilers that lack them), its
    shared calls through libmvec where ``shared_mvec`` (default `shared_libmvec`).

    ``level`` (a key of `LEVEL_FLAGS`) builds for that x86-64 level in place of the one
    this CPU and ``lanes`` choose: ``"x86-64-v3"`` with 8 lanes is the build an AVX2 CPU
    runs (GCC splits the 8-lane vectors into 256-bit halves), which the tests build on
    an AVX-512 CPU too. Not with ``portable``."""
    if portable and level is not None:
        raise ValueError(f"a portable build has no x86-64 level (asked for {level})")
    if level is None and not portable:
        levels = cpu_levels()
        if lanes == 8 and "x86-64-v4" in levels:
            level = "x86-64-v4"
        elif "x86-64-v3" in levels:
            level = "x86-64-v3"
    isa = () if level is None else LEVEL_FLAGS[level]
    shared_mvec = shared_libmvec(portable) if shared_mvec is None else shared_mvec
    defines = (
        f"-DMARYLAND_LANES={lanes}", f"-DMARYLAND_LIBMVEC={int(libmvec)}",
        f"-DMARYLAND_SHARED_MVEC={int(shared_mvec)}",
    )  # fmt: skip
    return (*BASE_FLAGS, *isa, *defines)


def shared_libmvec(portable: bool = False) -> bool:
    """Whether a build calls libmvec's AVX2 routines where every build must compute the
    same bits (the noise's draws: `.noise`; an exact step's maths are the project's own):
    wherever the CPU runs them (and libmvec links: `load_run_library`), whatever the
    build's lanes or its own maths."""
    return not portable and libmvec_usable(1)


@dataclass(frozen=True)
class RunLibrary:
    """One compiled build of the whole-run C.

    Attributes
    ----------
    lanes : int
        W: runs per call.
    libmvec : bool
        Whether sin, cos and atan2 come from the vector maths library.
    path : Path
        The shared library in the cache.
    """

    lanes: int
    libmvec: bool
    path: Path
    manifest: Manifest

    @functools.cached_property
    def _functions(self) -> dict[str, Any]:
        """The library's functions by structure or map name, by the C names the manifest
        records."""
        library = ctypes.CDLL(str(self.path))
        double_p, long_p = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_long)
        functions = {}
        for structure in LOOP_STRUCTURES:
            function = getattr(library, self.manifest.data["runs"][structure.name]["function"])
            function.restype = ctypes.c_long
            function.argtypes = [
                ctypes.c_long, double_p, double_p, ctypes.c_long, _SEEDS_P, double_p, double_p,
                double_p, double_p,
            ]  # fmt: skip
            functions[structure.name] = function
        for name in POINT_MAPS:
            record = self.manifest.data["point_maps"][name]
            function = getattr(library, record["function"])
            function.restype = None
            function.argtypes = [ctypes.c_long, double_p, double_p, double_p, long_p]
            functions[name] = function
            along = getattr(library, record["along"])
            along.restype = None
            along.argtypes = [
                ctypes.c_long, double_p, ctypes.c_long, double_p, double_p, double_p,
                ctypes.c_long, ctypes.c_long, long_p,
            ]  # fmt: skip
            functions[_along(name)] = along
        environment = getattr(library, ENVIRONMENT_FUNCTION)
        environment.restype = None
        # addresses as plain integers: an environment's step is short, and data_as costs
        # microseconds a pointer
        address = ctypes.c_void_p
        environment.argtypes = [
            ctypes.c_long, ctypes.c_long, address, address, address, ctypes.c_long, address,
            address, address, address,
        ]  # fmt: skip
        functions[ENVIRONMENT_FUNCTION] = environment
        draws = library.maryland_noise_draws
        draws.restype = None
        draws.argtypes = [ctypes.c_longlong, ctypes.c_long, double_p]
        functions[_NOISE_DRAWS] = draws
        lanes = library.maryland_run_lanes()
        if lanes != self.lanes:
            raise RuntimeError(f"{self.path} runs {lanes} lanes, not {self.lanes}")
        return functions

    def points(
        self, name: str, points: np.ndarray, params: np.ndarray, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Point map ``name`` (`POINT_MAPS`) at ``points`` for up to W parameter sets.

        Parameters
        ----------
        points : ndarray, shape (n, n_point), C-contiguous
            Shared by every parameter set.
        params : ndarray, shape (L, n_params), L <= W
        out : ndarray, shape (n, n_out, W), optional
            Where to write (a caller's buffer, e.g. one slice of a longer map).

        Returns
        -------
        out : ndarray, shape (L, n, n_out)
            A view of the lane-minor buffer.
        first_bad : ndarray of int, shape (L,)
            Per set the first point whose output is not finite or whose reach leaves
            [-1, 1], or -1.
        """
        count, lanes = params.shape[0], self.lanes
        if not 1 <= count <= lanes:
            raise ValueError(f"{count} parameter sets for a call of {lanes} lanes")
        padded = np.concatenate([params, np.repeat(params[-1:], lanes - count, axis=0)])
        lane_params = np.ascontiguousarray(padded.T)
        if not points.flags.c_contiguous or points.dtype != np.float64:
            raise ValueError("the points must be a C-contiguous float64 array")
        if out is None:
            out = np.empty((points.shape[0], POINT_MAPS[name].width, lanes))
        first_bad = np.empty(lanes, dtype=np.int64)
        self._functions[name](
            points.shape[0], points.ctypes.data_as(_DOUBLE_P),
            lane_params.ctypes.data_as(_DOUBLE_P), out.ctypes.data_as(_DOUBLE_P),
            first_bad.ctypes.data_as(_LONG_P),
        )  # fmt: skip
        return np.moveaxis(out[:, :, :count], -1, 0), first_bad[:count]

    def points_along(
        self,
        name: str,
        points: np.ndarray,
        params: np.ndarray,
        out: np.ndarray | None,
        into: np.ndarray | None = None,
    ) -> int:
        """Point map ``name`` (`POINT_MAPS`) at ``points`` for one parameter set, W points a
        call; each point's output is the one `points` gives, bit for bit.

        Parameters
        ----------
        points : ndarray, shape (n_point, n), float64
            Entry-major, each entry's row contiguous (a stretch of a longer array's
            columns will do).
        params : ndarray, shape (n_params,), C-contiguous float64
        out : ndarray, shape (n, n_out), C-contiguous float64, or None
            Written (None: not kept).
        into : ndarray, shape (n, w), float64, optional
            Written too: each point's first w outputs (rows of any stride, each row
            contiguous: a few columns of a run's reference inputs).

        Returns
        -------
        int
            The first point whose output is not finite or whose reach leaves [-1, 1], or -1.
        """
        record = self.manifest.data["point_maps"][name]
        n, width = points.shape[1], record["out"]
        if not (_rows_contiguous(points) and points.shape[0] == record["point"]):
            raise ValueError(f"the points must be {record['point']} float64 rows, each contiguous")
        if params.shape != (record["params"],) or not params.flags.c_contiguous:
            raise ValueError(f"params must be {record['params']} contiguous numbers")
        if out is not None and not (out.shape == (n, width) and out.flags.c_contiguous):
            raise ValueError(f"out must be C-contiguous, shape {(n, width)}, not {out.shape}")
        if into is not None and not (
            _rows_contiguous(into) and into.shape[0] == n and into.shape[1] <= width
        ):
            raise ValueError(f"into must be float64 rows of {n} points, at most {width} wide")
        for array in (params, out, into):
            if array is not None and array.dtype != np.float64:
                raise ValueError("the point map's arrays must be float64")
        for array in (out, into):
            if array is not None and not array.flags.writeable:
                raise ValueError("the point map's outputs must be writeable")
        first_bad = np.empty(1, dtype=np.int64)
        into_address, into_stride, into_width = (
            (None, 0, 0) if into is None
            else (into.ctypes.data_as(_DOUBLE_P), into.strides[0] // _ITEM, into.shape[1])
        )  # fmt: skip
        self._functions[_along(name)](
            n, points.ctypes.data_as(_DOUBLE_P), points.strides[0] // _ITEM,
            params.ctypes.data_as(_DOUBLE_P),
            None if out is None else out.ctypes.data_as(_DOUBLE_P), into_address,
            into_stride, into_width, first_bad.ctypes.data_as(_LONG_P),
        )  # fmt: skip
        return int(first_bad[0])

    def points_of_rows(self, name: str, points: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Point map ``name`` at a few ``points`` for any number of parameter sets, W a call.

        Parameters
        ----------
        points : ndarray, shape (n, n_point)
            Shared by every parameter set.
        params : ndarray, shape (L, n_params)

        Returns
        -------
        out : ndarray, shape (L, n, n_out)
            NaN where a set leaves the workspace (as `points`' first_bad tells).
        """
        count, lanes = params.shape[0], self.lanes
        calls = -(-count // lanes)
        padded = np.concatenate([params, np.repeat(params[-1:], calls * lanes - count, axis=0)])
        lane_params = np.ascontiguousarray(padded.reshape(calls, lanes, -1).transpose(0, 2, 1))
        points = np.ascontiguousarray(points, dtype=np.float64)
        n, width = points.shape[0], POINT_MAPS[name].width
        out = np.empty((calls, n, width, lanes))
        first_bad = np.empty((calls, lanes), dtype=np.int64)
        function, point_data = self._functions[name], points.ctypes.data
        params_data, out_data, bad_data = (a.ctypes.data for a in (lane_params, out, first_bad))
        for call in range(calls):  # addresses by hand: a few microseconds a call
            function(
                n, ctypes.cast(point_data, _DOUBLE_P),
                ctypes.cast(params_data + call * lane_params[0].nbytes, _DOUBLE_P),
                ctypes.cast(out_data + call * out[0].nbytes, _DOUBLE_P),
                ctypes.cast(bad_data + call * first_bad[0].nbytes, _LONG_P),
            )  # fmt: skip
        rows = out.transpose(0, 3, 1, 2).reshape(calls * lanes, n, width)[:count]
        bad = first_bad.reshape(-1)[:count]
        rows[bad >= 0] = np.nan
        return rows

    def run(
        self,
        structure: LoopStructure,
        steps: int,
        x0: np.ndarray,
        u: np.ndarray,
        params: np.ndarray,
        constants: np.ndarray,
        traces: bool = False,
        seeds: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Run up to W runs in one call.

        Parameters
        ----------
        x0, params, constants : ndarray, shape (L, n), L <= W
            One row per run; missing lanes repeat the last run.
        u : ndarray, shape (steps + 1, n_u) shared by all, or (L, steps + 1, n_u)
        traces : bool
            Also return each row's state and outputs.
        seeds : ndarray of int, shape (L,), optional
            Each run's noise seed: a discrete step's ``noise`` block is then the run's
            draws (`.noise`), made in the loop, in place of ``u``'s (others read none).

        Returns
        -------
        metrics : ndarray, shape (L, len(RUN_COLUMNS))
        traces : ndarray, shape (L, steps + 1, n_x + n_y), or None
            A view of the lane-minor buffer: the state (`LoopStructure.state`), then
            `OUTPUTS`; rows after a lane's divergence are not meaningful.
        """
        count, lanes = x0.shape[0], self.lanes
        if not 1 <= count <= lanes:
            raise ValueError(f"{count} runs for a call of {lanes} lanes")
        if seeds is not None and len(seeds) != count:
            raise ValueError(f"{len(seeds)} seeds for {count} runs")

        def lane_minor(rows: np.ndarray) -> np.ndarray:  # (L, n) -> (n, W)
            padded = np.concatenate([rows, np.repeat(rows[-1:], lanes - count, axis=0)])
            return np.ascontiguousarray(padded.T)

        def lane_minor_rows(rows: np.ndarray) -> np.ndarray:  # (L, N + 1, n) -> (N + 1, n, W)
            padded = np.concatenate([rows, np.repeat(rows[-1:], lanes - count, axis=0)])
            return np.ascontiguousarray(np.moveaxis(padded, 0, -1))

        if u.ndim == 2:
            u_lanes, u_buffer = 1, np.ascontiguousarray(u)
        else:
            u_lanes, u_buffer = lanes, lane_minor_rows(u)
        n_x = x0.shape[1]
        metrics = np.empty((len(RUN_COLUMNS), lanes))
        trace = np.empty((steps + 1, n_x + OUTPUTS.width, lanes)) if traces else None
        arrays = [lane_minor(x0), u_buffer, lane_minor(params), lane_minor(constants)]
        pointer = [a.ctypes.data_as(_DOUBLE_P) for a in arrays]
        seeds_pointer = None
        if seeds is not None:
            lane_seeds = np.asarray(seeds, dtype=np.int64)
            lane_seeds = np.concatenate([lane_seeds, np.repeat(lane_seeds[-1:], lanes - count)])
            seeds_pointer = lane_seeds.ctypes.data_as(_SEEDS_P)
        out = metrics.ctypes.data_as(_DOUBLE_P)
        trace_pointer = None if trace is None else trace.ctypes.data_as(_DOUBLE_P)
        self._functions[structure.name](
            steps, pointer[0], pointer[1], u_lanes, seeds_pointer, pointer[2], pointer[3], out,
            trace_pointer,
        )  # fmt: skip
        return (
            np.ascontiguousarray(metrics[:, :count].T),
            None if trace is None else np.moveaxis(trace[:, :, :count], -1, 0),
        )

    def environment_step(
        self,
        state: np.ndarray,
        voltage: np.ndarray | None,
        params: np.ndarray,
        constants: np.ndarray,
        substeps: int,
        noise: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Step n environments' plants in place and observe them, one call for all.

        Parameters
        ----------
        state : ndarray, shape (n, 6), C-contiguous float64
            `...loop.structure.ENVIRONMENT_STATE` per environment, advanced in place.
        voltage : ndarray, shape (n, 3), or None
            V, held over the ``substeps`` RK4 steps (None: 0 V).
        params : ndarray, shape (n_params,) or (n, n_params)
            One robot for all, or one per environment.
        constants : ndarray, shape (n_constants,)
            `...loop.structure.ENVIRONMENT_CONSTANTS`.
        substeps : int
            RK4 steps of the constants' ``dt`` (0: observe only).
        noise : (seeds, samples), optional
            int64 arrays (n,): environment e reads sample ``samples[e]`` of the noise of
            the run of ``seeds[e]`` (`noise_draws`'s); None: no noise.

        Returns
        -------
        ndarray, shape (n, `...loop.structure.ENVIRONMENT_OBSERVED`.width)
        """
        n = state.shape[0]
        for name, array, width in (
            ("state", state, ENVIRONMENT_STATE.width),
            ("voltage", voltage, 3),
        ):
            if array is None:
                continue
            if (
                array.shape != (n, width)
                or array.dtype != np.float64
                or not array.flags.c_contiguous
            ):
                raise ValueError(f"{name} must be a C-contiguous float64 array ({n}, {width})")
        n_params = self.manifest.data["environment"]["params"]
        shapes = ((n_params,), (n, n_params))
        if (
            params.dtype != np.float64
            or not params.flags.c_contiguous
            or params.shape not in shapes
        ):
            raise ValueError(
                f"params must be a C-contiguous float64 array {shapes[0]} or {shapes[1]}"
            )
        stride = 0 if params.ndim == 1 else n_params
        constants = np.ascontiguousarray(constants, dtype=np.float64)
        if constants.shape != (ENVIRONMENT_CONSTANTS.width,):
            raise ValueError(f"constants must have {ENVIRONMENT_CONSTANTS.width} entries")
        observed = np.empty((n, ENVIRONMENT_OBSERVED.width))
        seeds_at, samples_at = None, None
        if noise is not None:
            seeds, samples = (np.ascontiguousarray(a, dtype=np.int64) for a in noise)
            if seeds.shape != (n,) or samples.shape != (n,):
                raise ValueError(f"noise seeds and samples must have shape ({n},)")
            seeds_at, samples_at = seeds.ctypes.data, samples.ctypes.data
        self._functions[ENVIRONMENT_FUNCTION](
            n, substeps, state.ctypes.data, None if voltage is None else voltage.ctypes.data,
            params.ctypes.data, stride, constants.ctypes.data, seeds_at, samples_at,
            observed.ctypes.data,
        )  # fmt: skip
        return observed

    def noise_draws(self, seed: int, samples: int) -> np.ndarray:
        """The first ``samples`` samples' noise draws of the run of ``seed`` as the loop
        makes them, shape (samples, 3) (`.noise.standard_draws` is NumPy's)."""
        out = np.empty((samples, 3))
        self._functions[_NOISE_DRAWS](checked_seed(seed), samples, out.ctypes.data_as(_DOUBLE_P))
        return out


@functools.cache
def thread_pool(threads: int) -> ThreadPoolExecutor:
    """The threads that calls into the library spread over (ctypes releases the GIL)."""
    return ThreadPoolExecutor(max_workers=threads, thread_name_prefix="maryland-run")


# A forked child has none of its parent's threads: its pools start anew.
os.register_at_fork(after_in_child=thread_pool.cache_clear)


def _manifest_matches(manifest: Manifest) -> bool:
    """True when the generated runs were written for this runtime's loop structures."""
    runs = manifest.data.get("runs", {})
    if manifest.data.get("run_metrics") != list(RUN_COLUMNS):
        return False
    for structure in LOOP_STRUCTURES:
        record = runs.get(structure.name)
        if record is None or record.get("function") != structure.symbol:
            return False
        if record["state"] != structure.state.width:
            return False
        if record["constants"] != structure.constants.width:
            return False
        if record["reference"] != structure.inputs.width or record["outputs"] != OUTPUTS.width:
            return False
    environment = manifest.data.get("environment", {})
    expected = {
        "function": ENVIRONMENT_FUNCTION, "state": ENVIRONMENT_STATE.width,
        "constants": ENVIRONMENT_CONSTANTS.width, "params": len(PARAM_NAMES),
        "observed": [list(block) for block in ENVIRONMENT_OBSERVED.blocks],
    }  # fmt: skip
    if any(environment.get(key) != value for key, value in expected.items()):
        return False
    maps = manifest.data.get("point_maps", {})
    return all(
        maps.get(name, {}).get("layout") == [list(block) for block in layout.blocks]
        and "along" in maps[name]
        for name, layout in POINT_MAPS.items()
    )


def _rows_contiguous(array: np.ndarray) -> bool:
    """A 2-D float64 array whose rows are each contiguous, at any whole-element stride
    (a row of one element or none is contiguous whatever NumPy's stride says)."""
    return (
        array.dtype == np.float64 and array.ndim == 2
        and (array.strides[1] == _ITEM or array.shape[1] <= 1)
        and array.strides[0] % _ITEM == 0 and array.strides[0] >= 0
    )  # fmt: skip


def _along(name: str) -> str:
    """The key of point map ``name``'s one-parameter-set function (W points a call)."""
    return f"{name}_along"


def _compile(
    manifest: Manifest, lanes: int, libmvec: bool, portable: bool = False,
    shared_mvec: bool | None = None, level: str | None = None,
) -> RunLibrary:  # fmt: skip
    """The build of `build_flags` (``level``: that x86-64 level's, not this CPU's), compiled
    into the cache unless there already, and loaded."""
    compiler = compiled.find_compiler()
    if compiler is None:
        raise compiled.CompilerUnavailableError("no C compiler found ($CC, cc, gcc)")
    shared_mvec = shared_libmvec(portable) if shared_mvec is None else shared_mvec
    flags = build_flags(lanes, libmvec, portable, shared_mvec, level)
    path = compiled.library_path(manifest, compiler, flags, LIBRARY_NAME)
    libraries = ("-lmvec", "-lm") if libmvec or shared_mvec else ("-lm",)
    compiled.compile_source(manifest.artefact(RUN_SOURCE), path, flags=flags, libraries=libraries)
    library = RunLibrary(lanes, libmvec, path, manifest)
    library._functions  # noqa: B018 - load now: a foreign or stale file fails here
    return library


@functools.cache
def load_run_library(lanes: int) -> RunLibrary | None:
    """The build with ``lanes`` lanes, or the best that works here, or None.

    Tries the requested build with libmvec; for W > 1 without libmvec the
    lanes call libm one by one (about half the gain); then the scalar build,
    last without instruction-set flags.
    Warns once when it settles for less than asked; None when nothing
    compiles (the caller then runs CasADi's path).
    """
    manifest = load_manifest()
    if not _manifest_matches(manifest):
        warnings.warn(
            f"maryland: generated/{RUN_SOURCE} was written for other loop structures than "
            "runtime/loop/'s (run `maryland generate`); using CasADi's path",
            RunBuildWarning,
            stacklevel=2,
        )
        return None
    attempts = [(lanes, True, False), (lanes, False, False)] if lanes > 1 else [(1, True, False)]
    attempts += [(1, False, False), (1, False, True)]
    attempts = [
        (w, mvec, portable) for w, mvec, portable in attempts if libmvec_usable(w) or not mvec
    ]
    failures = []
    unlinked = False  # libmvec would not link: the noise's draws go through libm too
    for width, libmvec, portable in attempts:
        try:
            library = _compile(
                manifest, width, libmvec, portable, shared_libmvec(portable) and not unlinked
            )
        except (compiled.CompilerUnavailableError, OSError, RuntimeError) as exc:
            failures.append(f"W = {width}{' with libmvec' if libmvec else ''}: {exc}")
            unlinked = unlinked or "mvec" in str(exc)
            continue
        if failures:
            warnings.warn(
                f"maryland: the whole-run C runs with W = {width} lanes"
                f"{' and libmvec' if libmvec else ', libm'} instead of W = {lanes}"
                f" with libmvec ({failures[0][:300]})",
                RunBuildWarning,
                stacklevel=2,
            )
        return library
    warnings.warn(
        f"maryland: no build of generated/{RUN_SOURCE} works here; using CasADi's path "
        f"({failures[-1][:300]})",
        RunBuildWarning,
        stacklevel=2,
    )
    return None
