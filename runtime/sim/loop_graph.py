"""The closed loop as CasADi expressions: PID on theta1, DC motors, the plant, RK4.

Built at run time from the model's serialised SX functions (``generated/``),
so the controller, motor and plant of one step are one expression graph:
``casadi.cse`` then shares the IK that the controller (theta1, J) and the plant
(forward dynamics) both need, and the step compiles to one C function. No
SymPy is involved.

One step of length h from t_k (derive/CONVENTIONS.md section 5; e = theta_ref - theta1):

continuous controller (the paper's: integrator state z inside the ODE)
    V = sat(K_i z + K_p e + K_d e_dot + V_ff),  z_dot = e (held while saturated
    in the direction e pushes: conditional-integration anti-windup), RK4 over
    x = (p, p_dot, z[, i]) with the reference at t_k, t_k + h/2, t_k + h;

discrete controller (rate 1/T, T a whole number of steps; zero-order hold)
    at each tick: z += T e, D = (T_f D + K_d (e - e_prev)) / (T_f + T) (a
    filtered derivative, T_f the filter time constant), V = sat(K_i z + K_p e
    + D + V_ff) with the same anti-windup; between ticks V is held and RK4
    integrates the plant alone.

motor: ideal tau = K_m V (the paper), or armature L i_dot = V - R i - K_b
theta1_dot with tau = K_t i.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache

import casadi as ca

from ..model.compiled import load_vm_functions
from ..model.manifest import load_manifest
from .settings import CONTROLLER_MODES, DEFAULT_MODE

#: The loop's per-step outputs at the start of each step, in the order of the
#: step's ``y`` output, with their widths (the executor splits ``y`` by this).
OUTPUT_LAYOUT: tuple[tuple[str, int], ...] = (
    ("theta1", 3),  # rad
    ("error", 3),  # theta_ref - theta1, rad
    ("voltage", 3),  # V
    ("tau", 3),  # N m
    ("lam", 3),  # N/m
    ("residual", 1),  # max_i |Gamma_i|, m^2
    ("position_error", 3),  # p_ref - p, m (the platform's tracking error)
)
OUTPUT_WIDTH = sum(width for _, width in OUTPUT_LAYOUT)

#: What `build_reference` gives for one point of a task-space reference, in order:
#: theta1 (rad) and theta1_dot = J p_dot (rad/s) from the IK, and the IK's
#: reach (cos theta3, cos theta2 per limb: reachable where both are in [-1, 1]);
#: with feedforward also the holding torque at p and the computed torque (N m).
REFERENCE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("theta1", 3),
    ("theta1_dot", 3),
    ("reach", 6),
)
FEEDFORWARD_LAYOUT = (*REFERENCE_LAYOUT, ("tau_hold", 3), ("tau_computed", 3))


@dataclass(frozen=True)
class LoopStructure:
    """What changes the generated step (values such as gains are inputs instead)."""

    mode: str = DEFAULT_MODE
    armature: bool = False
    coupled: bool = False  # gain matrices (`.settings.CoupledGains`) instead of K_i, K_p, K_d

    def __post_init__(self) -> None:
        if self.mode not in CONTROLLER_MODES:
            raise ValueError(f"controller mode {self.mode!r}; valid: {', '.join(CONTROLLER_MODES)}")

    @property
    def name(self) -> str:
        """``continuous``, ``discrete_armature``, ...: the C name of the structure's run."""
        return (
            self.mode
            + ("_armature" if self.armature else "")
            + ("_coupled" if self.coupled else "")
        )

    @property
    def state_names(self) -> list[str]:
        """Accumulated state, in order: 3 entries per name."""
        names = ["p", "p_dot"]
        if self.armature:
            names.append("current")
        names.append("integral")
        if self.mode == "discrete":
            names += ["error_previous", "derivative", "voltage_held"]
        return names

    @property
    def reference_names(self) -> list[str]:
        """Per-step inputs, 3 entries per name (``tick`` is 1 entry); ``p_ref`` (at the
        step's start) only for the task-space error the step reports."""
        if self.mode == "continuous":
            return [
                f"{q}_{s}"
                for s in ("t0", "t_half", "t1")
                for q in ("theta_ref", "theta_dot_ref", "v_ff")
            ] + ["p_ref"]
        return ["theta_ref", "v_ff", "tick", "p_ref"]

    @property
    def constant_names(self) -> list[str]:
        """Constant inputs, one entry each, after ``params``."""
        motor = ["R", "L", "K_t", "K_b"] if self.armature else ["K_m"]
        timing = ["h"] if self.mode == "continuous" else ["h", "T", "T_f"]
        return [*self.gain_names, "V_max", *motor, *timing]

    @property
    def gain_names(self) -> list[str]:
        """The gains among the constants: K_i, K_p, K_d, or the 27 matrix entries
        ``G_i_jk`` (row j: motor, column k: limb error), G_i, then G_p, then G_d."""
        if not self.coupled:
            return ["K_i", "K_p", "K_d"]
        return [f"G_{term}_{j}{k}" for term in "ipd" for j in range(3) for k in range(3)]


