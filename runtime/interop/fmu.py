"""An FMI 2.0 co-simulation FMU of the plant, built from the standalone C export (``export-fmu``).

The FMU (a zip) holds ``modelDescription.xml``, the C of `.c_export` (the
IK and the forward dynamics, with friction) with a wrapper of the FMI 2.0
co-simulation functions (`WRAPPER`) under ``sources/``, and their shared
library for this platform under ``binaries/<platform>/`` (Linux x86-64:
``linux64``). Another platform builds the same sources: `build_command`
prints the line, and the model description lists them (``SourceFiles``, which
FMPy's ``compile_platform_binary`` reads).

The model, with value references in `variables` order:

- parameters: the robot's vector (`..model.params.PARAM_NAMES`, SI), its geometry fixed
  (set before the initialisation; each limb's cos and sin of phi a unit pair) and its
  masses, gravity and friction tunable, each held to a parameter file's bounds
  (`..model.params.FIELD_BOUNDS`) at the initialisation and at every step; with voltage
  inputs ``K_m`` (N m/V, > 0); ``step`` (s, the internal RK4 step), tunable; the start
  ``p0_x..z`` (m) and ``p_dot0_x..z`` (m/s), fixed;
- inputs: ``tau_1..3`` (N m), or ``voltage_1..3`` (V, tau = K_m V), held over each
  communication step (the zero-order hold of a sampled controller; the importer's step:
  FMPy's ``output_interval``); their start values hold the platform at rest at the
  start (the gravity torques there), so the default experiment stays put;
- outputs: ``theta1_1..3`` (rad), ``p_x..z`` (m), ``p_dot_x..z`` (m/s) at the step's end.

``fmi2DoStep`` from t over H takes ceil(H / step) RK4 steps of H / that count (one of
``step`` when H is ``step``), the formula of the simulator's (`..loop.graph._rk4`), on
x = (p, p_dot), x_dot = (p_dot, p_ddot(p, p_dot, tau)); a pose the IK cannot reach ends
the step with fmi2Error and a logged reason, as does a call out of FMI 2.0's order (a
step before the initialisation ends, say). Not offered: FMU state get/set and
directional derivatives (the flags say so).
"""

from __future__ import annotations

import hashlib
import io
import math
import platform
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..errors import ModelBuildError, ParameterError
from ..model.compiled import find_compiler
from ..model.params import (
    FIELD_BOUNDS,
    FIELD_UNITS,
    FRICTION_UNITS,
    MASS_NAMES,
    PARAM_NAMES,
    Params,
    field_key,
)
from ..model.robot import Robot
from ..version import PACKAGE_VERSION
from .c_export import HEADER, SOURCE, export_c

#: The FMU's model identifier: its library's and its functions' name.
MODEL_IDENTIFIER = "maryland_plant"
#: The wrapper's file name among the sources.
WRAPPER_SOURCE = "maryland_fmu.c"
#: What the inputs can be, as `..model.robot.Robot.nlsys` names them.
INPUT_KINDS = ("tau", "voltage")
#: The internal RK4 step's default, s, and the default experiment's length, s.
DEFAULT_STEP, DEFAULT_STOP_TIME = 1e-3, 1.0
#: The compiler's line for the FMU's library (the sources' folder as the working one).
BUILD_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden")
#: The platform folder (FMI 2.0's names) and the library's suffix, by (system, machine).
PLATFORMS = {("Linux", "x86_64"): ("linux64", ".so"), ("Darwin", "x86_64"): ("darwin64", ".dylib")}
#: The parameter vector's geometry (its entries before the masses): fixed in the FMU.
GEOMETRY = PARAM_NAMES[: PARAM_NAMES.index(MASS_NAMES[0])]
#: Every entry's date in the zip.
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class Variable:
    """One scalar variable of the model description."""

    name: str
    causality: str  # parameter, input or output
    variability: str  # fixed, tunable or continuous
    start: float | None
    unit: str
    description: str


def _unit(name: str) -> str:
    """The FMI unit name of parameter vector entry ``name`` ("" for cos and sin of phi)."""
    if name.startswith(("cos_phi", "sin_phi")):
        return ""
    unit = FRICTION_UNITS.get(name) or FIELD_UNITS[field_key(name)]
    return unit.replace(" ", ".").replace("^", "")  # kg m^2 -> kg.m2


