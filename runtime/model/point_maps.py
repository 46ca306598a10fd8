"""How a single-point model function becomes its batched ``<name>_map`` form.

Shared by the generator (the committed C), the VM fallback and baked variants,
so all three batch identically.
"""

from __future__ import annotations

import casadi as ca


def batched(function: ca.Function, size: int) -> ca.Function:
    """``<name>_map``: ``size`` points per call, serial, ``params`` shared by all.

    Parameters
    ----------
    function : casadi.Function
        A single-point function with a ``params`` input.
    size : int
        Points per call; inputs (rows, 1) become (rows, size).
    """
    params_index = function.index_in("params")
    return function.map(f"{function.name()}_map", "serial", size, [params_index], [])
