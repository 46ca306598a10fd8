"""The closed loop as CasADi expressions: PID on theta1, DC motors, the plant, RK4.

Built from the model's SX functions (``generated/``, or the code generator's
fresh ones), so the controller, motor and plant of one step are one
expression graph: ``casadi.cse`` then shares the IK that the controller
(theta1, J) and the plant (forward dynamics) both need. The generated
whole-run C (``derive/run_c.py``) prints these graphs; CasADi's own C of
the same graphs is the engine they are tested against. No SymPy.

One step of length h from t_k (derive/CONVENTIONS.md section 5; e = theta_ref - theta1):

continuous controller (the paper's: integrator state z inside the ODE)
    V = sat(K_i z + K_p (b r - y) + K_d (c r_dot - y_dot) + V_ff), r = theta_ref,
    y = theta1, b and c the setpoint weights (1 and 1: K_p e + K_d e_dot), z_dot = e
    (held while saturated in the direction e pushes: conditional-integration
    anti-windup), RK4 over
    x = (p, p_dot, z[, i]) with the reference at t_k, t_k + h/2, t_k + h;

discrete controller (rate 1/T, T a whole number of steps; zero-order hold)
    at each tick: z += T e, D = (T_f D + K_d (e_d - e_d,prev)) / (T_f + T) (a
    filtered derivative of e_d = c r - y, T_f the filter time constant), V = sat(K_i z
    + K_p (b r - y) + D + V_ff) with the same anti-windup; between ticks V is held and RK4
    integrates the plant alone. e is the measured error theta_ref - theta_m: the
    derivative is the filtered difference of measured angles (no tachometer),
    theta_m = Q(theta1 + sigma n) with n the sample's standard normal draw and Q
    an encoder's rounding to whole counts; with a delay of K periods the voltage
    computed at a tick reaches the motor K ticks later (zero until then).

motor: ideal tau = K_m V (the paper), or armature L i_dot = V - R i - K_b
theta1_dot with tau = K_t i; its driver limits the torque (ideal) or holds the
current at its limit (armature: its rate stops there, each step ends within it),
inf: no limit.

The controller laws alone (`build_pid_sample`, `build_pid_continuous_sample`)
are what the C export prints as its PID steps: the same expressions as the
loop's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

import casadi as ca
import numpy as np

from ..choices import ControllerMode
from ..model.compiled import load_vm_functions
from ..model.manifest import load_manifest
from ..model.params import PARAM_NAMES, ZERO_OFFSET_NAMES, Friction
from .layout import Layout
from .settings import MAX_DELAY_SAMPLES, SENSING_NAMES, Controller, Sampling
from .structure import (
    ENVIRONMENT_CONSTANTS,
    ENVIRONMENT_OBSERVED,
    ENVIRONMENT_STATE,
    FEEDFORWARD_REFERENCE,
    OUTPUTS,
    PERIOD,
    REFERENCE,
    REFERENCE_POINT,
    STAGE_REFERENCE,
    LoopStructure,
)

#: The discrete controller's memory between samples, 3 entries each.
PID_MEMORY = Layout((("integral", 3), ("error_previous", 3), ("derivative", 3)))  # (e_d's)
#: What the PID's law reads of its settings, one entry each (the C export's PID settings):
#: the gains, the period, the sampling's settings of the law (not the sensing's, which
#: the step applies before it) and the controller's.
_DISCRETE = LoopStructure(ControllerMode.DISCRETE)
PID_CONFIG = Layout(
    (*_DISCRETE.gains.blocks, PERIOD,
     *((s.name, 1) for s in (*_DISCRETE.read(Sampling), *_DISCRETE.read(Controller))
       if s.name not in SENSING_NAMES))
)  # fmt: skip


#: The PID laws as the C export's header states them (derive/CONVENTIONS.md section 5):
#: e = theta_ref - theta1 (measured), z the integral, T the period, T_f the filter's time.
#: b and c: the setpoint weights (`.settings.Controller.setpoint_weights`).
CONTINUOUS_LAW = (
    "V = sat(K_i z + K_p (b theta_ref - theta1) + K_d (c theta_dot_ref - theta1_dot) + v_ff)"
)
DISCRETE_LAW = (
    "z += T e, e_d = c theta_ref - theta1, D = (T_f D + K_d (e_d - e_d_prev)) / (T_f + T), "
    "V = sat(K_i z + K_p (b theta_ref - theta1) + D + v_ff)"
)
#: The continuous law's inputs besides its config, each 3 (rad s, rad, rad/s, rad, rad/s, V).
CONTINUOUS_LAW_INPUTS = ("integral", "theta_ref", "theta_dot_ref", "theta1", "theta1_dot", "v_ff")


@cache
def model_functions() -> dict[str, ca.Function]:
    """The model's SX functions by name, from the generated serialised ones (loaded once)."""
    return load_vm_functions(load_manifest())


