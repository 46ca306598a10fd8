"""`Layout`: the named blocks of a flat vector, declared once and read by name.

A loop step's state, per-step inputs, constants and outputs are flat vectors
(the generated C's arrays); a layout names their blocks in order, so every
reader takes ``layout.split(y)["voltage"]`` rather than a slice by position.
Splitting works along the last axis of NumPy arrays (views, no copies) and
down a CasADi column vector alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Layout:
    """Blocks of a flat vector, in order.

    Parameters
    ----------
    blocks : tuple of (str, int)
        Each block's name and width.

    Examples
    --------
    >>> outputs = Layout((("voltage", 3), ("residual", 1)))
    >>> outputs.width, outputs["residual"]
    (4, slice(3, 4, None))
    """

    blocks: tuple[tuple[str, int], ...]

    def __post_init__(self) -> None:
        names = [name for name, _ in self.blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"a layout's block names repeat: {names}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.blocks)

    @cached_property
    def slices(self) -> dict[str, slice]:
        """Each block's slice of the flat vector."""
        slices, start = {}, 0
        for name, width in self.blocks:
            slices[name] = slice(start, start + width)
            start += width
        return slices

    @property
    def width(self) -> int:
        """Entries of the flat vector."""
        return sum(width for _, width in self.blocks)

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def __contains__(self, name: object) -> bool:
        return name in self.slices

    def split(self, vector: Any) -> dict[str, Any]:
        """The blocks of ``vector`` by name: views along the last axis of an ndarray (a
        width-1 block keeps its axis), or pieces of a CasADi column vector."""
        if isinstance(vector, np.ndarray):
            if vector.shape[-1] != self.width:
                raise ValueError(f"{vector.shape[-1]} entries for a layout of {self.width}")
            return {name: vector[..., block] for name, block in self.slices.items()}
        return {name: vector[block] for name, block in self.slices.items()}

    def join(self, parts: Mapping[str, Any], out: np.ndarray | None = None) -> Any:
        """The flat vector of ``parts`` (every block by name): NumPy arrays concatenated
        along the last axis (scalars and shorter arrays broadcast), into ``out`` if given;
        CasADi pieces stacked."""
        missing = [name for name in self.names if name not in parts]
        if missing:
            raise ValueError(f"no value for {missing} of the layout {list(self.names)}")
        values = [parts[name] for name in self.names]
        if any(type(value).__module__.startswith("casadi") for value in values):
            import casadi as ca

            return ca.vertcat(*values)
        arrays = [np.asarray(value, dtype=float) for value in values]
        widths = [width for _, width in self.blocks]
        leading = {a.shape[:-1] for a in arrays if a.ndim}
        exact = all(a.ndim and a.shape[-1] == w for a, w in zip(arrays, widths, strict=True))
        if not (len(leading) == 1 and exact):  # broadcast the scalars and the short ones
            rows = np.broadcast_shapes(*(a.shape[:-1] if a.ndim else () for a in arrays))
            arrays = [
                np.broadcast_to(a.reshape(*a.shape[:-1], -1) if a.ndim else a, (*rows, width))
                for a, width in zip(arrays, widths, strict=True)
            ]
        return np.concatenate(arrays, axis=-1, out=out)

    def extended(self, *blocks: tuple[str, int]) -> Layout:
        """This layout with ``blocks`` appended."""
        return Layout((*self.blocks, *blocks))
