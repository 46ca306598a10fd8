"""Standalone C99 of the model's functions, for a real robot's control loop (``export-c``).

The generated SX functions (``generated/``) are printed statement by
statement (`..model.c_printer`, the printer of the whole-run C, without its
vector packing) as plain ``double`` C99: no CasADi runtime, no allocation,
no recursion, no global mutable state, no work memory (every value is a
local ``const``). Each exported function takes the robot's parameters as a
`maryland_params` struct (its ``v`` array in the order of
`..model.params.PARAM_NAMES`, an index macro per entry), so one build serves
any robot of the architecture; ``maryland_default_params`` holds the exported
robot's values. With ``bake`` the values are folded into the code instead
(constants, fewer operations) and the ``params`` arguments are ignored.

Exported (all return a status, never a silent NaN):

- ``maryland_ik``: theta (3 limbs x theta1, theta2, theta3, rad) of p (m);
  ``MARYLAND_UNREACHABLE_LIMB_1 + i`` names the first limb that cannot reach;
- ``maryland_fk``: p of the actuator angles theta1: the generated Newton
  iteration (a fixed number of steps from the three-sphere seed) with the
  checks `..model.robot.Robot.fk` makes: the residual (no solution), the
  knee-out working mode, the workspace boundary;
- ``maryland_jacobian``: J (row-major, rad/m) with theta1_dot = J p_dot;
- ``maryland_inverse_dynamics``: tau (N m) and lam (N/m) of a platform motion
  and an external force (gravity and computed-torque feedforward);
- ``maryland_forward_dynamics``: p_ddot (m/s^2) and lam of p, p_dot, tau;
- ``maryland_plant_step``: one RK4 step of the plant under torques held over it,
  the simulator's step printed from its own definition (`..loop.graph.rk4` over the
  forward dynamics), every stage's pose checked as ``maryland_ik`` checks one
  (compiled in with ``forward_dynamics``).

- ``maryland_pid_step``: the discrete PID of the simulator with its state
  struct (filtered derivative, conditional-integration anti-windup, voltage
  limit); ``maryland_pid_continuous_step``: the paper's continuous PID sampled
  (the derivative from a measured joint velocity, the integral by rectangles).
  Both laws are printed from the loop's own expressions
  (`..loop.graph.build_pid_sample`, `..loop.graph.build_pid_continuous_sample`),
  like the model functions; only the checks around them are written here.

`example_files` writes ``example_loop.c`` and its ``reference.csv``: the
closed loop of ``maryland simulate --mode discrete`` in C.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..fileio import filled, template
from ..loop.graph import (
    CONTINUOUS_LAW,
    DISCRETE_LAW,
    PID_CONFIG,
    PID_MEMORY,
    build_pid_continuous_sample,
    build_pid_sample,
    build_pid_start,
    rk4,
)
from ..loop.layout import Layout
from ..loop.settings import LOOP_SETTINGS, Rule
from ..loop.structure import PERIOD
from ..model.c_printer import SCALAR_MACROS, read_graph, step_body
from ..model.compiled import load_vm_functions
from ..model.manifest import load_manifest
from ..model.params import PARAM_NAMES, Params
from ..model.robot import FK_MODE_TOL, FK_RESIDUAL_TOL
from ..version import PACKAGE_VERSION

#: The export's file names.
HEADER, SOURCE, README = "maryland_export.h", "maryland_export.c", "README.md"
EXAMPLE, REFERENCE = "example_loop.c", "reference.csv"

#: Status codes the exported functions return (the header defines them).
STATUS_CODES = {
    "MARYLAND_OK": 0,
    "MARYLAND_UNREACHABLE_LIMB_1": 1,
    "MARYLAND_UNREACHABLE_LIMB_2": 2,
    "MARYLAND_UNREACHABLE_LIMB_3": 3,
    "MARYLAND_NOT_FINITE": 4,
    "MARYLAND_FK_NO_SOLUTION": 5,
    "MARYLAND_FK_NOT_KNEE_OUT": 6,
    "MARYLAND_FK_BOUNDARY": 7,
    "MARYLAND_BAD_CONFIG": 8,
}

#: What ``export-c --functions`` chooses from (``pid``: both controller steps).
EXPORTABLE = ("ik", "fk", "jacobian", "inverse_dynamics", "forward_dynamics", "pid")
#: The exported model functions: SX name, and the C names of its inputs and outputs.
_FUNCTIONS = (
    ("ik", ("p", "params"), ("theta", "reach")),
    ("fk", ("theta1", "params"), ("p", "residual")),
    ("jacobian", ("p", "params"), ("J",)),
    ("inverse_dynamics", ("p", "p_dot", "p_ddot", "f_ext", "params"), ("tau", "lam")),
    ("forward_dynamics", ("p", "p_dot", "tau", "f_ext", "params"), ("p_ddot", "lam")),
)


def export_c(
    params: Params, bake: bool = False, functions: Sequence[str] = EXPORTABLE
) -> dict[str, bytes]:
    """The export's files (name -> bytes): header, source and README, for ``params``.

    Parameters
    ----------
    bake : bool
        Fold the parameters into the code as constants (fewer operations); the
        functions keep their signature and ignore their ``params`` argument
        (it may be NULL).
    functions : sequence of str
        Which of `EXPORTABLE` to compile in (``MARYLAND_WITH_<NAME>`` in the
        header; the others' code stays in the file, switched off). ``ik`` is
        always in: every other function checks its pose with it.

    The bytes depend only on the generated functions, the parameters and the
    arguments, and the package version: an export is reproducible byte for byte.

    Raises
    ------
    ParameterError
        An unknown function name.
    """
    unknown = sorted(set(functions) - set(EXPORTABLE))
    if unknown:
        raise ParameterError(f"functions {unknown}: valid: {', '.join(EXPORTABLE)}")
    selected = {"ik", *functions}
    graphs = load_vm_functions(load_manifest())
    if bake:
        graphs = {name: _baked(graphs[name], params) for name, _, _ in _FUNCTIONS}
    raw = "\n".join(_raw_function(graphs[name], ins, outs) for name, ins, outs in _FUNCTIONS)
    step = plant_step(graphs["forward_dynamics"], graphs["ik"])
    raw += "\n" + _raw_function(step, step.name_in(), step.name_out(), _SWITCH["plant_step"])
    laws = [build_pid_sample(), build_pid_continuous_sample(), build_pid_start()]
    raw += "\n" + "\n".join(_raw_function(f, f.name_in(), f.name_out(), "pid") for f in laws)
    counts = {name: graphs[name].n_instructions() for name, _, _ in _FUNCTIONS}
    counts["plant_step"] = step.n_instructions()
    source = _source(params, raw, bake)
    switches = "\n".join(
        f"#define MARYLAND_WITH_{name.upper()} {int(name in selected)}" for name in EXPORTABLE
    )
    return {
        HEADER: _header(params, counts, bake, switches).encode(),
        SOURCE: source.encode(),
        README: _readme(
            params, {n: c for n, c in counts.items() if _SWITCH.get(n, n) in selected}, bake
        ).encode(),
    }


def _baked(function: ca.Function, params: Params) -> ca.Function:
    """``function`` with its ``params`` input replaced by the values (SX folds the constants);
    the input stays in the signature, unread."""
    inputs = [
        ca.SX.sym(function.name_in(k), function.sparsity_in(k)) for k in range(function.n_in())
    ]
    at: list[ca.SX | ca.DM] = list(inputs)
    at[function.index_in("params")] = ca.DM(params.vector())
    return ca.Function(
        function.name(), inputs, function.call(at), function.name_in(), function.name_out()
    )


#: The exported functions compiled in with another's switch (the plant step needs the
#: forward dynamics, and is compiled in with it).
_SWITCH = {"plant_step": "forward_dynamics"}

#: The RK4 stages whose poses `plant_step` reports: t0, two at t_half, t1.
RK4_STAGES = 4


def plant_step(forward_dynamics: ca.Function, ik: ca.Function) -> ca.Function:
    """One RK4 step of the plant over ``h`` (s) under torques ``tau`` held over it.

    `..loop.graph.rk4` over ``forward_dynamics`` (the loop's own step), as one SX
    function: inputs ``p``, ``p_dot``, ``tau``, ``f_ext``, ``h``, ``params``;
    outputs ``p_next``, ``p_dot_next``, the pose of each of the `RK4_STAGES` stages
    (``stages``, 3 x 4 column-major: the IK's input there) and the IK's ``reach`` at
    each (6 x 4), so the C can check every stage as ``maryland_ik`` checks one.
    """
    names = [forward_dynamics.name_in(k) for k in range(forward_dynamics.n_in())]
    symbols = {name: ca.SX.sym(name, forward_dynamics.sparsity_in(name)) for name in names}
    h = ca.SX.sym("h")
    stages: list[ca.SX] = []
    reach: list[ca.SX] = []

    def rates(state: dict[str, ca.SX], stage: str) -> dict[str, ca.SX]:
        del stage  # the torques are held over the step
        stages.append(state["p"])
        reach.append(ik(state["p"], symbols["params"])[1])
        at = {**symbols, "p": state["p"], "p_dot": state["p_dot"]}
        p_ddot = forward_dynamics(*(at[name] for name in names))[0]
        return {"p": state["p_dot"], "p_dot": p_ddot}

    after = rk4(rates, {"p": symbols["p"], "p_dot": symbols["p_dot"]}, h)
    inputs = [symbols["p"], symbols["p_dot"], symbols["tau"], symbols["f_ext"], h,
              symbols["params"]]  # fmt: skip
    return ca.Function(
        "plant_step",
        inputs,
        [after["p"], after["p_dot"], ca.horzcat(*stages), ca.horzcat(*reach)],
        ["p", "p_dot", "tau", "f_ext", "h", "params"],
        ["p_next", "p_dot_next", "stages", "reach"],
    )


def _raw_function(
    function: ca.Function, inputs: Sequence[str], outputs: Sequence[str], switch: str = ""
) -> str:
    """The SX function as a static C function of plain arrays (column-major, as CasADi's),
    compiled in under ``MARYLAND_WITH_<switch>`` (default its own name; the IK always)."""
    body = step_body(read_graph(function), inputs, outputs, pack=False, exact=True)
    arguments = [f"const double *{name}" for name in inputs] + [
        f"double *{name}" for name in outputs
    ]
    unused = "".join(f"  (void){name};\n" for name in (*inputs, *outputs))  # some read no entry
    name = function.name()
    code = (
        f"/* {name}: {function.n_instructions()} instructions */\n"
        f"static void raw_{name}({', '.join(arguments)}) {{\n{unused}{body}\n}}\n"
    )
    switch = switch or name
    return code if name == "ik" else f"#if MARYLAND_WITH_{switch.upper()}\n{code}#endif\n"


def _finite(name: str, size: int) -> str:
    return f"all_finite({name}, {size})"


def _header(params: Params, counts: dict[str, int], bake: bool, switches: str) -> str:
    indices = "\n".join(
        f"#define MARYLAND_P_{name.upper()} {k}" for k, name in enumerate(PARAM_NAMES)
    )
    codes = "\n".join(f"#define {name} {value}" for name, value in STATUS_CODES.items())
    discrete_comment = _comment(
        "The discrete PID of `maryland simulate --mode discrete`, one call per sample of "
        f"period T, e = theta_ref - theta1: {DISCRETE_LAW}; the integral is held per channel "
        "while its voltage saturates in the direction e pushes (anti-windup)."
    )
    continuous_comment = _comment(
        "The continuous PID of `maryland simulate` (the paper's), sampled: with a measured or "
        f"estimated joint velocity theta1_dot, {CONTINUOUS_LAW}, then z += T e (held per "
        "channel while saturated in the direction e pushes). The derivative filter and "
        "error_previous/derivative of the state are unused."
    )
    return filled(
        template(__file__, "maryland_export.h.in"),
        {
            "VERSION": PACKAGE_VERSION,
            "ROBOT": params.name,
            "N_PARAMS": len(PARAM_NAMES),
            "BAKED": int(bake),
            "SWITCHES": switches,
            "PARAM_INDICES": indices,
            "STATUS_CODES": codes,
            "COUNT_IK": counts["ik"],
            "COUNT_FK": counts["fk"],
            "FK_RESIDUAL_TOL": f"{FK_RESIDUAL_TOL:g}",
            "FK_MODE_TOL": f"{FK_MODE_TOL:g}",
            "COUNT_JACOBIAN": counts["jacobian"],
            "COUNT_INVERSE_DYNAMICS": counts["inverse_dynamics"],
            "COUNT_FORWARD_DYNAMICS": counts["forward_dynamics"],
            "COUNT_PLANT_STEP": counts["plant_step"],
            "DISCRETE_PID_COMMENT": discrete_comment,
            "CONFIG_FIELDS": _config_fields(),
            "CONTINUOUS_PID_COMMENT": continuous_comment,
        },
    )


def _source(params: Params, raw: str, bake: bool) -> str:
    vector = "NULL" if bake else "params->v"  # baked, the raw functions read no parameter
    pairs = zip(PARAM_NAMES, params.vector(), strict=True)
    values = ",\n    ".join(f"{_c_number(value)} /* {name} */" for name, value in pairs)
    return filled(
        template(__file__, "maryland_export.c.in"),
        {
            "VERSION": PACKAGE_VERSION,
            "SCALAR_MACROS": SCALAR_MACROS,
            "DEFAULT_PARAMS": values,
            "RAW_FUNCTIONS": raw,
            "VECTOR": vector,
            "FK_RESIDUAL_TOL": f"{FK_RESIDUAL_TOL!r}",
            "FK_MODE_TOL": f"{FK_MODE_TOL!r}",
            "RK4_STAGES": RK4_STAGES,
            "CONFIG_CHECKS": _config_checks(),
            "CONFIG_WIDTH": PID_CONFIG.width,
            "PACK_CONFIG": _pack("config", PID_CONFIG, "c->"),
            "MEMORY_WIDTH": PID_MEMORY.width,
            "UNPACK_MEMORY": _unpack("memory", PID_MEMORY, "state->"),
            "PACK_MEMORY": _pack("memory", PID_MEMORY, "state->"),
            "UNPACK_MEMORY_NEXT": _unpack("memory_next", PID_MEMORY, "state->"),
        },
    )


def _config_entries() -> list[tuple[str, str, Rule]]:
    """The PID settings of the export's ``maryland_pid_config``, in `PID_CONFIG` order: each
    one's name, unit and rule (the period's is the sample period's)."""
    return [
        (name, "s", Rule.POSITIVE) if name == PERIOD[0]
        else (name, LOOP_SETTINGS[name].unit, LOOP_SETTINGS[name].rule)
        for name in PID_CONFIG.names
    ]  # fmt: skip


def _config_fields() -> str:
    """``maryland_pid_config``'s fields, a line each with its unit and rule."""
    lines = [f"  double {name}; /* {'T, ' if name == PERIOD[0] else ''}{unit}: {rule.value} */"
             for name, unit, rule in _config_entries()]  # fmt: skip
    return "\n".join(lines)


def _config_checks() -> str:
    """The C condition that a ``maryland_pid_config *c`` meets every setting's rule."""
    return " &&\n         ".join(rule.c_check(f"c->{name}") for name, _, rule in _config_entries())


def _pack(vector: str, layout: Layout, owner: str) -> str:
    """C that fills ``vector`` from the struct fields named as ``layout``'s blocks."""
    lines = []
    for name, block in layout.slices.items():
        width = block.stop - block.start
        if width == 1:
            lines.append(f"  {vector}[{block.start}] = {owner}{name};")
        else:
            lines.append(
                f"  memcpy({vector} + {block.start}, {owner}{name}, {width} * sizeof(double));"
            )
    return "\n".join(lines)


def _unpack(vector: str, layout: Layout, owner: str) -> str:
    """C that copies ``vector``'s blocks back into the struct fields named as they are."""
    return "\n".join(
        f"  memcpy({owner}{name}, {vector} + {block.start}, "
        f"{block.stop - block.start} * sizeof(double));"
        for name, block in layout.slices.items()
    )


def _comment(text: str) -> str:
    """``text`` as a C comment of lines within 92 columns."""
    lines = textwrap.wrap(text, 88)
    return "/* " + "\n * ".join(lines) + " */"


def _c_number(value: float) -> str:
    """A double as C99 source: its shortest round-trip digits, NAN (unknown masses) or
    INFINITY (no voltage limit)."""
    value = float(value)
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return repr(value)


def config_initializer(values: Mapping[str, float | str]) -> str:
    """A ``maryland_pid_config`` initializer (C99 designated) of ``values`` by `PID_CONFIG`
    name: a number each (its C digits) or a C expression (a str)."""
    entries = (
        f".{name} = {value if isinstance(value, str) else _c_number(value)}"
        for name, value in ((name, values[name]) for name in PID_CONFIG.names)
    )
    return "{" + ", ".join(entries) + "}"


@dataclass(frozen=True)
class ExampleLoop:
    """What the example's closed loop runs: the discrete PID and the ideal motor.

    Attributes
    ----------
    case : str
        A line naming the robot, trajectory and controller (the example's comment).
    step : float, s
        RK4 step.
    period_steps : int
        Steps per controller sample.
    K_m : float, N m/V
    config : dict of str to float
        The PID's settings by name, `PID_CONFIG`'s but the period (which is
        ``period_steps`` steps).
    encoder_counts : int
        The encoders the PID reads the angles from, counts per revolution (0: the
        angle as it is).
    delay_samples : int
        Controller periods from a measurement to its voltage at the motor.
    """

    case: str
    step: float
    period_steps: int
    K_m: float
    config: dict[str, float]
    encoder_counts: int = 0
    delay_samples: int = 0


def example_files(
    loop: ExampleLoop, t: np.ndarray, theta_ref: np.ndarray, v_ff: np.ndarray, p_ref: np.ndarray
) -> dict[str, bytes]:
    """``example_loop.c`` and its ``reference.csv``: the closed loop of ``loop`` in C.

    The example runs what ``maryland simulate --mode discrete`` runs, step for
    step: the exported IK and discrete PID each controller sample on the angles
    an encoder reads (`..loop.graph`'s rounding), its voltage applied after the
    delay (held between samples), tau = K_m V, RK4 on the exported forward
    dynamics (with the robot's joint friction), at rest on the reference's first
    point. The reference (t in s, theta_ref
    in rad, v_ff in V, p_ref in m, each (N + 1,) or (N + 1, 3), one row per
    step) comes from a CSV, as a real loop's comes from its planner; the
    example prints t, p, theta1, the voltages and torques as CSV.
    """
    table = np.column_stack([t, theta_ref, v_ff, p_ref])
    header = ",".join(
        ["t", *(f"theta_ref_{i}" for i in (1, 2, 3)), *(f"v_ff_{i}" for i in (1, 2, 3)),
         *(f"p_ref_{a}" for a in "xyz")]
    )  # fmt: skip
    rows = "\n".join(",".join(repr(float(v)) for v in row) for row in table)
    constants = {
        "STEP": _c_number(loop.step),
        "PERIOD_STEPS": str(int(loop.period_steps)),
        "K_M": _c_number(loop.K_m),
        **{name.upper(): _c_number(value) for name, value in loop.config.items()},
        "ENCODER_COUNTS": str(int(loop.encoder_counts)),
        "DELAY_SAMPLES": str(int(loop.delay_samples)),
    }
    defines = "\n".join(f"#define {name} {value}" for name, value in constants.items())
    config = config_initializer(
        {name: "PERIOD_STEPS * STEP" if name == PERIOD[0] else name.upper()
         for name in PID_CONFIG.names}
    )  # fmt: skip
    source = (
        _EXAMPLE.replace("@DEFINES@", defines).replace("@CASE@", loop.case)
        .replace("@CONFIG@", config)
    )  # fmt: skip
    return {EXAMPLE: source.encode(), REFERENCE: (header + "\n" + rows + "\n").encode()}


_EXAMPLE = template(__file__, "example_loop.c.in")


_STRUCT_NOTE = """Parameters come as a `maryland_params` struct (`v[MARYLAND_P_A_1]` ...);
`maryland_default_params` holds this robot's values."""
_BAKED_NOTE = """The parameters are baked in (`MARYLAND_BAKED` is 1): the code computes with
this robot's values as constants, and every `params` argument is ignored (pass
NULL or `&maryland_default_params`)."""


def _readme(params: Params, counts: dict[str, int], bake: bool) -> str:
    table = "\n".join(f"| `maryland_{name}` | {count} |" for name, count in counts.items())
    return f"""# maryland C export: {params.name}

Exported by maryland {PACKAGE_VERSION}: the kinematics and dynamics of the Maryland
(Tsai-Stamper) architecture as standalone C99, printed from the same generated
functions the Python package calls. No CasADi, no allocation, no recursion, no
global mutable state; every function is reentrant and needs no work memory
(`MARYLAND_WORK_BYTES` is 0). See `maryland_export.h` for units and shapes.

Build:

    cc -std=c99 -O2 -Wall -Wextra -Werror -c maryland_export.c
    cc -std=c99 -O2 your_loop.c maryland_export.o -lm

and, where the export wrote `example_loop.c` (the closed loop of `maryland simulate
--mode discrete` in C, reading `reference.csv`):

    cc -std=c99 -O2 -Wall -Wextra -Werror example_loop.c maryland_export.c -lm -o example_loop
    ./example_loop reference.csv > run.csv

Its run is `maryland simulate`'s: to the bit where simulate takes its general step
(measured on x86-64 with 14-bit encoders and delay, with setpoint weights, and with
friction, encoders and delay), to rounding (1e-9) for the ideal robot and sensors, whose
step contracts a * b + c. The export computes exp, sin, cos and atan2 with the simulator's
own routines (their polynomials in C99's `fma`, one rounding in every libm: one instruction
where the CPU has FMA and the compiler knows it, e.g. `-march=native`, a slower library call
otherwise) and divides as it does; both are plain IEEE double operations, so keep the
compiler from fusing a * b + c into an FMA (GCC's `-std=c99` does, its default GNU mode
on a CPU with FMA does not; clang fuses in every mode unless given `-ffp-contract=off`)
and from keeping x87 excess precision (a 32-bit x86 build needs `-msse2 -mfpmath=sse`).

`MARYLAND_WITH_<NAME>` in the header says which functions are compiled in.

{_BAKED_NOTE if bake else _STRUCT_NOTE} Every function returns
`MARYLAND_OK` (0), `MARYLAND_UNREACHABLE_LIMB_1..3` for a pose the named limb
cannot reach, or `MARYLAND_NOT_FINITE`.

| function | operations (SX instructions) |
| --- | --- |
{table}
"""
