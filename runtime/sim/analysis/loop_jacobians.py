"""The continuous closed loop's Jacobian d(x_dot)/dx at many states, in compiled C.

The Jacobian of `...loop.graph.build_rhs` with respect to the state is an SX
graph; `...model.c_printer` prints it as straight-line C (as the whole-run C is
printed), a loop over the states around it, and it is compiled once per loop
structure into the per-user cache, keyed by the graph (CasADi's serialisation
of it) and the printer's code, so a process whose library is built pays
neither the printing nor the compile. One call
gives the matrices of every state, each with its own or a shared parameter
vector and constants: what the step limit (`.linearisation`) reads at every
sample of a run, and of every row of a batch. Without a compiler, CasADi's
VM evaluates the same graph.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from ...fileio import filled, template
from ...loop.graph import build_rhs
from ...loop.structure import LoopStructure
from ...model import c_printer, compiled
from ...model.c_printer import SCALAR_MACROS, read_graph, step_body

#: Flags of the build: errno-free maths, and the compiler's own choices otherwise (a few
#: milliseconds a run: no vector build is worth its compile time here).
FLAGS = ("-O2", "-fPIC", "-shared", "-fno-math-errno")

_DOUBLE_P, _LONG = ctypes.POINTER(ctypes.c_double), ctypes.c_long

Jacobians = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def jacobian_function(structure: LoopStructure) -> ca.Function:
    """(x, r, params, constants) -> A = d(x_dot)/dx of the continuous loop, SX."""
    rhs = build_rhs(structure)
    symbols = [ca.SX.sym(name, rhs.sparsity_in(k)) for k, name in enumerate(rhs.name_in())]
    A = ca.densify(ca.jacobian(rhs(*symbols), symbols[0]))
    return ca.Function("loop_jacobian", symbols, [ca.cse(A)], rhs.name_in(), ["A"])


def _source(function: ca.Function) -> str:
    sizes = [function.nnz_in(k) for k in range(4)]
    n_x, n_r, n_p, n_c = sizes
    body = step_body(read_graph(function), ("x", "r", "p", "c"), ("A",), pack=False)
    fields = {
        "INSTRUCTIONS": function.n_instructions(),
        "SCALAR_MACROS": SCALAR_MACROS,
        "BODY": body,
        "N_X": n_x,
        "N_R": n_r,
        "N_P": n_p,
        "N_C": n_c,
        "N_XX": n_x * n_x,
    }
    return filled(template(__file__, "loop_jacobians.c.in"), fields)


@functools.cache
def loop_jacobians(structure: LoopStructure) -> Jacobians:
    """The Jacobians of ``structure``'s continuous loop: ``f(x, r, params, constants)`` with
    x (n, n_x), r (n, 9) (`STAGE_REFERENCE`), params (n or 1, n_params) and constants
    (n or 1, n_constants) gives A (n, n_x, n_x), row-major per state."""
    function = jacobian_function(structure)
    # What the C is printed from: the graph and the printer (its module and this one's
    # template); printing it costs more than building the graph, so only a build does.
    printers = b"".join(Path(f).read_bytes() for f in (c_printer.__file__, __file__) if f)
    key = hashlib.sha256(function.serialize().encode() + printers).hexdigest()[:20]
    folder = compiled.cache_root() / "functions" / key
    try:
        path, built = folder / "loop_jacobian.c", folder / "libloop.so"
        if not compiled.is_intact(built):
            compiled.write_cache_file(path, _source(function).encode())
        library = ctypes.CDLL(str(compiled.compile_source(path, built, flags=FLAGS)))
    except (compiled.CompilerUnavailableError, OSError):
        return _vm_jacobians(function)
    call = library.maryland_loop_jacobians
    call.restype = None
    call.argtypes = [_LONG, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P, _LONG, _DOUBLE_P, _LONG, _DOUBLE_P]
    n_x = function.nnz_in(0)

    def evaluate(x: np.ndarray, r: np.ndarray, params: np.ndarray, constants: np.ndarray):
        x, r, params, constants = (np.ascontiguousarray(a, dtype=float)
                                   for a in (x, r, params, constants))  # fmt: skip
        n = x.shape[0]
        A = np.empty((n, n_x, n_x))
        own = [int(a.ndim == 2 and a.shape[0] > 1) for a in (params, constants)]
        call(n, x.ctypes.data_as(_DOUBLE_P), r.ctypes.data_as(_DOUBLE_P),
             params.ctypes.data_as(_DOUBLE_P), own[0], constants.ctypes.data_as(_DOUBLE_P),
             own[1], A.ctypes.data_as(_DOUBLE_P))  # fmt: skip
        return A.transpose(0, 2, 1)  # CasADi's column-major matrices, as rows

    return evaluate


def _vm_jacobians(function: ca.Function) -> Jacobians:
    """The same in CasADi's VM, for a machine without a compiler."""

    def evaluate(x: np.ndarray, r: np.ndarray, params: np.ndarray, constants: np.ndarray):
        n, n_x = x.shape
        columns = [np.broadcast_to(np.atleast_2d(a), (n, np.atleast_2d(a).shape[1])).T
                   for a in (params, constants)]  # fmt: skip
        A = np.array(function.map(n)(x.T, r.T, *columns))
        return A.reshape(n_x, n, n_x).transpose(1, 0, 2)

    return evaluate