#: Every structure the code generator writes a whole-run C function for: the
#: independent-joint PID's. Coupled structures run on CasADi's C (`.executor`).
LOOP_STRUCTURES = tuple(
    LoopStructure(mode, armature) for mode in CONTROLLER_MODES for armature in (False, True)
)


def output_columns() -> dict[str, tuple[int, int]]:
    """Offset and width of each `OUTPUT_LAYOUT` entry in the step's ``y``."""
    columns, offset = {}, 0
    for name, width in OUTPUT_LAYOUT:
        columns[name] = (offset, width)
        offset += width
    return columns


def reference_width(structure: LoopStructure) -> int:
    """Number of per-step reference inputs of ``structure``."""
    return sum(1 if name == "tick" else 3 for name in structure.reference_names)


class _Parts:
    """Named views of the symbolic inputs of a step."""

    def __init__(self, structure: LoopStructure, n_params: int) -> None:
        self.x = ca.SX.sym("x", 3 * len(structure.state_names))
        self.u = ca.SX.sym("u", reference_width(structure))
        self.params = ca.SX.sym("params", n_params)
        self.c = ca.SX.sym("constants", len(structure.constant_names))
        self.state = dict(zip(structure.state_names, ca.vertsplit(self.x, 3), strict=True))
        self.constant = dict(zip(structure.constant_names, ca.vertsplit(self.c), strict=True))
        offsets, self.reference = 0, {}
        for name in structure.reference_names:
            width = 1 if name == "tick" else 3
            self.reference[name] = self.u[offsets : offsets + width]
            offsets += width


@cache
def model_functions() -> dict[str, ca.Function]:
    """The model's SX functions by name, from the generated serialised ones (loaded once)."""
    return load_vm_functions(load_manifest())


def _saturate(raw: ca.SX, limit: ca.SX) -> ca.SX:
    return ca.fmin(ca.fmax(raw, -limit), limit)


def _integrate_unless_winding_up(error: ca.SX, raw: ca.SX, limit: ca.SX) -> ca.SX:
    """e, or 0 per channel while saturated and e would push further into saturation."""
    winding = ca.logic_and(ca.fabs(raw) > limit, error * raw > 0)
    return ca.if_else(winding, 0, error)


def _outputs(theta1: ca.SX, error: ca.SX, voltage: ca.SX, tau: ca.SX, lam: ca.SX) -> dict:
    return {"theta1": theta1, "error": error, "voltage": voltage, "tau": tau, "lam": lam}


def _stack(outputs: dict[str, ca.SX]) -> ca.SX:
    """The step's ``y``: ``outputs`` in `OUTPUT_LAYOUT` order."""
    return ca.vertcat(*(outputs[name] for name, _ in OUTPUT_LAYOUT))


def _shifted(state: dict[str, ca.SX], rates: dict[str, ca.SX], scale: ca.SX) -> dict[str, ca.SX]:
    """An RK4 stage point: state + scale * rates, entry by entry."""
    return {name: value + scale * rates[name] for name, value in state.items()}


Rates = Callable[[dict[str, ca.SX], str], dict[str, ca.SX]]


def _rk4(rates: Rates, state: dict[str, ca.SX], h: ca.SX) -> dict[str, ca.SX]:
    """One classical RK4 step of ``state``; ``rates(state, stage)`` with stage
    ``"t0"``, ``"t_half"`` or ``"t1"`` names the time its reference is taken at."""
    k1 = rates(state, "t0")
    k2 = rates(_shifted(state, k1, h / 2), "t_half")
    k3 = rates(_shifted(state, k2, h / 2), "t_half")
    k4 = rates(_shifted(state, k3, h), "t1")
    return {
        name: value + h / 6 * (k1[name] + 2 * k2[name] + 2 * k3[name] + k4[name])
        for name, value in state.items()
    }


