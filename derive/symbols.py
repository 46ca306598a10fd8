"""The SymPy symbols of the model, each declared once and in order.

Frames (CONVENTIONS.md section 1): base frame with origin O at the base centre and z
normal to the base; limb frame i is the base frame turned by phi_i about z.
q = (p_x, p_y, p_z, theta1_1, theta1_2, theta1_3): platform centre in the base
frame (m) and the three actuator angles (rad, positive toward +z).

Every generated function takes its inputs in the orders fixed here; nothing is
ever ordered from ``free_symbols`` or a set, whose order depends on
PYTHONHASHSEED.
"""

from __future__ import annotations

from types import SimpleNamespace

import sympy as sp

from ..runtime.model.params import LENGTH_KEYS, PARAM_NAMES


def _vector(names: str) -> sp.Matrix:
    return sp.Matrix(sp.symbols(names, real=True))


p = _vector("p_x p_y p_z")
p_dot = _vector("p_dot_x p_dot_y p_dot_z")
p_ddot = _vector("p_ddot_x p_ddot_y p_ddot_z")
theta1 = _vector("theta1_1 theta1_2 theta1_3")
theta1_dot = _vector("theta1_dot_1 theta1_dot_2 theta1_dot_3")

q = sp.Matrix([*p, *theta1])
q_dot = sp.Matrix([*p_dot, *theta1_dot])

#: w_i = B_iC_i in limb frame i, one row per limb: the intermediate variables
#: through which the constraints are differentiated (see `maryland.derive.lagrange`).
w = [sp.Matrix(sp.symbols(f"w_x_{i} w_y_{i} w_z_{i}", real=True)) for i in (1, 2, 3)]

#: Parameter symbols in `PARAM_NAMES` order (the ``params`` input).
params = sp.Matrix([sp.Symbol(name, real=True) for name in PARAM_NAMES])
#: The same symbols by name: ``P.a_1``, ``P.cos_phi_1``, ``P.g_z``.
P = SimpleNamespace(**{name: params[i] for i, name in enumerate(PARAM_NAMES)})

#: One limb's lengths, ``G.a`` ...: the single-limb derivation's symbols (not parameters),
#: which `limb_geometry` turns into limb i's.
G = SimpleNamespace(**{key: sp.Symbol(key, real=True) for key in LENGTH_KEYS})


def limb_geometry(limb: int) -> dict[sp.Symbol, sp.Symbol]:
    """The substitution of `G`'s symbols by limb ``limb``'s (0, 1 or 2) parameters."""
    return {getattr(G, key): getattr(P, f"{key}_{limb + 1}") for key in LENGTH_KEYS}


#: (cos phi_i, sin phi_i) of each limb.
limb_directions = tuple((getattr(P, f"cos_phi_{i}"), getattr(P, f"sin_phi_{i}")) for i in (1, 2, 3))
gravity = sp.Matrix([P.g_x, P.g_y, P.g_z])
