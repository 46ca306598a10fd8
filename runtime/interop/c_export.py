"""Standalone C99 of the model's functions, for a real robot's control loop (``export-c``).

The generated SX functions (``generated/``) are printed statement by
statement (`..model.c_printer`, the printer of the whole-run C, without its
vector packing) as plain ``double`` C99: no CasADi runtime, no allocation,
no recursion, no global mutable state, no work memory (every value is a
local ``const``). Each exported function takes the robot's parameters as a
`maryland_params` struct (its ``v`` array in the order of
`..model.params.PARAM_NAMES`, an index macro per entry), so one build serves
any robot of the architecture; ``maryland_default_params`` holds the exported
robot's values ("baked" into the library as a constant).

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
- ``maryland_forward_dynamics``: p_ddot (m/s^2) and lam of p, p_dot, tau.

Not exported yet: the controller step and an example loop.
"""

from __future__ import annotations

import math

import casadi as ca

from ..model.c_printer import read_graph, step_body
from ..model.compiled import load_vm_functions
from ..model.manifest import load_manifest
from ..model.params import PARAM_NAMES, Params
from ..model.robot import FK_MODE_TOL, FK_RESIDUAL_TOL
from ..version import PACKAGE_VERSION

#: The export's file names.
HEADER, SOURCE, README = "maryland_export.h", "maryland_export.c", "README.md"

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
}

#: The macros of the printed statements, for plain C99 doubles.
_MACROS = r"""typedef double T;
#define LOAD(a, j) ((a)[j])
#define STORE(a, j, v) ((a)[j] = (v))
#define SPLAT(c) (c)
#define LT(a, b) ((a) < (b) ? 1.0 : 0.0)
#define LE(a, b) ((a) <= (b) ? 1.0 : 0.0)
#define EQ(a, b) ((a) == (b) ? 1.0 : 0.0)
#define NE(a, b) ((a) != (b) ? 1.0 : 0.0)
#define NOT(a) ((a) == 0.0 ? 1.0 : 0.0)
#define AND(a, b) (((a) != 0.0 && (b) != 0.0) ? 1.0 : 0.0)
#define OR(a, b) (((a) != 0.0 || (b) != 0.0) ? 1.0 : 0.0)
#define IF_ELSE_ZERO(c, x) ((c) != 0.0 ? (x) : 0.0)
#define FMIN(a, b) fmin(a, b)
#define FMAX(a, b) fmax(a, b)
#define SQRT(a) sqrt(a)
#define FABS(a) fabs(a)
#define SIN(a) sin(a)
#define COS(a) cos(a)
#define ATAN2(a, b) atan2(a, b)
#define ACOS(a) acos(a)
"""

#: The exported model functions: SX name, and the C names of its inputs and outputs.
_FUNCTIONS = (
    ("ik", ("p", "params"), ("theta", "reach")),
    ("fk", ("theta1", "params"), ("p", "residual")),
    ("jacobian", ("p", "params"), ("J",)),
    ("inverse_dynamics", ("p", "p_dot", "p_ddot", "f_ext", "params"), ("tau", "lam")),
    ("forward_dynamics", ("p", "p_dot", "tau", "f_ext", "params"), ("p_ddot", "lam")),
)


def export_c(params: Params) -> dict[str, bytes]:
    """The export's files (name -> bytes): header, source and README, for ``params``.

    The bytes depend only on the generated functions, the parameters and the
    package version: an export is reproducible byte for byte.
    """
    functions = load_vm_functions(load_manifest())
    raw = "\n".join(_raw_function(functions[name], ins, outs) for name, ins, outs in _FUNCTIONS)
    counts = {name: functions[name].n_instructions() for name, _, _ in _FUNCTIONS}
    return {
        HEADER: _header(params, counts).encode(),
        SOURCE: _source(params, raw).encode(),
        README: _readme(params, counts).encode(),
    }