def _bound(name: str) -> int:
    """Parameter vector entry ``name``'s bound as the wrapper checks it: 1 > 0, 0 >= 0, -1
    any finite value (cos and sin of phi: any, their pair checked as a unit vector)."""
    return {"pos": 1, "nonneg": 0, None: -1}[FIELD_BOUNDS.get(field_key(name))]


def variables(params: Params, inputs: str, K_m: float | None, start: np.ndarray) -> list[Variable]:
    """The model's variables in value-reference order (the wrapper's ``VR_`` macros)."""
    values = params.vector()
    listed = [
        Variable(name, "parameter", "fixed" if name in GEOMETRY else "tunable",
                 float(values[k]), _unit(name), f"the robot's parameter vector, entry {k}")
        for k, name in enumerate(PARAM_NAMES)
    ]  # fmt: skip
    if K_m is not None:  # (voltage inputs)
        listed.append(Variable("K_m", "parameter", "tunable", K_m, "N.m/V", "motor constant"))
    listed.append(Variable("step", "parameter", "tunable", DEFAULT_STEP, "s", "RK4 step"))
    for axis, value in zip("xyz", start[:3], strict=True):
        listed.append(Variable(f"p0_{axis}", "parameter", "fixed", float(value), "m", "start"))
    for axis, value in zip("xyz", start[3:], strict=True):
        listed.append(
            Variable(f"p_dot0_{axis}", "parameter", "fixed", float(value), "m/s", "start")
        )
    unit, what = ("N.m", "motor torque") if inputs == "tau" else ("V", "motor voltage")
    hold = Robot(params).inverse_dynamics(start[:3], np.zeros(3), np.zeros(3))[0]
    holding = hold if K_m is None else hold / K_m
    listed += [
        Variable(f"{inputs}_{i}", "input", "continuous", float(holding[i - 1]), unit,
                 f"{what} (start: what holds the platform at rest at the start)")
        for i in (1, 2, 3)
    ]  # fmt: skip
    listed += [
        Variable(f"theta1_{i}", "output", "continuous", None, "rad", "actuated joint angle")
        for i in (1, 2, 3)
    ]
    listed += [
        Variable(f"p_{a}", "output", "continuous", None, "m", "platform position") for a in "xyz"
    ]
    listed += [
        Variable(f"p_dot_{a}", "output", "continuous", None, "m/s", "platform velocity")
        for a in "xyz"
    ]
    return listed


def model_description(listed: list[Variable], guid: str, name: str, inputs: str) -> str:
    """``modelDescription.xml`` of ``listed`` (FMI 2.0, co-simulation)."""
    rows = []
    for reference, variable in enumerate(listed):
        start = "" if variable.start is None else f" start={quoteattr(repr(variable.start))}"
        unit = f" unit={quoteattr(variable.unit)}" if variable.unit else ""
        initial = ' initial="calculated"' if variable.causality == "output" else ""
        rows.append(
            f'    <ScalarVariable name={quoteattr(variable.name)} valueReference="{reference}" '
            f'causality="{variable.causality}" variability="{variable.variability}"{initial} '
            f"description={quoteattr(variable.description)}>\n"
            f"      <Real{unit}{start}/>\n    </ScalarVariable>"
        )
    outputs = [k + 1 for k, v in enumerate(listed) if v.causality == "output"]
    units = sorted({v.unit for v in listed if v.unit})
    unit_rows = "\n".join(f"    <Unit name={quoteattr(u)}/>" for u in units)
    output_rows = "\n".join(f'      <Unknown index="{k}" dependencies=""/>' for k in outputs)
    initial_rows = "\n".join(f'      <Unknown index="{k}"/>' for k in outputs)
    description = (
        f"The Maryland manipulator's plant ({name}): {inputs} inputs, RK4 of the generated "
        "forward dynamics"
    )
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_IDENTIFIER}" guid="{guid}"
  description={quoteattr(description)} generationTool="maryland {PACKAGE_VERSION}"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="{WRAPPER_SOURCE}"/>
      <File name="{SOURCE}"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{unit_rows}
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="why a call failed"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="{DEFAULT_STOP_TIME!r}" stepSize="{DEFAULT_STEP!r}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{output_rows}
    </Outputs>
    <InitialUnknowns>
{initial_rows}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def platform_binary() -> tuple[str, str]:
    """This machine's FMI 2.0 platform folder and library suffix, or a `ModelBuildError`
    naming the platforms an FMU is built for here."""
    key = (platform.system(), platform.machine())
    if key not in PLATFORMS:
        raise ModelBuildError(
            f"no FMI 2.0 platform name for {key[0]} {key[1]}; an FMU is built here for "
            f"{', '.join(f'{s} {m}' for s, m in PLATFORMS)} (build its sources/ yourself)"
        )
    return PLATFORMS[key]


