"""Whole-run C from a closed-loop step's SX graph: the RK4 loop in C, over W lanes.

CasADi's C for the step (`runtime/loop/graph.py`) is one function call
per step inside CasADi's own loop machinery. This printer reads the same SX
graph instruction by instruction (CasADi's instruction API) and writes, for
each loop structure, a C function that runs a whole run:

- the step body as straight-line SSA code (one ``const`` per instruction),
  written once in macros (``T``, ``LOAD``, ``LT``, ``ATAN2``...) that the
  preamble defines for ``MARYLAND_LANES`` = W: W = 1 is plain ``double``
  code, W > 1 uses GCC vector types (W runs in lockstep, one per vector lane)
  and glibc's vector maths library (libmvec) for sin, cos and atan2, or
  scalar libm per lane where it is missing (``MARYLAND_LIBMVEC`` = 0); exp is
  the project's own (`OWN_MATHS`) everywhere;
- one reciprocal per denominator that is used more than once, and
  multiplication by the reciprocal of constant denominators (division
  throughput dominates the step);
- in the scalar build, independent calls of one function (the three limbs'
  atan2 of an RK4 stage, their sin and cos) packed into one 4-lane libmvec
  call where AVX2 and libmvec are there;
- an exact step (`RunFunction.exact`): no contraction, every variable
  denominator through its reciprocal, and the project's own sin, cos and
  atan2, so that every build and the C export compute its numbers to the bit;
- the measurement noise's draws made in the loop, each lane from its seed
  (`NOISE_DRAWS`);
- the RK4 loop over the steps, the run's metrics (RMS and max joint errors,
  RMS and max platform position errors per axis and as a distance, max |V|,
  max |tau|, max constraint residual, the first non-finite step)
  accumulated per lane as it goes, and the traces written only when asked.

A lane whose state becomes non-finite stops counting at that step (its
metrics freeze, its divergence step is recorded); its neighbours are not
touched, and the loop ends early once every lane has. The same text compiles
for every W: the runtime chooses W for the CPU (`runtime/sim/execution/whole_run_c.py`).

`points_function` prints pointwise maps the same way, twice: W parameter sets
in the lanes (the runs' joint reference for many geometries in one call), and
W consecutive points in the lanes for one parameter set (one geometry's
reference, W times fewer calls of the map's body). A point's output is the
same in both, bit for bit: each lane runs the same instructions.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from ..runtime.fileio import filled, template
from ..runtime.loop.layout import Layout
from ..runtime.loop.metrics import DIVERGED_STEP, RUN_COLUMNS, MetricSpec, Reduction
from ..runtime.model.c_printer import (
    OWN_MATHS,
    SCALAR_MACROS,
    Instruction,
    read_graph,
    step_body,
)

__all__ = [
    "Instruction", "RunFunction", "environment_function", "macros", "points_function",
    "read_graph", "render", "step_body",
]  # fmt: skip

#: The preamble: the macros of the step bodies for W = MARYLAND_LANES lanes.
PREAMBLE = template(__file__, "preamble.c.in")
#: `OWN_MATHS` again for the scalar build's packed calls, its names ending in ``4_`` (the
#: preamble defines its type as four doubles around it).
OWN_MATHS_4 = re.sub(
    r"\b(exp_own|sin_own|cos_own|atan2_own|sin_kernel|cos_kernel|OWN_REDUCE)_\b",
    r"\g<1>4_",
    OWN_MATHS,
)


@dataclass(frozen=True)
class RunFunction:
    """One loop structure's step, its C name and where the run's metrics read its outputs.

    Attributes
    ----------
    symbol : str
        The C name of the whole-run function.
    step : casadi.Function
        (x, u, params, constants) -> (x_next, y), SX.
    outputs : Layout
        The blocks of ``y``.
    metrics : tuple of MetricSpec
        What the run accumulates, in order (`..loop.metrics.METRICS`); the
        ``metrics`` output is `..loop.metrics.RUN_COLUMNS`.
    period : tuple of (int, int), optional
        Where the constants hold the controller's period and the step (s): the
        samples `..loop.metrics.Reduction.RMS_CHANGE` counts; None: every step is one.
    limit : (int, int), optional
        Where the constants hold the voltage limit (V) and the step (s): what
        `..loop.metrics.Reduction.LONGEST_AT_LIMIT` reads (needed if it is among the
        metrics).
    noise : (int, int), optional
        Where the step's inputs hold the measurement noise block (3 entries) and the
        controller's sample flag (``tick``): the run draws each lane's noise from its seed
        at the rows whose tick is not 0 (`NOISE_DRAWS`); None: the step reads no noise.
    exact : bool
        The same numbers in every build (W = 1, 2, 4, 8, with libmvec or without) and in
        the C export's functions: no FMA contraction, every division by a variable
        through its reciprocal (`..runtime.model.c_printer.step_body`), and the
        project's own exp, sin, cos and atan2 (`OWN_MATHS`; libm's and libmvec's
        differ in the last bit). An encoder's rounding makes a run's course depend on
        the last bit of its angles, so the general step is exact: a sweep's row (the
        lanes), ``simulate`` of it (W = 1) and the export's example loop agree bit for
        bit.
    """

    symbol: str
    step: ca.Function
    outputs: Layout
    metrics: tuple[MetricSpec, ...]
    period: tuple[int, int] | None = None
    limit: tuple[int, int] | None = None
    noise: tuple[int, int] | None = None
    exact: bool = False


def _accumulators(spec: RunFunction) -> tuple[str, str, str, str]:
    """The C of the metrics: declarations, their zeroing, the update of each row (for the
    live lanes) and the final values, from the declarations. The metrics that read one
    output share one loop over its channels (each channel's value loaded once)."""
    declare, zero, update, final = [], [], [], []
    column = {name: k for k, name in enumerate(RUN_COLUMNS)}
    rows = "(double)(steps + 1)"
    period_steps = (
        "1.0" if spec.period is None
        else f"nearbyint(c[{spec.period[0]} * W + l] / c[{spec.period[1]} * W + l])"
    )  # fmt: skip
    samples = f"fmax(1.0, floor((double)steps / {period_steps}))"  # metrics.change_samples
    accumulator = {metric.name: f"acc{k}" for k, metric in enumerate(spec.metrics)}

    def limit_of(metric: MetricSpec) -> tuple[int, int]:
        if spec.limit is None:
            raise ValueError(f"{spec.symbol}: metric {metric.name} needs the limit's entries")
        return spec.limit

    for metric in spec.metrics:
        name, size = accumulator[metric.name], len(metric.columns)
        declare.append(f"double {name}[{size} * W] ALIGNED_; /* {metric.name} */")
        zero.append(f"for (int j = 0; j < {size} * W; ++j) {name}[j] = 0.0;")
        first = column[metric.columns[0]]
        if metric.reduction is Reduction.RMS_CHANGE:
            declare.append(f"double last{name}[{size} * W] ALIGNED_; /* the previous row's */")
            final.append(
                f"for (int i = 0; i < {size}; ++i)\n"
                f"  metrics[({first} + i) * W + l] = sqrt({name}[i * W + l] / {samples});"
            )
        elif metric.reduction is Reduction.RMS:
            final.append(
                f"for (int i = 0; i < {size}; ++i)\n"
                f"  metrics[({first} + i) * W + l] = sqrt({name}[i * W + l] / {rows});"
            )
        elif metric.reduction is Reduction.MAX_ABS:
            final.append(
                f"for (int i = 0; i < {size}; ++i)\n"
                f"  metrics[({first} + i) * W + l] = {name}[i * W + l];"
            )
        elif metric.reduction is Reduction.MAX_ABS_ANY:
            final.append(f"metrics[{first} * W + l] = {name}[l];")
        elif metric.reduction is Reduction.RMS_NORM:
            final.append(f"metrics[{first} * W + l] = sqrt({name}[l] / {rows});")
        elif metric.reduction is Reduction.LONGEST_AT_LIMIT:
            declare.append(f"double run{name}[W] ALIGNED_; /* rows at the limit so far */")
            zero.append(f"for (int j = 0; j < W; ++j) run{name}[j] = 0.0;")
            final.append(
                f"metrics[{first} * W + l] = {name}[l] * c[{limit_of(metric)[1]} * W + l];"
            )
        else:
            final.append(f"metrics[{first} * W + l] = sqrt({name}[l]);")
    for output in dict.fromkeys(metric.output for metric in spec.metrics):
        readers = [metric for metric in spec.metrics if metric.output == output]
        block = spec.outputs[output]
        width, at = block.stop - block.start, block.start
        before, inside, after = [], [], []
        norms = [m for m in readers if m.reduction in (Reduction.RMS_NORM, Reduction.MAX_NORM)]
        if norms:
            before.append("T squared = SPLAT(0.0);")
        for metric in readers:
            name = accumulator[metric.name]
            if metric.reduction is Reduction.RMS:
                added = "SELECT(live, e * e, SPLAT(0.0))"
                inside.append(f"STORE({name}, i, LOAD({name}, i) + {added});")
            elif metric.reduction is Reduction.RMS_CHANGE:
                inside.append(f"const T d{name} = e - LOAD(last{name}, i);")
                added = f"SELECT(live, d{name} * d{name}, SPLAT(0.0))"
                inside.append(f"if (k > 0) STORE({name}, i, LOAD({name}, i) + {added});")
                inside.append(f"STORE(last{name}, i, e);")
            elif metric.reduction is Reduction.MAX_ABS:
                inside.append(f"const T w{name} = LOAD({name}, i);")
                inside.append(f"STORE({name}, i, SELECT(live & (size > w{name}), size, w{name}));")
            elif metric.reduction is Reduction.MAX_ABS_ANY:
                before.append(f"T m{name} = LOAD({name}, 0);")
                inside.append(f"m{name} = SELECT(live & (size > m{name}), size, m{name});")
                after.append(f"STORE({name}, 0, m{name});")
            elif metric.reduction is Reduction.LONGEST_AT_LIMIT:
                before.append(f"const T limit{name} = LOAD(c, {limit_of(metric)[0]});")
                before.append(f"T hit{name} = SPLAT(0.0);")
                inside.append(f"hit{name} = SELECT(size >= limit{name}, SPLAT(1.0), hit{name});")
                stretch = f"SELECT(live & (hit{name} > 0.0), LOAD(run{name}, 0) + 1.0, SPLAT(0.0))"
                after.append(f"const T r{name} = {stretch};")
                after.append(f"STORE(run{name}, 0, r{name});")
                after.append(f"const T w{name} = LOAD({name}, 0);")
                after.append(f"STORE({name}, 0, SELECT(r{name} > w{name}, r{name}, w{name}));")
            elif metric.reduction is Reduction.RMS_NORM:
                after.append(
                    f"STORE({name}, 0, LOAD({name}, 0) + SELECT(live, squared, SPLAT(0.0)));"
                )
            else:
                after.append(f"const T w{name} = LOAD({name}, 0);")
                larger = f"SELECT(live & (squared > w{name}), squared, w{name})"
                after.append(f"STORE({name}, 0, {larger});")
        if norms:
            inside.append("squared += e * e;")
        loop = [f"for (int i = 0; i < {width}; ++i) {{",
                f"  const T e = LOAD(y, {at} + i), size = FABS(e);",
                *(f"  {line}" for line in inside), "}"]  # fmt: skip
        update.append("\n".join(["{", *(f"  {line}" for line in [*before, *loop, *after]), "}"]))

    def indent(blocks: list[str], spaces: int) -> str:
        return "\n".join(" " * spaces + line for text in blocks for line in text.split("\n"))

    return indent(declare, 2), indent(zero, 2), indent(update, 4), indent(final, 4)


def run_function(spec: RunFunction) -> str:
    """C of the step of ``spec`` and of its whole-run function."""
    step = spec.step
    n_x, n_u, n_p, n_c, n_y = (
        step.nnz_in(0), step.nnz_in(1), step.nnz_in(2), step.nnz_in(3), step.nnz_out(1),
    )  # fmt: skip
    body = step_body(read_graph(step), ("x", "u", "p", "c"), ("x_next", "y"), exact=spec.exact)
    exact = "EXACT_ " if spec.exact else ""
    # an exact step calls the project's own maths (`OWN_MATHS`), the same in every build
    calls = ("SIN", "COS", "ATAN2")
    before = after = ""
    if spec.exact:
        before = "".join(f'#pragma push_macro("{f}")\n#undef {f}\n' for f in calls)
        before += "#define SIN(a) sin_own_(a)\n#define COS(a) cos_own_(a)\n"
        before += "#define ATAN2(a, b) atan2_own_(a, b)\n"
        after = "".join(f'#pragma pop_macro("{f}")\n' for f in calls)
    noise, draws = "    (void)seeds; /* (this step reads none) */\n", ""
    if spec.noise is not None:
        draws = """  double drawn[W * 3 * NOISE_CHUNK_]; /* each lane's chunk of noise draws */
  int used[W]; /* of it */
  word_ chunks[W]; /* made */
  for (int l = 0; l < W; ++l) used[l] = NOISE_CHUNK_, chunks[l] = 0;
"""
        at, tick = spec.noise
        noise = filled(template(__file__, "noise_sample.c.in"), {"AT": at, "TICK": tick})
    declare, zero, update, final = _accumulators(spec)
    diverged = RUN_COLUMNS.index(DIVERGED_STEP)
    name = spec.symbol.removeprefix("maryland_run_")
    return filled(
        template(__file__, "run_function.c.in"),
        {
            "NAME": name,
            "STEP_N_INSTRUCTIONS": step.n_instructions(),
            "N_X": n_x,
            "N_U": n_u,
            "N_P": n_p,
            "N_C": n_c,
            "N_Y": n_y,
            "BEFORE": before,
            "EXACT": exact,
            "BODY": body,
            "AFTER": after,
            "SPEC_SYMBOL": spec.symbol,
            "DRAWS": draws,
            "DECLARE": declare,
            "ZERO": zero,
            "NOISE": noise,
            "UPDATE": update,
            "N_X_N_Y": n_x + n_y,
            "FINAL": final,
            "DIVERGED": diverged,
        },
    )


def points_function(function: ca.Function, bounded: slice | None = None) -> str:
    """C of SX ``function`` (point, params) -> out over many points, in two functions.

    ``maryland_points_<name>(long n, const double *points, const double *params,
    double *out, long *first_bad)``: W parameter sets at once, ``points``
    [n][n_point] shared by the lanes, ``params`` [n_params][W] one set per
    lane, ``out`` [n][n_out][W]; ``first_bad`` [W] the first point per lane
    whose outputs are not finite, or whose ``bounded`` entries (the IK's
    reach) leave [-1, 1], else -1.

    ``maryland_points_<name>_along(long n, const double *points, long stride,
    const double *params, double *out, double *into, long into_stride,
    long into_width, long *first_bad)``: one parameter set, W points in the
    lanes of each call; entry j of point k at ``points[j * stride + k]``
    (entry-major: a call's W points load as one vector, and a stretch of a
    longer array is its address and the array's stride), ``params``
    [n_params], ``out`` NULL or [n][n_out], ``first_bad`` [1]; unless
    ``into`` is NULL, point k's first ``into_width`` outputs go to ``into + k
    * into_stride`` too (a run's rows of reference inputs, filled as it maps).
    """
    name = function.name()
    n_point, n_p, n_out = function.nnz_in(0), function.nnz_in(1), function.nnz_out(0)
    body = step_body(read_graph(function), ("point", "p"), ("out",))
    low, high = (bounded.start, bounded.stop) if bounded is not None else (0, 0)
    return filled(
        template(__file__, "points_function.c.in"),
        {
            "NAME": name,
            "FUNCTION_N_INSTRUCTIONS": function.n_instructions(),
            "N_POINT": n_point,
            "N_P": n_p,
            "N_OUT": n_out,
            "BODY": body,
            "LOW": low,
            "HIGH": high,
        },
    )


#: The measurement noise's draws, in every build the same (`..runtime.sim.execution.noise` defines
#: them and says why they are made here, in the loop).
NOISE_DRAWS = template(__file__, "noise_draws.c.in")


def environment_function(symbol: str, step: ca.Function, observation: ca.Function) -> str:
    """C of the Gymnasium environments' step, ``symbol``: n environments
    W at a time, each a lane (`..runtime.loop.graph.build_environment_step` and
    ``build_environment_observation``; the signature is in the preamble's table)."""
    n_x, n_p, n_c = step.nnz_in(0), step.nnz_in(2), step.nnz_in(3)
    n_o = observation.nnz_out(0)
    advance = step_body(read_graph(step), ("x", "u", "p", "c"), ("x_next",))
    observe = step_body(read_graph(observation), ("x", "z", "p", "c"), ("o",))
    return filled(
        template(__file__, "environment_function.c.in"),
        {
            "STEP_N_INSTRUCTIONS": step.n_instructions(),
            "OBSERVATION_N_INSTRUCTIONS": observation.n_instructions(),
            "N_X": n_x,
            "N_P": n_p,
            "N_C": n_c,
            "N_O": n_o,
            "ADVANCE": advance,
            "OBSERVE": observe,
            "SYMBOL": symbol,
        },
    )


def macros() -> str:
    """The preamble's text as every generated file holds it: the macros of the step
    bodies for ``MARYLAND_LANES`` lanes, the project's maths and the noise's draws."""
    text = PREAMBLE.replace("@SCALAR_MACROS@", SCALAR_MACROS)
    text = text.replace("@OWN_MATHS_4@", OWN_MATHS_4)
    return text.replace("@OWN_MATHS@", OWN_MATHS).replace("@NOISE_DRAWS@", NOISE_DRAWS)


def render(
    runs: Sequence[RunFunction],
    point_maps: Sequence[tuple[ca.Function, slice | None]],
    preamble: str,
    environment: tuple[str, ca.Function, ca.Function] | None = None,
) -> str:
    """The whole C file: ``preamble`` (the generator's comment), the macros, every run,
    every point map (each with its bounded entries, `points_function`) and, given, the
    environments' step (its C name, the step and the observation: `environment_function`)."""
    functions = "".join(run_function(spec) for spec in runs)
    maps = "".join(points_function(function, bounded) for function, bounded in point_maps)
    step = environment_function(*environment) if environment is not None else ""
    return preamble + macros() + functions + maps + step