def _symbols(name: str, layout: Layout) -> tuple[ca.SX, dict[str, ca.SX]]:
    """A symbolic vector for ``layout`` and its blocks by name."""
    vector = ca.SX.sym(name, layout.width)
    return vector, layout.split(vector)


def _saturate(raw: ca.SX, limit: ca.SX) -> ca.SX:
    return ca.fmin(ca.fmax(raw, -limit), limit)


def _integrate_unless_winding_up(error: ca.SX, raw: ca.SX, limit: ca.SX) -> ca.SX:
    """e, or 0 per channel while saturated and e would push further into saturation."""
    winding = ca.logic_and(ca.fabs(raw) > limit, error * raw > 0)
    return ca.if_else(winding, 0, error)


def _held_at_limit(value: ca.SX, rate: ca.SX, limit: ca.SX) -> ca.SX:
    """``rate``, or 0 per channel where ``value`` is at or beyond +-``limit`` and the rate
    would take it further."""
    return ca.if_else(ca.logic_and(ca.fabs(value) >= limit, value * rate > 0), 0, rate)


def _outputs(theta1: ca.SX, error: ca.SX, voltage: ca.SX, tau: ca.SX, lam: ca.SX) -> dict:
    return {"theta1": theta1, "error": error, "voltage": voltage, "tau": tau, "lam": lam}


def _combined(state: Any, rates: Callable[[Any], Any]) -> Any:
    """``rates`` of each block of ``state`` (a dict of blocks, or one vector)."""
    if isinstance(state, dict):
        return {name: rates(name) for name in state}
    return rates(None)