def build_command(compiler: str = "cc", suffix: str = ".so") -> list[str]:
    """The line that builds the FMU's library from its sources/ (run there)."""
    return [compiler, *BUILD_FLAGS, WRAPPER_SOURCE, SOURCE, "-lm",
            "-o", f"{MODEL_IDENTIFIER}{suffix}"]  # fmt: skip


def export_fmu(params: Params, inputs: str, start: np.ndarray, K_m: float | None = None) -> bytes:
    """The FMU's bytes for ``params``: ``inputs`` tau or voltage (`INPUT_KINDS`), the start
    ``start`` (p, p_dot), (6,) m and m/s, and with voltage inputs ``K_m`` (N m/V).

    Raises
    ------
    ParameterError
        Unknown inputs, K_m missing, not positive or given for torque inputs, a robot
        without masses, a start that is not 6 finite numbers.
    ModelBuildError
        No platform name here (before any work), no C compiler, or the build failed.
    """
    folder, suffix = platform_binary()
    if inputs not in INPUT_KINDS:
        raise ParameterError(f"inputs = {inputs!r}; valid: {', '.join(INPUT_KINDS)}")
    if inputs == "tau" and K_m is not None:
        raise ParameterError(f"K_m = {K_m!r}: torque inputs need no motor constant")
    if inputs == "voltage" and not (isinstance(K_m, int | float) and 0 < K_m < math.inf):
        raise ParameterError(f"K_m = {K_m!r} N m/V must be a positive number (tau = K_m V)")
    if not params.has_dynamics:
        raise ParameterError(f"{params.name} has no masses: an FMU of its dynamics needs them")
    start = np.asarray(start, dtype=float)
    if start.shape != (6,) or not np.isfinite(start).all():
        raise ParameterError(f"start = {start} must be p and p_dot, 6 finite numbers")
    listed = variables(params, inputs, K_m, start)
    exported = export_c(params, functions=["forward_dynamics"])
    wrapper = _wrapper(listed, inputs, start)
    digest = hashlib.sha256(exported[SOURCE] + wrapper.encode())
    digest.update(repr([(v.name, v.start) for v in listed]).encode())
    hex_ = digest.hexdigest()
    guid = f"{{{hex_[:8]}-{hex_[8:12]}-{hex_[12:16]}-{hex_[16:20]}-{hex_[20:32]}}}"
    wrapper = wrapper.replace("@GUID@", guid)
    sources = {WRAPPER_SOURCE: wrapper.encode(), SOURCE: exported[SOURCE],
               HEADER: exported[HEADER]}  # fmt: skip
    binary = _build(sources, suffix)
    archive = io.BytesIO()
    entries = {
        "modelDescription.xml": model_description(listed, guid, params.name, inputs).encode(),
        **{f"sources/{name}": data for name, data in sources.items()},
        f"binaries/{folder}/{MODEL_IDENTIFIER}{suffix}": binary,
    }
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as fmu:
        for name, data in entries.items():  # one date: the same inputs, the same bytes
            fmu.writestr(zipfile.ZipInfo(name, date_time=ZIP_DATE), data, zipfile.ZIP_DEFLATED)
    return archive.getvalue()


def _build(sources: dict[str, bytes], suffix: str) -> bytes:
    """The shared library of ``sources`` for this machine (its name ending in ``suffix``)."""
    compiler = find_compiler()
    if compiler is None:
        raise ModelBuildError("no C compiler found ($CC, cc, gcc): an FMU needs its binary")
    with tempfile.TemporaryDirectory(prefix="maryland-fmu-") as scratch:
        for name, data in sources.items():
            (Path(scratch) / name).write_bytes(data)
        done = subprocess.run(
            build_command(compiler, suffix), cwd=scratch, capture_output=True, text=True,
            check=False,
        )  # fmt: skip
        if done.returncode != 0:
            raise ModelBuildError(f"the FMU's build failed: {done.stderr.strip()[:500]}")
        return (Path(scratch) / f"{MODEL_IDENTIFIER}{suffix}").read_bytes()


