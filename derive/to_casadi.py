"""Translate SymPy expressions into CasADi SX expressions.

A small recursive translator instead of ``lambdify``: it is exact about what
each SymPy node becomes, it binds symbols to arbitrary SX expressions (so the
IK closed form can be substituted for theta1 inside the dynamics), and its memo
keyed by SymPy subtree makes identical subtrees one shared SX node, which the
C code generator then evaluates once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import casadi as ca
import sympy as sp

_FUNCTIONS: dict[type, Callable[..., ca.SX]] = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.tan: ca.tan,
    sp.acos: ca.acos,
    sp.asin: ca.asin,
    sp.atan: ca.atan,
    sp.atan2: ca.atan2,
    sp.exp: ca.exp,
    sp.log: ca.log,
    sp.Abs: ca.fabs,
    sp.sign: ca.sign,
    sp.Min: ca.fmin,
    sp.Max: ca.fmax,
}


class SympyToCasadi:
    """Callable translating SymPy expressions under fixed symbol bindings.

    Parameters
    ----------
    bindings : mapping of sympy.Symbol to casadi.SX
        What each free symbol stands for. A symbol missing here is an error:
        every expression's free symbols must be among the declared inputs.
    """

    def __init__(self, bindings: Mapping[sp.Symbol, ca.SX]) -> None:
        self._memo: dict[sp.Basic, ca.SX] = dict(bindings)

    def bind(self, symbol: sp.Symbol, value: ca.SX) -> None:
        """Add a binding (e.g. an intermediate variable to its translated value)."""
        self._memo[symbol] = value

    def __call__(self, expr: sp.Basic | sp.MatrixBase) -> ca.SX:
        if isinstance(expr, sp.MatrixBase):
            rows, cols = expr.shape
            out = ca.SX(rows, cols)
            for i in range(rows):
                for j in range(cols):
                    out[i, j] = self._translate(expr[i, j])
            return out
        return self._translate(sp.sympify(expr))

    def _translate(self, expr: sp.Basic) -> ca.SX:
        cached = self._memo.get(expr)
        if cached is not None:
            return cached
        result = self._node(expr)
        self._memo[expr] = result
        return result

    def _node(self, expr: sp.Basic) -> ca.SX:
        if isinstance(expr, sp.Symbol):
            raise ValueError(f"symbol {expr} is not among the declared inputs")
        if expr.is_Number or expr in (sp.pi, sp.E):
            return ca.SX(float(expr))
        args = [self._translate(arg) for arg in expr.args]
        if isinstance(expr, sp.Add):
            total = args[0]
            for term in args[1:]:
                total = total + term
            return total
        if isinstance(expr, sp.Mul):
            product = args[0]
            for factor in args[1:]:
                product = product * factor
            return product
        if isinstance(expr, sp.Pow):
            exponent = expr.args[1]
            if exponent.is_Integer:
                # CasADi expands integer powers into products (sq, x*sq(x), 1/...).
                n = int(exponent)
                return args[0] ** n if n >= 0 else 1 / args[0] ** (-n)
            if exponent.is_Rational and exponent.q == 2:
                # x^(n/2) = sqrt(x)^n: one sqrt and products instead of a
                # general pow() call (the torus Hessian has rho^-3).
                n = int(exponent.p)
                root = ca.sqrt(args[0])
                return root**n if n >= 0 else 1 / root ** (-n)
            return args[0] ** args[1]
        function = _FUNCTIONS.get(type(expr))
        if function is None:
            raise NotImplementedError(f"no CasADi translation for {type(expr).__name__}: {expr}")
        return function(*args)