class _Loop:
    """Controller, motor and plant expressions of one structure, on given symbols."""

    def __init__(
        self,
        structure: LoopStructure,
        params: ca.SX,
        constants: dict[str, ca.SX],
        functions: Mapping[str, ca.Function],
    ) -> None:
        self.f = functions
        self.structure, self.params, self.k = structure, params, constants

    def gain(self, term: str, vector: ca.SX) -> ca.SX:
        """Gain ``term`` ("i", "p" or "d") times ``vector``: K * vector per joint, or the
        coupled G @ vector."""
        if not self.structure.coupled:
            return self.k[f"K_{term}"] * vector
        entries = [[self.k[f"G_{term}_{j}{k}"] for k in range(3)] for j in range(3)]
        return ca.vertcat(*[sum(g * vector[k] for k, g in enumerate(row)) for row in entries])

    def joints(self, p: ca.SX, p_dot: ca.SX) -> tuple[ca.SX, ca.SX]:
        """theta1 (IK) and theta1_dot = J p_dot."""
        theta, _ = self.f["ik"](p, self.params)
        return theta[0, :].T, self.f["jacobian"](p, self.params) @ p_dot

    def plant(
        self, state: dict[str, ca.SX], voltage: ca.SX
    ) -> tuple[dict[str, ca.SX], ca.SX, ca.SX]:
        """State derivatives of p, p_dot (and current) under ``voltage``; tau, lam."""
        k = self.k
        p, p_dot = state["p"], state["p_dot"]
        tau = k["K_t"] * state["current"] if self.structure.armature else k["K_m"] * voltage
        p_ddot, lam = self.f["forward_dynamics"](p, p_dot, tau, ca.SX.zeros(3), self.params)
        rates = {"p": p_dot, "p_dot": p_ddot}
        if self.structure.armature:
            _, theta1_dot = self.joints(p, p_dot)
            back_emf = k["K_b"] * theta1_dot
            rates["current"] = (voltage - k["R"] * state["current"] - back_emf) / k["L"]
        return rates, tau, lam

    def continuous(
        self, state: dict[str, ca.SX], reference: dict[str, ca.SX]
    ) -> tuple[dict[str, ca.SX], dict[str, ca.SX]]:
        """Rates of the whole state with the continuous PID; the outputs of `OUTPUT_LAYOUT`
        but the residual."""
        theta1, theta1_dot = self.joints(state["p"], state["p_dot"])
        error = reference["theta_ref"] - theta1
        error_dot = reference["theta_dot_ref"] - theta1_dot
        raw = (
            self.gain("i", state["integral"]) + self.gain("p", error) + self.gain("d", error_dot)
            + reference["v_ff"]
        )  # fmt: skip
        voltage = _saturate(raw, self.k["V_max"])
        rates, tau, lam = self.plant(state, voltage)
        rates["integral"] = _integrate_unless_winding_up(error, raw, self.k["V_max"])
        return rates, _outputs(theta1, error, voltage, tau, lam)

    def residual(self, p: ca.SX) -> ca.SX:
        """max_i |Gamma_i(p, IK(p))|, m^2."""
        theta, _ = self.f["ik"](p, self.params)
        return ca.mmax(ca.fabs(self.f["constraint"](p, theta[0, :].T, self.params)))


def build_rhs(
    structure: LoopStructure, functions: Mapping[str, ca.Function] | None = None
) -> ca.Function:
    """Continuous closed loop as an ODE: (x, r, params, constants) -> x_dot.

    ``r`` = (theta_ref, theta_dot_ref, v_ff) at the time of evaluation, for
    adaptive integrators (`.adaptive`).
    """
    if structure.mode != "continuous":
        raise ValueError("an ODE right-hand side exists for the continuous controller only")
    functions = functions or model_functions()
    parts = _Parts(structure, functions["ik"].nnz_in(1))
    r = ca.SX.sym("r", 9)
    loop = _Loop(structure, parts.params, parts.constant, functions)
    reference = dict(zip(("theta_ref", "theta_dot_ref", "v_ff"), ca.vertsplit(r, 3), strict=True))
    rates, _ = loop.continuous(parts.state, reference)
    x_dot = ca.vertcat(*[rates[name] for name in structure.state_names])
    return ca.Function(
        "closed_loop_rhs",
        [parts.x, r, parts.params, parts.c],
        [ca.cse(x_dot)],
        ["x", "r", "params", "constants"],
        ["x_dot"],
    )