def _raw_function(function: ca.Function, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> str:
    """The SX function as a static C function of plain arrays (column-major, as CasADi's)."""
    body = step_body(read_graph(function), inputs, outputs, pack=False)
    arguments = [f"const double *{name}" for name in inputs] + [
        f"double *{name}" for name in outputs
    ]
    unused = "".join(f"  (void){name};\n" for name in (*inputs, *outputs))  # some read no entry
    return (
        f"/* {function.name()}: {function.n_instructions()} instructions */\n"
        f"static void raw_{function.name()}({', '.join(arguments)}) {{\n{unused}{body}\n}}\n"
    )


def _finite(name: str, size: int) -> str:
    return f"all_finite({name}, {size})"


def _header(params: Params, counts: dict[str, int]) -> str:
    indices = "\n".join(
        f"#define MARYLAND_P_{name.upper()} {k}" for k, name in enumerate(PARAM_NAMES)
    )
    codes = "\n".join(f"#define {name} {value}" for name, value in STATUS_CODES.items())
    return f"""/* maryland_export.h: standalone C99 kinematics and dynamics of the Maryland
 * (Tsai-Stamper) manipulator architecture, exported by maryland {PACKAGE_VERSION} for the
 * robot "{params.name}". SI units throughout; see README.md. Reentrant: no global mutable
 * state, no allocation, no work memory (MARYLAND_WORK_BYTES is 0).
 */
#ifndef MARYLAND_EXPORT_H
#define MARYLAND_EXPORT_H

#define MARYLAND_N_PARAMS {len(PARAM_NAMES)}
#define MARYLAND_WORK_BYTES 0

/* The robot: v[MARYLAND_P_...] in m, kg, kg m^2 and m/s^2; limb i's angle phi_i as
 * (cos, sin). */
typedef struct {{
  double v[MARYLAND_N_PARAMS];
}} maryland_params;

{indices}

/* The exported robot's parameters. */
extern const maryland_params maryland_default_params;

/* Status codes: 0 is success. */
{codes}

/* Inverse kinematics ({counts["ik"]} instructions): theta[3 * limb + k] for limb 0..2 and
 * k = 0, 1, 2 (theta1, theta2, theta3, rad) of the platform position p (m), knee out.
 * Returns MARYLAND_UNREACHABLE_LIMB_1 + i for the first limb i that cannot reach p. */
int maryland_ik(const maryland_params *params, const double p[3], double theta[9]);

/* Forward kinematics ({counts["fk"]} instructions, Newton's steps unrolled): the platform
 * position p (m) of the actuator angles theta1 (rad). Returns MARYLAND_FK_NO_SOLUTION when
 * the constraints' residual stays above {FK_RESIDUAL_TOL:g} m^2, MARYLAND_FK_NOT_KNEE_OUT
 * when the solution is not the knee-out working mode (its IK differs by more than
 * {FK_MODE_TOL:g} rad), MARYLAND_FK_BOUNDARY on the workspace boundary (a singular pose). */
int maryland_fk(const maryland_params *params, const double theta1[3], double p[3]);

/* The Jacobian ({counts["jacobian"]} instructions): J[3 * i + j] = d theta1_i / d p_j (rad/m),
 * row-major, with theta1_dot = J p_dot. */
int maryland_jacobian(const maryland_params *params, const double p[3], double J[9]);

/* Inverse dynamics ({counts["inverse_dynamics"]} instructions): the motor torques tau (N m)
 * and constraint multipliers lam (N/m) of the platform motion p, p_dot, p_ddot (m, m/s,
 * m/s^2) under the external force f_ext (N, may be NULL for none). With p_dot = p_ddot = 0
 * and f_ext = NULL, tau is the gravity feedforward. */
int maryland_inverse_dynamics(const maryland_params *params, const double p[3],
                              const double p_dot[3], const double p_ddot[3],
                              const double f_ext[3], double tau[3], double lam[3]);

/* Forward dynamics ({counts["forward_dynamics"]} instructions): the platform acceleration
 * p_ddot (m/s^2) and lam (N/m) of p, p_dot and the torques tau (f_ext may be NULL). */
int maryland_forward_dynamics(const maryland_params *params, const double p[3],
                              const double p_dot[3], const double tau[3],
                              const double f_ext[3], double p_ddot[3], double lam[3]);

#endif
"""


def _source(params: Params, raw: str) -> str:
    pairs = zip(PARAM_NAMES, params.vector(), strict=True)
    values = ",\n    ".join(f"{_c_number(value)} /* {name} */" for name, value in pairs)
    return f"""/* maryland_export.c (maryland {PACKAGE_VERSION}): export again, do not edit.
 * Build: cc -std=c99 -O2 -Wall -Wextra -Werror -c maryland_export.c */
#include "maryland_export.h"

#include <math.h>
#include <stddef.h>

{_MACROS}
const maryland_params maryland_default_params = {{{{
    {values}
}}}};

static int all_finite(const double *values, int n) {{
  for (int k = 0; k < n; ++k) {{
    if (!isfinite(values[k])) return 0;
  }}
  return 1;
}}

static const double no_force[3] = {{0.0, 0.0, 0.0}};

{raw}
int maryland_ik(const maryland_params *params, const double p[3], double theta[9]) {{
  double reach[6];
  if (!{_finite("p", 3)}) return MARYLAND_NOT_FINITE;
  raw_ik(p, params->v, theta, reach);
  for (int limb = 0; limb < 3; ++limb) {{
    /* reach: (cos theta3, cos theta2) per limb; reachable where both are in [-1, 1] */
    if (!(fabs(reach[2 * limb]) <= 1.0 && fabs(reach[2 * limb + 1]) <= 1.0)) {{
      return MARYLAND_UNREACHABLE_LIMB_1 + limb;
    }}
  }}
  return {_finite("theta", 9)} ? MARYLAND_OK : MARYLAND_NOT_FINITE;
}}

int maryland_fk(const maryland_params *params, const double theta1[3], double p[3]) {{
  double residual, theta[9];
  if (!{_finite("theta1", 3)}) return MARYLAND_NOT_FINITE;
  raw_fk(theta1, params->v, p, &residual);
  if (!({_finite("p", 3)} && residual <= {FK_RESIDUAL_TOL!r})) return MARYLAND_FK_NO_SOLUTION;
  if (maryland_ik(params, p, theta) != MARYLAND_OK) return MARYLAND_FK_BOUNDARY;
  for (int limb = 0; limb < 3; ++limb) {{
    if (!(fabs(theta[3 * limb] - theta1[limb]) <= {FK_MODE_TOL!r})) return MARYLAND_FK_NOT_KNEE_OUT;
  }}
  return MARYLAND_OK;
}}

int maryland_jacobian(const maryland_params *params, const double p[3], double J[9]) {{
  double theta[9], column_major[9];
  int status = maryland_ik(params, p, theta);
  if (status != MARYLAND_OK) return status;
  raw_jacobian(p, params->v, column_major);
  for (int i = 0; i < 3; ++i) {{
    for (int j = 0; j < 3; ++j) J[3 * i + j] = column_major[3 * j + i];
  }}
  return {_finite("J", 9)} ? MARYLAND_OK : MARYLAND_NOT_FINITE;
}}

int maryland_inverse_dynamics(const maryland_params *params, const double p[3],
                              const double p_dot[3], const double p_ddot[3],
                              const double f_ext[3], double tau[3], double lam[3]) {{
  double theta[9];
  int status = maryland_ik(params, p, theta);
  if (status != MARYLAND_OK) return status;
  raw_inverse_dynamics(p, p_dot, p_ddot, f_ext ? f_ext : no_force, params->v, tau, lam);
  return {_finite("tau", 3)} && {_finite("lam", 3)} ? MARYLAND_OK : MARYLAND_NOT_FINITE;
}}

int maryland_forward_dynamics(const maryland_params *params, const double p[3],
                              const double p_dot[3], const double tau[3],
                              const double f_ext[3], double p_ddot[3], double lam[3]) {{
  double theta[9];
  int status = maryland_ik(params, p, theta);
  if (status != MARYLAND_OK) return status;
  raw_forward_dynamics(p, p_dot, tau, f_ext ? f_ext : no_force, params->v, p_ddot, lam);
  return {_finite("p_ddot", 3)} && {_finite("lam", 3)} ? MARYLAND_OK : MARYLAND_NOT_FINITE;
}}
"""


def _c_number(value: float) -> str:
    """A double as C99 source: its shortest round-trip digits, or NAN (unknown masses)."""
    value = float(value)
    return "NAN" if math.isnan(value) else repr(value)


def _readme(params: Params, counts: dict[str, int]) -> str:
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

Parameters come as a `maryland_params` struct (`v[MARYLAND_P_A]` ...);
`maryland_default_params` holds this robot's values. Every function returns
`MARYLAND_OK` (0), `MARYLAND_UNREACHABLE_LIMB_1..3` for a pose the named limb
cannot reach, or `MARYLAND_NOT_FINITE`.

| function | operations (SX instructions) |
| --- | --- |
{table}
"""