def rk4(rates: Callable[[Any, str], Any], state: Any, h: Any) -> Any:
    """One classical RK4 step of ``state`` over ``h``: every path that steps the plant
    steps it so (the loop, the environments, the identification's segments, the MuJoCo
    comparison). ``state`` is a dict of blocks or one vector, CasADi or NumPy;
    ``rates(state, stage)`` its derivative, stage ``"t0"``, ``"t_half"`` or ``"t1"``
    naming the time its reference is taken at."""

    def entry(value: Any, name: str | None) -> Any:
        return value if name is None else value[name]

    def shifted(k: Any, scale: Any) -> Any:  # a stage point: state + scale * rates
        return _combined(state, lambda n: entry(state, n) + scale * entry(k, n))

    k1 = rates(state, "t0")
    k2 = rates(shifted(k1, h / 2), "t_half")
    k3 = rates(shifted(k2, h / 2), "t_half")
    k4 = rates(shifted(k3, h), "t1")
    return _combined(
        state,
        lambda n: (
            entry(state, n)
            + h / 6 * (entry(k1, n) + 2 * entry(k2, n) + 2 * entry(k3, n) + entry(k4, n))
        ),
    )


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
        #: What the dynamics read: the parameters, or the ideal robot's frictionless joints.
        self.dynamics_params = frictionless(params) if structure.ideal else params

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
        general = not self.structure.ideal  # (the ideal robot's driver has no limit)
        if self.structure.armature:
            current = state["current"]
            if general:  # the driver holds the current at its limit
                current = _saturate(current, k["current_limit"])
            tau = k["armature_K_t"] * current
        else:
            tau = k["K_m"] * voltage
            if general:  # the driver's torque limit
                tau = _saturate(tau, k["torque_limit"])
        p_ddot, lam = self.f["forward_dynamics"](
            p, p_dot, tau, ca.SX.zeros(3), self.dynamics_params
        )
        rates = {"p": p_dot, "p_dot": p_ddot}
        if self.structure.armature:
            _, theta1_dot = self.joints(p, p_dot)
            back_emf = k["armature_K_b"] * theta1_dot
            resistance, inductance = k["armature_R"], k["armature_L"]
            current_dot = (voltage - resistance * state["current"] - back_emf) / inductance
            if general:  # no further than the limit: the driver stops driving it up
                current_dot = _held_at_limit(state["current"], current_dot, k["current_limit"])
            rates["current"] = current_dot
        return rates, tau, lam

    def continuous_law(
        self, integral: ca.SX, reference: dict[str, ca.SX], theta1: ca.SX, theta1_dot: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        """The continuous PID (`CONTINUOUS_LAW`) at the joint ``reference`` (theta_ref,
        theta_dot_ref, v_ff): the integral's rate and the saturated voltage."""
        error = reference["theta_ref"] - theta1
        proportional = self.weighted("setpoint_weight_p", reference["theta_ref"], theta1)
        error_dot = self.weighted("setpoint_weight_d", reference["theta_dot_ref"], theta1_dot)
        raw = (
            self.gain("i", integral) + self.gain("p", proportional) + self.gain("d", error_dot)
            + reference["v_ff"]
        )  # fmt: skip
        limit = self.k["voltage_limit"]
        return _integrate_unless_winding_up(error, raw, limit), _saturate(raw, limit)

    def continuous(
        self, state: dict[str, ca.SX], reference: dict[str, ca.SX]
    ) -> tuple[dict[str, ca.SX], dict[str, ca.SX]]:
        """Rates of the whole state with the continuous PID; the outputs of `OUTPUTS`
        but the residual and the platform error."""
        theta1, theta1_dot = self.joints(state["p"], state["p_dot"])
        integral_rate, voltage = self.continuous_law(
            state["integral"], reference, theta1, theta1_dot
        )
        rates, tau, lam = self.plant(state, voltage)
        rates["integral"] = integral_rate
        return rates, _outputs(theta1, reference["theta_ref"] - theta1, voltage, tau, lam)

    def sample(
        self, memory: dict[str, ca.SX], theta_ref: ca.SX, measured: ca.SX, v_ff: ca.SX
    ) -> tuple[dict[str, ca.SX], ca.SX]:
        """One sample of the discrete PID (`DISCRETE_LAW`) on the ``measured`` angles: its
        memory (`PID_MEMORY`) after the sample and the voltage it holds until the next."""
        k = self.k
        period, filter_time, limit = k["period"], k["derivative_filter"], k["voltage_limit"]
        error = theta_ref - measured
        differenced = self.weighted("setpoint_weight_d", theta_ref, measured)
        derivative = (
            filter_time * memory["derivative"]
            + self.gain("d", differenced - memory["error_previous"])
        ) / (filter_time + period)
        proportional = self.weighted("setpoint_weight_p", theta_ref, measured)
        raw_without_integral = self.gain("p", proportional) + derivative + v_ff
        raw = self.gain("i", memory["integral"] + period * error) + raw_without_integral
        integral = memory["integral"] + period * _integrate_unless_winding_up(error, raw, limit)
        voltage = _saturate(self.gain("i", integral) + raw_without_integral, limit)
        after = {"integral": integral, "error_previous": differenced, "derivative": derivative}
        return after, voltage

    def weighted(self, weight: str, reference: ca.SX, measured: ca.SX) -> ca.SX:
        """``weight`` r - y, the reference weighted by a setpoint weight; r - y in the ideal
        step, which assumes the plain PID's weights of 1 (`.settings.Setting.ideal`)."""
        if self.structure.ideal:
            return reference - measured
        return self.k[weight] * reference - measured

    def measured(self, theta1: ca.SX, noise: ca.SX, rounding: ca.SX | None = None) -> ca.SX:
        """The angle the discrete controller reads: theta1 plus ``noise_std`` times the
        sample's standard normal draw ``noise``, then an encoder of N = ``encoder_counts``
        counts per revolution, whose zero sits at the limb's ``zero_offset``, rounds the
        angle less the zero to its count, round(m N / (2 pi)) 2 pi / N with halves rounded
        up, and the controller adds its robot's zero back (N = 0: no encoder, the angle
        itself). Given ``rounding``, the reading's offset from the angle at this sample
        instead (the straight-through step; `encoder_rounding`)."""
        k = self.k
        counts = k["encoder_counts"]
        angle = theta1 + k["noise_std"] * noise
        if rounding is not None:
            return angle + rounding
        zero = ca.vertcat(*(self.params[PARAM_NAMES.index(name)] for name in ZERO_OFFSET_NAMES))
        return ca.if_else(counts > 0, controller_reading(angle, counts, zero), angle)

    def delayed(self, voltage: ca.SX, pending: ca.SX) -> tuple[ca.SX, ca.SX]:
        """The voltage a sample applies with a delay of K = ``delay_samples`` controller
        periods, and the delay line after it. ``pending`` holds `MAX_DELAY_SAMPLES` voltages
        (3 each), the one due at the next sample first: K = 0 applies ``voltage`` now; else
        the first pending one, and ``voltage`` joins the line K samples out."""
        delay = self.k["delay_samples"]
        slots = [pending[3 * j : 3 * j + 3] for j in range(MAX_DELAY_SAMPLES)]
        applied = ca.if_else(delay == 0, voltage, slots[0])
        after = [
            ca.if_else(delay == j + 1, voltage, slots[j + 1] if j + 1 < len(slots) else 0)
            for j in range(len(slots))
        ]
        return applied, ca.vertcat(*after)

    def residual(self, p: ca.SX) -> ca.SX:
        """max_i |Gamma_i(p, IK(p))|, m^2."""
        theta, _ = self.f["ik"](p, self.params)
        return ca.mmax(ca.fabs(self.f["constraint"](p, theta[0, :].T, self.params)))


def encoder_reading(angle, counts):
    """The angle an encoder of ``counts`` (> 0) counts per revolution reads: the nearest
    count, halves up, floor(angle N / (2 pi) + 1/2) 2 pi / N; SX or NumPy, operation for
    operation alike (N times the double nearest 1 / (2 pi), as the printer writes a
    division by a constant, then 2 pi / N)."""
    floor = ca.floor if isinstance(angle, ca.SX) else np.floor
    return floor(angle * (counts * (1 / (2 * math.pi))) + 0.5) * (2 * math.pi / counts)


def controller_reading(angle, counts, zero):
    """The angle the controller reads through an encoder of ``counts`` (> 0) whose zero sits
    at ``zero``: the encoder's reading of angle - zero, plus the zero (NumPy or SX, (..., 3),
    rad; `_Loop.measured`'s)."""
    return encoder_reading(angle - zero, counts) + zero


def frictionless(params: ca.SX) -> ca.SX:
    """``params`` with the friction entries of frictionless joints (`Friction()`'s) as
    constants: CasADi then drops every friction term of the dynamics (0 * x, x + 0)."""
    entries = Friction().entries()
    return ca.vertcat(
        *[ca.SX(entries[name]) if name in entries else params[k]
          for k, name in enumerate(PARAM_NAMES)]
    )  # fmt: skip


def _n_params(functions: Mapping[str, ca.Function]) -> int:
    return functions["ik"].nnz_in(1)


def build_rhs(
    structure: LoopStructure, functions: Mapping[str, ca.Function] | None = None
) -> ca.Function:
    """Continuous closed loop as an ODE: (x, r, params, constants) -> x_dot.

    ``r`` stacks `STAGE_REFERENCE` (theta_ref, theta_dot_ref, v_ff) at the time
    of evaluation, for adaptive integrators (`..sim.analysis.adaptive_reference`).
    """
    if structure.mode is not ControllerMode.CONTINUOUS:
        raise ValueError("an ODE right-hand side exists for the continuous controller only")
    functions = functions or model_functions()
    x, state = _symbols("x", structure.state)
    r, reference = _symbols("r", STAGE_REFERENCE)
    params = ca.SX.sym("params", _n_params(functions))
    c, constants = _symbols("constants", structure.constants)
    rates, _ = _Loop(structure, params, constants, functions).continuous(state, reference)
    x_dot = structure.state.join(rates)
    return ca.Function(
        "closed_loop_rhs", [x, r, params, c], [ca.cse(x_dot)],
        ["x", "r", "params", "constants"], ["x_dot"],
    )  # fmt: skip


def build_reference(
    feedforward: bool, functions: Mapping[str, ca.Function] | None = None, friction: bool = True
) -> ca.Function:
    """The joint reference of a task-space point: (r, params) -> ref.

    ``r`` is a `REFERENCE_POINT` (p, p_dot, p_ddot, SI); ``ref`` stacks
    `REFERENCE` (`FEEDFORWARD_REFERENCE` with ``feedforward``: the inverse
    dynamics twice more, so only when a run needs it; without ``friction`` its
    frictionless specialisation, as `LoopStructure.ideal`'s).
    """
    functions = functions or model_functions()
    r, point = _symbols("r", REFERENCE_POINT)
    params = ca.SX.sym("params", _n_params(functions))
    p, p_dot, p_ddot = point["p"], point["p_dot"], point["p_ddot"]
    theta, reach = functions["ik"](p, params)
    parts = {
        "theta1": theta[0, :].T,
        "theta1_dot": functions["jacobian"](p, params) @ p_dot,
        "reach": ca.vec(reach),
    }
    layout = REFERENCE
    if feedforward:
        zero = ca.SX.zeros(3)
        dynamics = params if friction else frictionless(params)
        parts["tau_hold"] = functions["inverse_dynamics"](p, zero, zero, zero, dynamics)[0]
        parts["tau_computed"] = functions["inverse_dynamics"](p, p_dot, p_ddot, zero, dynamics)[0]
        layout = FEEDFORWARD_REFERENCE
    name = reference_map_name(feedforward, friction)
    return ca.Function(name, [r, params], [ca.cse(layout.join(parts))], ["r", "params"], ["ref"])


#: The joint-reference maps the whole-run C carries, as (feedforward, friction): without
#: feedforward the map reads no dynamics, so friction does not matter to it.
REFERENCE_MAPS = ((False, True), (True, True), (True, False))


def reference_map_name(feedforward: bool, friction: bool = True) -> str:
    """The name of the joint-reference point map (its C symbol is ``maryland_points_<name>``):
    with the inverse dynamics for a ``feedforward``, frictionless unless ``friction``."""
    if not feedforward:
        return "joint_reference"
    return "joint_reference_feedforward" + ("" if friction else "_frictionless")


def build_step(
    structure: LoopStructure,
    functions: Mapping[str, ca.Function] | None = None,
    straight_through: bool = False,
) -> ca.Function:
    """The SX function of one RK4 step: (x, u, params, constants) -> (x_next, y).

    ``y`` stacks `OUTPUTS` at the start of the step. ``functions`` are the
    model's SX functions by name (default: the generated ones, from
    ``generated/``; the code generator passes its fresh ones).

    ``straight_through`` (a general discrete structure's): the encoder's rounding enters
    as a fifth input, ``rounding`` (3), its offset from the measured angle at the step's
    sample (`encoder_reading` minus the angle, from the run itself), so that the step's
    derivatives pass straight through it (d theta_m / d theta1 = 1, the feedback kept)
    where the rounding's own derivative is 0 (what the run gradients differentiate).
    """
    functions = functions or model_functions()
    x, x0 = _symbols("x", structure.state)
    u, reference = _symbols("u", structure.inputs)
    params = ca.SX.sym("params", _n_params(functions))
    c, k = _symbols("constants", structure.constants)
    loop = _Loop(structure, params, k, functions)
    rounding = ca.SX.sym("rounding", 3) if straight_through else None
    h = k["dt"]

    if structure.mode is ControllerMode.CONTINUOUS:

        def at(stage: str) -> dict[str, ca.SX]:
            return {name: reference[f"{name}_{stage}"] for name in STAGE_REFERENCE.names}

        y = loop.continuous(x0, at("t0"))[1]  # cse merges it with the first stage
        x_next = rk4(lambda state, stage: loop.continuous(state, at(stage))[0], x0, h)
    else:
        theta1, _ = loop.joints(x0["p"], x0["p_dot"])
        tick = reference["tick"]
        error = reference["theta_ref"] - theta1
        measured = theta1
        if not structure.ideal:  # what the controller sees: the encoder's reading
            measured = loop.measured(theta1, reference["noise"], rounding)
        memory, voltage_new = loop.sample(
            {name: x0[name] for name in PID_MEMORY.names}, reference["theta_ref"], measured,
            reference["v_ff"],
        )  # fmt: skip
        line = x0["voltage_pending"]  # (the ideal step carries it unchanged)
        if not structure.ideal:  # the voltage of K samples ago reaches the motor now
            voltage_new, line_after = loop.delayed(voltage_new, line)
            line = ca.if_else(tick, line_after, line)
        voltage = ca.if_else(tick, voltage_new, x0["voltage_held"])
        controller_next = {
            name: ca.if_else(tick, memory[name], x0[name]) for name in PID_MEMORY.names
        }
        controller_next["voltage_held"] = voltage
        controller_next["voltage_pending"] = line
        plant_state: dict[str, ca.SX] = {
            name: x0[name] for name in ("p", "p_dot", "current") if name in x0
        }

        # The voltage is held over the step: every stage sees the same one.
        x_next = rk4(lambda state, _: loop.plant(state, voltage)[0], plant_state, h)
        x_next.update(controller_next)
        _, tau, lam = loop.plant(plant_state, voltage)
        y = _outputs(theta1, error, voltage, tau, lam)

    if structure.armature and not structure.ideal:  # the driver: within its current limit
        x_next["current"] = _saturate(x_next["current"], k["current_limit"])
    y["residual"] = loop.residual(x0["p"])
    y["position_error"] = reference["p_ref"] - x0["p"]
    inputs, names = [x, u, params, c], ["x", "u", "params", "constants"]
    if rounding is not None:
        inputs, names = [*inputs, rounding], [*names, "rounding"]
    return ca.Function(
        "closed_loop_step", inputs, ca.cse([structure.state.join(x_next), OUTPUTS.join(y)]),
        names, ["x_next", "y"],
    )  # fmt: skip


def _controller_loop(config: dict[str, ca.SX]) -> _Loop:
    """The independent-joint PID's expressions alone (no plant, no model functions)."""
    return _Loop(LoopStructure(ControllerMode.DISCRETE), ca.SX.zeros(0), config, {})


def build_pid_sample() -> ca.Function:
    """The discrete PID's sample alone: (memory, theta_ref, theta1, v_ff, config) ->
    (memory_next, voltage), the loop's law (`_Loop.sample`) on `PID_MEMORY` and
    `PID_CONFIG` vectors, for the C export."""
    memory, memory_parts = _symbols("memory", PID_MEMORY)
    theta_ref, theta1, v_ff = (ca.SX.sym(name, 3) for name in ("theta_ref", "theta1", "v_ff"))
    config, settings = _symbols("config", PID_CONFIG)
    after, voltage = _controller_loop(settings).sample(memory_parts, theta_ref, theta1, v_ff)
    return ca.Function(
        "pid_sample", [memory, theta_ref, theta1, v_ff, config],
        ca.cse([PID_MEMORY.join(after), voltage]),
        ["memory", "theta_ref", "theta1", "v_ff", "config"], ["memory_next", "voltage"],
    )  # fmt: skip


def pid_start(theta_ref: Any, weight_d: Any) -> dict[str, Any]:
    """The discrete PID's memory (`PID_MEMORY`) before its first sample, at the reference's
    first angles ``theta_ref`` (rad; NumPy or CasADi, 3 or (n, 3)) with the setpoint weight
    c = ``weight_d`` ((n, 1) for n runs): no integral, no derivative, and (c - 1) theta_ref
    as the differenced error's memory, so that the first sample differences e(t0) =
    theta_ref - theta_m whatever c, as the plain PID does from a zero memory (not a kick
    of (1 - c) theta_ref / T). c = 1: zero, the memory of every run before the weights."""
    zero = 0.0 * theta_ref
    return {"integral": zero, "error_previous": (weight_d - 1.0) * theta_ref + 0.0,
            "derivative": zero}  # fmt: skip


def build_pid_start() -> ca.Function:
    """`pid_start` on `PID_CONFIG`: (theta_ref, config) -> memory, for the C export."""
    theta_ref = ca.SX.sym("theta_ref", 3)
    config, settings = _symbols("config", PID_CONFIG)
    memory = pid_start(theta_ref, settings["setpoint_weight_d"])
    return ca.Function(
        "pid_start", [theta_ref, config], [PID_MEMORY.join(memory)], ["theta_ref", "config"],
        ["memory"],
    )  # fmt: skip


def build_pid_continuous_law() -> ca.Function:
    """The paper's continuous PID alone (`CONTINUOUS_LAW`): (integral, theta_ref,
    theta_dot_ref, theta1, theta1_dot, v_ff, config) -> (integral_rate, voltage), the loop's
    law (`_Loop.continuous_law`) on a `PID_CONFIG` vector, for python-control's loop
    (`..sim.python_control`) and the C export's sampled step."""
    z, theta_ref, theta_dot_ref, theta1, theta1_dot, v_ff = (
        ca.SX.sym(name, 3) for name in CONTINUOUS_LAW_INPUTS
    )
    config, settings = _symbols("config", PID_CONFIG)
    reference = {"theta_ref": theta_ref, "theta_dot_ref": theta_dot_ref, "v_ff": v_ff}
    rate, voltage = _controller_loop(settings).continuous_law(z, reference, theta1, theta1_dot)
    return ca.Function(
        "pid_continuous_law", [z, theta_ref, theta_dot_ref, theta1, theta1_dot, v_ff, config],
        ca.cse([rate, voltage]), [*CONTINUOUS_LAW_INPUTS, "config"], ["integral_rate", "voltage"],
    )  # fmt: skip


def build_pid_continuous_sample() -> ca.Function:
    """The paper's continuous PID sampled at period T, for a loop that measures the joint
    velocity: (integral, theta_ref, theta_dot_ref, theta1, theta1_dot, v_ff, config) ->
    (integral_next, voltage), `build_pid_continuous_law` with the integral advanced by
    rectangles, z += T rate."""
    inputs = [ca.SX.sym(name, 3) for name in CONTINUOUS_LAW_INPUTS]
    config = ca.SX.sym("config", PID_CONFIG.width)
    rate, voltage = build_pid_continuous_law()(*inputs, config)
    z_next = inputs[0] + config[PID_CONFIG["period"]] * rate
    return ca.Function(
        "pid_continuous_sample", [*inputs, config], ca.cse([z_next, voltage]),
        [*CONTINUOUS_LAW_INPUTS, "config"], ["integral_next", "voltage"],
    )  # fmt: skip


def _environment_symbols(
    functions: Mapping[str, ca.Function],
) -> tuple[ca.SX, dict[str, ca.SX], ca.SX, ca.SX, _Loop]:
    """The environments' graphs' symbols: x (`ENVIRONMENT_STATE`) and its blocks, the
    parameters, the constants (`ENVIRONMENT_CONSTANTS`), and the loop's general plant and
    sensing on them (friction, the driver's torque limit, the encoder and the noise)."""
    x, state = _symbols("x", ENVIRONMENT_STATE)
    params = ca.SX.sym("params", _n_params(functions))
    c, k = _symbols("constants", ENVIRONMENT_CONSTANTS)
    loop = _Loop(LoopStructure(ControllerMode.DISCRETE), params, k, functions)
    return x, state, params, c, loop


def build_environment_step(functions: Mapping[str, ca.Function] | None = None) -> ca.Function:
    """One RK4 step of the plant alone under a voltage held over it: (x, voltage, params,
    constants) -> x_next, on `ENVIRONMENT_STATE` and `ENVIRONMENT_CONSTANTS` (the loop's
    plant, `_Loop.plant`: what the Gymnasium environments step, the action as the voltage)."""
    x, state, params, c, loop = _environment_symbols(functions or model_functions())
    voltage = ca.SX.sym("voltage", 3)
    x_next = rk4(lambda s, _: loop.plant(s, voltage)[0], state, loop.k["dt"])
    return ca.Function(
        "environment_step", [x, voltage, params, c], [ca.cse(ENVIRONMENT_STATE.join(x_next))],
        ["x", "voltage", "params", "constants"], ["x_next"],
    )  # fmt: skip


def build_environment_observation(
    functions: Mapping[str, ca.Function] | None = None,
) -> ca.Function:
    """What the environments observe at a state: (x, noise, params, constants) -> observed
    (`ENVIRONMENT_OBSERVED`), the angle measured as the discrete loop measures it
    (`_Loop.measured`, ``noise`` the sample's standard normal draws)."""
    x, state, params, c, loop = _environment_symbols(functions or model_functions())
    noise = ca.SX.sym("noise", 3)
    theta1, theta1_dot = loop.joints(state["p"], state["p_dot"])
    _, reach = loop.f["ik"](state["p"], params)
    observed = {
        "theta1_measured": loop.measured(theta1, noise), "theta1": theta1,
        "theta1_dot": theta1_dot, "reach": ca.vec(reach),
    }  # fmt: skip
    return ca.Function(
        "environment_observation", [x, noise, params, c],
        [ca.cse(ENVIRONMENT_OBSERVED.join(observed))],
        ["x", "noise", "params", "constants"], ["observed"],
    )  # fmt: skip
