"""Call a CasADi function on preallocated NumPy arrays, without per-call overhead.

CasADi's plain ``f(*args)`` converts every argument to a DM and allocates its
results: tens of microseconds. ``Function.buffer()`` binds input and output
memory once; afterwards an evaluation is a copy into the bound arrays and one
trigger call. Binding (``set_arg``) is itself slow, so arrays are bound once
and reused, never rebound per call.

Layout. CasADi stores a (rows, cols) matrix column-major; the array bound here
has the C-ordered shape (cols, rows) over the same memory, i.e. it holds the
transpose. Vectors (rows, 1) are plain (rows,) arrays. For a mapped function
whose input is (rows, n) and output (rows, cols * n), the arrays are (n, rows)
and (n, cols, rows): one row per point.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _layout(rows: int, cols: int, points: int | None) -> tuple[int, ...]:
    if points is None:
        if cols == 1:
            return () if rows == 1 else (rows,)
        return (cols, rows)
    per_point = cols // points
    if per_point == 1:
        return (points,) if rows == 1 else (points, rows)
    return (points, per_point, rows)


class BufferedFunction:
    """A CasADi function bound to its own NumPy input and output arrays.

    Parameters
    ----------
    function : casadi.Function
        Dense inputs and outputs.
    points : int or None
        Points per call for a ``map``-ped function, None for a single point.
    bound : dict of str to ndarray, optional
        Inputs bound to caller-owned arrays instead (e.g. ``params``, shared
        by every point). The caller must keep them alive and unchanged in shape.

    Attributes
    ----------
    trigger : callable
        Evaluates; the same as calling the instance.
    free_inputs : list of ndarray
        The arrays of the inputs not in ``bound``, in CasADi's input order.
    inputs, outputs : dict of str to ndarray
        The bound arrays, by CasADi input/output name. Write inputs in place
        (``inputs["p"][...] = p``), call, then read (and copy) outputs.

    Not thread-safe: one instance per thread.
    """

    def __init__(
        self,
        function: ca.Function,
        points: int | None = None,
        bound: dict[str, np.ndarray] | None = None,
    ) -> None:
        self.function = function
        self._buffer, self.trigger = function.buffer()
        bound = bound or {}
        self.inputs: dict[str, np.ndarray] = {}
        #: The inputs not bound by the caller, in CasADi order (for fast filling).
        self.free_inputs: list[np.ndarray] = []
        for i, name in enumerate(function.name_in()):
            array = bound.get(name)
            if array is None:
                rows, cols = function.sparsity_in(i).shape
                repeated = points is not None and cols >= points  # else shared by all points
                array = np.zeros(_layout(rows, cols, points if repeated else None))
                self.free_inputs.append(array)
            if array.dtype != np.float64 or not array.flags.c_contiguous:
                raise ValueError(f"input {name} must be a C-contiguous float64 array")
            if array.size != function.nnz_in(i):
                raise ValueError(
                    f"input {name} needs {function.nnz_in(i)} values, got {array.size}"
                )
            self.inputs[name] = array
            # The SWIG typemap takes the buffer and its size from one memoryview.
            self._buffer.set_arg(i, memoryview(array.reshape(-1)))  # type: ignore[call-arg, arg-type]
        self.outputs: dict[str, np.ndarray] = {}
        for i, name in enumerate(function.name_out()):
            rows, cols = function.sparsity_out(i).shape
            array = np.zeros(_layout(rows, cols, points))
            self.outputs[name] = array
            self._buffer.set_res(i, memoryview(array.reshape(-1)))  # type: ignore[call-arg, arg-type]

    def __call__(self) -> None:
        """Evaluate on the current contents of `inputs` into `outputs`.

        ``trigger`` is the same call without this method's frame, for hot loops.
        """
        self.trigger()
