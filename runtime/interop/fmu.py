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
- outputs: ``theta1_1..3`` (rad), ``p_x..z`` (m), ``p_dot_x..z`` (m/s) at the step's end,
  and ``reading_1..3`` (rad): what limb i's encoder reads, ``theta1_i - zero_offset_i``
  (the robot's encoder zeros, fixed geometry), the angle a controller of the real robot
  sees before it adds its zeros back.

``fmi2DoStep`` from t over H takes ceil(H / step) RK4 steps of H / that count (one of
``step`` when H is ``step``): the export's ``maryland_plant_step``, the simulator's step
printed from its definition (`..loop.graph.rk4`), on x = (p, p_dot), x_dot = (p_dot,
p_ddot(p, p_dot, tau)); a pose the IK cannot reach ends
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
from ..fileio import template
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
    listed += [
        Variable(f"reading_{i}", "output", "continuous", None, "rad",
                 f"encoder reading: theta1_{i} - zero_offset_{i}")
        for i in (1, 2, 3)
    ]  # fmt: skip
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
        "@VR_P_DOT@": str(first("p_dot_x")), "@VR_READING@": str(first("reading_1")),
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
WRAPPER = template(__file__, "maryland_fmu.c.in")