def build_reference(
    feedforward: bool, functions: Mapping[str, ca.Function] | None = None
) -> ca.Function:
    """The joint reference of a task-space point: (r, params) -> ref.

    ``r`` = (p, p_dot, p_ddot) (9, SI); ``ref`` stacks `REFERENCE_LAYOUT`
    (`FEEDFORWARD_LAYOUT` with ``feedforward``: the inverse dynamics twice
    more, so only when a run needs it).
    """
    functions = functions or model_functions()
    r = ca.SX.sym("r", 9)
    params = ca.SX.sym("params", functions["ik"].nnz_in(1))
    p, p_dot, p_ddot = ca.vertsplit(r, 3)
    theta, reach = functions["ik"](p, params)
    parts = [theta[0, :].T, functions["jacobian"](p, params) @ p_dot, ca.vec(reach)]
    if feedforward:
        zero = ca.SX.zeros(3)
        parts.append(functions["inverse_dynamics"](p, zero, zero, zero, params)[0])
        parts.append(functions["inverse_dynamics"](p, p_dot, p_ddot, zero, params)[0])
    name = "joint_reference" + ("_feedforward" if feedforward else "")
    return ca.Function(name, [r, params], [ca.cse(ca.vertcat(*parts))], ["r", "params"], ["ref"])


def build_step(
    structure: LoopStructure, functions: Mapping[str, ca.Function] | None = None
) -> ca.Function:
    """The SX function of one RK4 step: (x, u, params, constants) -> (x_next, y).

    ``y`` stacks `OUTPUT_LAYOUT` at the start of the step. ``functions`` are
    the model's SX functions by name (default: the generated ones, from
    ``generated/``; the code generator passes its fresh ones).
    """
    functions = functions or model_functions()
    parts = _Parts(structure, functions["ik"].nnz_in(1))
    loop = _Loop(structure, parts.params, parts.constant, functions)
    k, x0, h = parts.constant, parts.state, parts.constant["h"]

    if structure.mode == "continuous":

        def at(stage: str) -> dict[str, ca.SX]:
            names = ("theta_ref", "theta_dot_ref", "v_ff")
            return {name: parts.reference[f"{name}_{stage}"] for name in names}

        y = loop.continuous(x0, at("t0"))[1]  # cse merges it with the first stage
        x_next = _rk4(lambda state, stage: loop.continuous(state, at(stage))[0], x0, h)
    else:
        theta1, _ = loop.joints(x0["p"], x0["p_dot"])
        tick = parts.reference["tick"]
        error = parts.reference["theta_ref"] - theta1
        period, filter_time = k["T"], k["T_f"]
        derivative = (
            filter_time * x0["derivative"] + loop.gain("d", error - x0["error_previous"])
        ) / (filter_time + period)
        raw_without_integral = loop.gain("p", error) + derivative + parts.reference["v_ff"]
        raw = loop.gain("i", x0["integral"] + period * error) + raw_without_integral
        integral = x0["integral"] + period * _integrate_unless_winding_up(error, raw, k["V_max"])
        voltage_new = _saturate(loop.gain("i", integral) + raw_without_integral, k["V_max"])
        voltage = ca.if_else(tick, voltage_new, x0["voltage_held"])
        controller_next = {
            "integral": ca.if_else(tick, integral, x0["integral"]),
            "error_previous": ca.if_else(tick, error, x0["error_previous"]),
            "derivative": ca.if_else(tick, derivative, x0["derivative"]),
            "voltage_held": voltage,
        }
        plant_state: dict[str, ca.SX] = {
            name: x0[name] for name in ("p", "p_dot", "current") if name in x0
        }

        # The voltage is held over the step: every stage sees the same one.
        x_next = _rk4(lambda state, _: loop.plant(state, voltage)[0], plant_state, h)
        x_next.update(controller_next)
        _, tau, lam = loop.plant(plant_state, voltage)
        y = _outputs(theta1, error, voltage, tau, lam)

    y["residual"] = loop.residual(x0["p"])
    y["position_error"] = parts.reference["p_ref"] - x0["p"]
    x_out = ca.vertcat(*[x_next[name] for name in structure.state_names])
    return ca.Function(
        "closed_loop_step",
        [parts.x, parts.u, parts.params, parts.c],
        ca.cse([x_out, _stack(y)]),
        ["x", "u", "params", "constants"],
        ["x_next", "y"],
    )