def _wrapper(listed: list[Variable], inputs: str, start: np.ndarray) -> str:
    """The FMI 2.0 co-simulation functions around the export (`WRAPPER`, its macros set)."""

    def first(prefix: str) -> int:
        return next(k for k, v in enumerate(listed) if v.name.startswith(prefix))

    macros = {
        "@N_FIXED_PARAMS@": str(len(GEOMETRY)),
        "@VR_K_M@": str(first("K_m")) if inputs == "voltage" else "0 /* (none) */",
        "@VR_STEP@": str(first("step")),
        "@VR_START@": str(first("p0_x")), "@VR_INPUTS@": str(first(f"{inputs}_1")),
        "@VR_THETA1@": str(first("theta1_1")), "@VR_P@": str(first("p_x")),
        "@VR_P_DOT@": str(first("p_dot_x")),
        "@VOLTAGE_INPUTS@": str(int(inputs == "voltage")),
        "@K_M@": repr(next((v.start for v in listed if v.name == "K_m"), 0.0)),
        "@U@": ", ".join(repr(v.start) for v in listed if v.causality == "input"),
        "@PARAM_NAMES@": ", ".join(f'"{name}"' for name in PARAM_NAMES),
        "@PARAM_BOUNDS@": ", ".join(str(_bound(name)) for name in PARAM_NAMES),
        "@STEP@": repr(DEFAULT_STEP),
        "@START@": ", ".join(repr(float(value)) for value in start),
    }  # fmt: skip
    text = WRAPPER
    for key, value in macros.items():
        text = text.replace(key, value)
    return text


#: The FMI 2.0 co-simulation wrapper (C99). Its own declarations of FMI 2.0's types are
#: the standard's (fmi2TypesPlatform.h, fmi2FunctionTypes.h); built with
#: -DMARYLAND_FMI_HEADERS and the standard's headers instead, the compiler checks every
#: function against them (the tests do).
WRAPPER = r"""/* maryland_fmu.c: FMI 2.0 co-simulation of the Maryland manipulator's plant around
 * maryland_export.c (exported by maryland). Value references: the robot's parameter vector
 * 0 .. MARYLAND_N_PARAMS - 1, then K_m, step, the start (p0, p_dot0), the inputs, the
 * outputs theta1, p, p_dot (modelDescription.xml). */
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "maryland_export.h"

#ifdef MARYLAND_FMI_HEADERS
#include "fmi2Functions.h"
#define EXPORT_ FMI2_Export
#else
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
  fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
  const fmi2CallbackLogger logger;
  const fmi2CallbackAllocateMemory allocateMemory;
  const fmi2CallbackFreeMemory freeMemory;
  const fmi2StepFinished stepFinished;
  const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;
#define fmi2TypesPlatform "default"
#define fmi2Version "2.0"
#define EXPORT_ __attribute__((visibility("default")))
#endif

#define GUID_ "@GUID@"
#define VR_K_M_ @VR_K_M@
#define VR_STEP_ @VR_STEP@
#define VR_START_ @VR_START@
#define VR_INPUTS_ @VR_INPUTS@
#define VR_THETA1_ @VR_THETA1@
#define VR_P_ @VR_P@
#define VR_P_DOT_ @VR_P_DOT@
#define VOLTAGE_INPUTS_ @VOLTAGE_INPUTS@ /* 1: the inputs are V and tau = K_m V */
#define N_FIXED_PARAMS_ @N_FIXED_PARAMS@ /* the geometry's entries lead the vector: fixed */
#define MAX_INTERNAL_STEPS_ 1e6 /* RK4 steps a communication step may take: seconds */
/* The parameter vector's names and bounds (a parameter file's): 1 > 0, 0 >= 0, -1 any. */
static const char *const PARAM_NAMES_[MARYLAND_N_PARAMS] = {@PARAM_NAMES@};
static const signed char PARAM_BOUNDS_[MARYLAND_N_PARAMS] = {@PARAM_BOUNDS@};

/* FMI 2.0's co-simulation states, as far as this FMU keeps them. */
typedef enum { INSTANTIATED_, INITIALISATION_, STEPPING_, TERMINATED_, FAILED_ } phase_;
static const char *const PHASE_NAMES_[] = {"instantiated", "initialisation", "stepping",
                                           "terminated", "error"};
#define IN_(phase) (1 << (phase))

typedef struct {
  maryland_params params;
  double K_m, step, start[6]; /* N m/V, s, (p0, p_dot0) */
  double x[6];                /* p, p_dot */
  double u[3];                /* the inputs */
  double theta1[3];           /* the output angles at x */
  double time;
  phase_ phase;
  const fmi2CallbackFunctions *functions;
  fmi2String name;
} instance_;

static void log_(instance_ *m, fmi2Status status, const char *message) {
  if (m->functions && m->functions->logger)
    m->functions->logger(m->functions->componentEnvironment, m->name, status, "logStatusError",
                         "%s", message);
}

/* Whether call is allowed in m's phase (a mask of IN_(...)); logs why not. */
static int allowed_(instance_ *m, const char *call, int phases) {
  if (phases & IN_(m->phase)) return 1;
  char message[160];
  snprintf(message, sizeof message, "%s: not allowed in the %s state", call,
           PHASE_NAMES_[m->phase]);
  log_(m, fmi2Error, message);
  return 0;
}

/* The defaults of the model description: parameters, start, inputs, outputs, time. */
static void defaults_(instance_ *m) {
  const double start[6] = {@START@};
  m->params = maryland_default_params;
  m->K_m = @K_M@, m->step = @STEP@;
  memcpy(m->start, start, sizeof start);
  memcpy(m->x, start, sizeof start);
  const double u[3] = {@U@};
  memcpy(m->u, u, sizeof u);
  for (int i = 0; i < 3; ++i) m->theta1[i] = 0.0;
  m->time = 0.0, m->phase = INSTANTIATED_;
}

/* The storage of value reference vr, or NULL. */
static double *slot_(instance_ *m, fmi2ValueReference vr) {
  if (vr < MARYLAND_N_PARAMS) return &m->params.v[vr];
#if VOLTAGE_INPUTS_
  if (vr == VR_K_M_) return &m->K_m;
#endif
  if (vr == VR_STEP_) return &m->step;
  if (vr >= VR_START_ && vr < VR_START_ + 6) return &m->start[vr - VR_START_];
  if (vr >= VR_INPUTS_ && vr < VR_INPUTS_ + 3) return &m->u[vr - VR_INPUTS_];
  if (vr >= VR_THETA1_ && vr < VR_THETA1_ + 3) return &m->theta1[vr - VR_THETA1_];
  if (vr >= VR_P_ && vr < VR_P_ + 3) return &m->x[vr - VR_P_];
  if (vr >= VR_P_DOT_ && vr < VR_P_DOT_ + 3) return &m->x[3 + vr - VR_P_DOT_];
  return NULL;
}

/* Whether the parameters are in their bounds, the pairs of cos and sin of phi unit
 * vectors, K_m and the step positive; logs the first that is not, for call. */
static int parameters_ok_(instance_ *m, const char *call) {
  char message[200];
  for (int k = 0; k < MARYLAND_N_PARAMS; ++k) {
    const double v = m->params.v[k];
    const int bound = PARAM_BOUNDS_[k];
    if (isfinite(v) && (bound < 0 || (bound == 0 ? v >= 0.0 : v > 0.0))) continue;
    snprintf(message, sizeof message, "%s: the parameter %s = %g must be finite%s", call,
             PARAM_NAMES_[k], v, bound < 0 ? "" : bound == 0 ? " and >= 0" : " and > 0");
    log_(m, fmi2Error, message);
    return 0;
  }
  for (int i = 0; i < 3; ++i) {
    const double cos_phi = m->params.v[MARYLAND_P_COS_PHI_1 + 2 * i];
    const double sin_phi = m->params.v[MARYLAND_P_SIN_PHI_1 + 2 * i];
    if (!(fabs(cos_phi * cos_phi + sin_phi * sin_phi - 1.0) <= 1e-9)) {
      snprintf(message, sizeof message, "%s: (cos_phi_%d, sin_phi_%d) is not a unit vector: "
               "set both from one angle", call, i + 1, i + 1);
      log_(m, fmi2Error, message);
      return 0;
    }
  }
  if (VOLTAGE_INPUTS_ && !(m->K_m > 0.0 && isfinite(m->K_m))) {
    snprintf(message, sizeof message, "%s: K_m = %g N m/V must be positive", call, m->K_m);
    log_(m, fmi2Error, message);
    return 0;
  }
  if (!(m->step > 0.0) || !isfinite(m->step)) {
    snprintf(message, sizeof message, "%s: step = %g s must be positive", call, m->step);
    log_(m, fmi2Error, message);
    return 0;
  }
  return 1;
}

/* x_dot = (p_dot, p_ddot) under the inputs; a status of maryland_export.h. */
static int rates_(instance_ *m, const double x[6], double x_dot[6]) {
  double tau[3], lam[3];
  for (int i = 0; i < 3; ++i) tau[i] = VOLTAGE_INPUTS_ ? m->K_m * m->u[i] : m->u[i];
  for (int i = 0; i < 3; ++i) x_dot[i] = x[3 + i];
  return maryland_forward_dynamics(&m->params, x, x + 3, tau, NULL, x_dot + 3, lam);
}

/* One RK4 step of h, the simulator's formula; a status. */
static int rk4_(instance_ *m, double h) {
  double k1[6], k2[6], k3[6], k4[6], y[6];
  int status = rates_(m, m->x, k1);
  for (int i = 0; i < 6 && !status; ++i) y[i] = m->x[i] + h / 2 * k1[i];
  if (!status) status = rates_(m, y, k2);
  for (int i = 0; i < 6 && !status; ++i) y[i] = m->x[i] + h / 2 * k2[i];
  if (!status) status = rates_(m, y, k3);
  for (int i = 0; i < 6 && !status; ++i) y[i] = m->x[i] + h * k3[i];
  if (!status) status = rates_(m, y, k4);
  if (status) return status;
  for (int i = 0; i < 6; ++i) m->x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
  return MARYLAND_OK;
}

/* The output angles at x; a status. */
static int observe_(instance_ *m) {
  double theta[9];
  int status = maryland_ik(&m->params, m->x, theta);
  if (status == MARYLAND_OK)
    for (int i = 0; i < 3; ++i) m->theta1[i] = theta[3 * i];
  return status;
}

static fmi2Status failed_(instance_ *m, int status, const char *what) {
  char message[200];
  snprintf(message, sizeof message,
           "%s at t = %g s, p = (%g, %g, %g) m: %s (status %d of maryland_export.h)", what,
           m->time, m->x[0], m->x[1], m->x[2],
           status >= 1 && status <= 3 ? "a limb cannot reach the pose" : "not finite", status);
  log_(m, fmi2Error, message);
  m->phase = FAILED_;
  return fmi2Error;
}

EXPORT_ const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
EXPORT_ const char *fmi2GetVersion(void) { return fmi2Version; }

EXPORT_ fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                       const fmi2String categories[]) {
  (void)c, (void)loggingOn, (void)nCategories, (void)categories;
  return fmi2OK;
}

EXPORT_ fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                      fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                      const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                      fmi2Boolean loggingOn) {
  (void)fmuResourceLocation, (void)visible, (void)loggingOn;
  if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
  instance_ probe = {0};
  probe.functions = functions;
  probe.name = instanceName ? instanceName : "?";
  if (fmuType != fmi2CoSimulation) {
    log_(&probe, fmi2Error, "this FMU is for co-simulation only");
    return NULL;
  }
  if (!fmuGUID || strcmp(fmuGUID, GUID_) != 0) {
    log_(&probe, fmi2Error, "the GUID is not this FMU's: the model description is another's");
    return NULL;
  }
  instance_ *m = functions->allocateMemory(1, sizeof(instance_));
  if (!m) return NULL;
  char *name = functions->allocateMemory(strlen(probe.name) + 1, 1);
  if (!name) {
    functions->freeMemory(m);
    return NULL;
  }
  strcpy(name, probe.name);
  defaults_(m);
  m->functions = functions, m->name = name;
  return m;
}

EXPORT_ void fmi2FreeInstance(fmi2Component c) {
  instance_ *m = c;
  if (!m) return;
  fmi2CallbackFreeMemory release = m->functions->freeMemory;
  release((void *)m->name);
  release(m);
}

EXPORT_ fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                       fmi2Real tolerance, fmi2Real startTime,
                                       fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
  instance_ *m = c;
  if (!allowed_(m, "fmi2SetupExperiment", IN_(INSTANTIATED_))) return fmi2Error;
  m->time = startTime;
  return fmi2OK;
}

EXPORT_ fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  instance_ *m = c;
  if (!allowed_(m, "fmi2EnterInitializationMode", IN_(INSTANTIATED_))) return fmi2Error;
  m->phase = INITIALISATION_;
  return fmi2OK;
}

EXPORT_ fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  instance_ *m = c;
  if (!allowed_(m, "fmi2ExitInitializationMode", IN_(INITIALISATION_))) return fmi2Error;
  if (!parameters_ok_(m, "fmi2ExitInitializationMode")) return fmi2Error;
  memcpy(m->x, m->start, sizeof m->x);
  int status = observe_(m);
  if (status != MARYLAND_OK) return failed_(m, status, "fmi2ExitInitializationMode: the start");
  m->phase = STEPPING_;
  return fmi2OK;
}

EXPORT_ fmi2Status fmi2Terminate(fmi2Component c) {
  instance_ *m = c;
  if (!allowed_(m, "fmi2Terminate", IN_(STEPPING_) | IN_(FAILED_))) return fmi2Error;
  m->phase = TERMINATED_;
  return fmi2OK;
}

EXPORT_ fmi2Status fmi2Reset(fmi2Component c) {
  defaults_((instance_ *)c);
  return fmi2OK;
}

EXPORT_ fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                               fmi2Real value[]) {
  instance_ *m = c;
  const int after = IN_(INITIALISATION_) | IN_(STEPPING_) | IN_(TERMINATED_) | IN_(FAILED_);
  if (!allowed_(m, "fmi2GetReal", after)) return fmi2Error;
  if (m->phase == INITIALISATION_) { /* the outputs of the start as set so far */
    memcpy(m->x, m->start, sizeof m->x);
    if (observe_(m) != MARYLAND_OK)
      for (int i = 0; i < 3; ++i) m->theta1[i] = NAN;
  }
  for (size_t i = 0; i < nvr; ++i) {
    double *at = slot_(m, vr[i]);
    if (!at) {
      log_(m, fmi2Error, "fmi2GetReal: no such value reference");
      return fmi2Error;
    }
    value[i] = *at;
  }
  return fmi2OK;
}

EXPORT_ fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                               const fmi2Real value[]) {
  instance_ *m = c;
  const int before = IN_(INSTANTIATED_) | IN_(INITIALISATION_);
  if (!allowed_(m, "fmi2SetReal", before | IN_(STEPPING_))) return fmi2Error;
  for (size_t i = 0; i < nvr; ++i) {
    double *at = slot_(m, vr[i]);
    if (!at || vr[i] >= VR_THETA1_) {
      log_(m, fmi2Error, "fmi2SetReal: not a parameter or an input");
      return fmi2Error;
    }
    const int fixed = vr[i] < N_FIXED_PARAMS_ || (vr[i] >= VR_START_ && vr[i] < VR_START_ + 6);
    if (fixed && !(before & IN_(m->phase))) {
      log_(m, fmi2Error, "fmi2SetReal: the geometry and the start are fixed once initialised");
      return fmi2Error;
    }
    *at = value[i];
  }
  return fmi2OK;
}

static fmi2Status no_variables_(fmi2Component c, size_t nvr, const char *what) {
  if (nvr == 0) return fmi2OK;
  log_(c, fmi2Error, what);
  return fmi2Error;
}

EXPORT_ fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                  fmi2Integer value[]) {
  (void)vr, (void)value;
  return no_variables_(c, nvr, "fmi2GetInteger: this FMU has no integer variables");
}
EXPORT_ fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                  fmi2Boolean value[]) {
  (void)vr, (void)value;
  return no_variables_(c, nvr, "fmi2GetBoolean: this FMU has no boolean variables");
}
EXPORT_ fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2String value[]) {
  (void)vr, (void)value;
  return no_variables_(c, nvr, "fmi2GetString: this FMU has no string variables");
}
EXPORT_ fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                  const fmi2Integer value[]) {
  (void)vr, (void)value;
  return no_variables_(c, nvr, "fmi2SetInteger: this FMU has no integer variables");
}
EXPORT_ fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                  const fmi2Boolean value[]) {
  (void)vr, (void)value;
  return no_variables_(c, nvr, "fmi2SetBoolean: this FMU has no boolean variables");
}
EXPORT_ fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2String value[]) {
  (void)vr, (void)value;
  return no_variables_(c, nvr, "fmi2SetString: this FMU has no string variables");
}

static fmi2Status unsupported_(fmi2Component c, const char *what) {
  log_(c, fmi2Error, what);
  return fmi2Error;
}

EXPORT_ fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
  (void)FMUstate;
  return unsupported_(c, "fmi2GetFMUstate: not supported (canGetAndSetFMUstate is false)");
}
EXPORT_ fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
  (void)FMUstate;
  return unsupported_(c, "fmi2SetFMUstate: not supported (canGetAndSetFMUstate is false)");
}
EXPORT_ fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
  (void)FMUstate;
  return unsupported_(c, "fmi2FreeFMUstate: not supported (canGetAndSetFMUstate is false)");
}
EXPORT_ fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate,
                                              size_t *size) {
  (void)FMUstate, (void)size;
  return unsupported_(c, "fmi2SerializedFMUstateSize: not supported");
}
EXPORT_ fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                         fmi2Byte serializedState[], size_t size) {
  (void)FMUstate, (void)serializedState, (void)size;
  return unsupported_(c, "fmi2SerializeFMUstate: not supported");
}
EXPORT_ fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                           size_t size, fmi2FMUstate *FMUstate) {
  (void)serializedState, (void)size, (void)FMUstate;
  return unsupported_(c, "fmi2DeSerializeFMUstate: not supported");
}
EXPORT_ fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                                const fmi2ValueReference vUnknown_ref[],
                                                size_t nUnknown,
                                                const fmi2ValueReference vKnown_ref[],
                                                size_t nKnown, const fmi2Real dvKnown[],
                                                fmi2Real dvUnknown[]) {
  (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown;
  (void)dvUnknown;
  return unsupported_(c, "fmi2GetDirectionalDerivative: not provided");
}

EXPORT_ fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t nvr, const fmi2Integer order[],
                                               const fmi2Real value[]) {
  (void)vr, (void)nvr, (void)order, (void)value;
  return unsupported_(c, "fmi2SetRealInputDerivatives: the inputs are held over a step");
}
EXPORT_ fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                size_t nvr, const fmi2Integer order[],
                                                fmi2Real value[]) {
  (void)vr, (void)nvr, (void)order, (void)value;
  return unsupported_(c, "fmi2GetRealOutputDerivatives: not provided");
}

EXPORT_ fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                              fmi2Real communicationStepSize,
                              fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
  instance_ *m = c;
  (void)noSetFMUStatePriorToCurrentPoint;
  if (!allowed_(m, "fmi2DoStep", IN_(STEPPING_))) return fmi2Error;
  const double H = communicationStepSize;
  if (!(H > 0) || !isfinite(H)) {
    log_(m, fmi2Error, "fmi2DoStep: the communication step must be > 0");
    return fmi2Error;
  }
  if (!parameters_ok_(m, "fmi2DoStep")) return fmi2Error; /* the tunable ones may change */
  const double ratio = H / m->step;
  if (!(ratio <= MAX_INTERNAL_STEPS_)) {
    log_(m, fmi2Error, "fmi2DoStep: more than 1e6 RK4 steps of step in one communication "
                       "step: a larger step, or shorter communication steps");
    return fmi2Error;
  }
  for (int i = 0; i < 3; ++i)
    if (!isfinite(m->u[i])) {
      log_(m, fmi2Error, "fmi2DoStep: an input is not finite");
      return fmi2Error;
    }
  m->time = currentCommunicationPoint;
  /* ceil, unless H is a whole number of steps to round-off: then that number */
  const double whole = floor(ratio);
  const long count = (long)(ratio - whole < 1e-9 * ratio && whole >= 1.0 ? whole : ceil(ratio));
  const double h = H / (double)count;
  for (long k = 0; k < count; ++k) {
    int status = rk4_(m, h);
    if (status != MARYLAND_OK) return failed_(m, status, "fmi2DoStep");
    m->time += h;
  }
  m->time = currentCommunicationPoint + H;
  int status = observe_(m);
  return status == MARYLAND_OK ? fmi2OK : failed_(m, status, "fmi2DoStep");
}

EXPORT_ fmi2Status fmi2CancelStep(fmi2Component c) {
  return unsupported_(c, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending");
}

static fmi2Status no_status_(fmi2Component c) {
  return unsupported_(c, "no asynchronous step: fmi2DoStep never returns fmi2Pending");
}
EXPORT_ fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
  (void)s, (void)value;
  return no_status_(c);
}
EXPORT_ fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
  instance_ *m = c;
  if (s == fmi2LastSuccessfulTime) {
    *value = m->time;
    return fmi2OK;
  }
  return no_status_(c);
}
EXPORT_ fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s,
                                        fmi2Integer *value) {
  (void)s, (void)value;
  return no_status_(c);
}
EXPORT_ fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                        fmi2Boolean *value) {
  (void)s, (void)value;
  return no_status_(c);
}
EXPORT_ fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s,
                                       fmi2String *value) {
  (void)s, (void)value;
  return no_status_(c);
}
"""
