"""Whole-run C from a closed-loop step's SX graph: the RK4 loop in C, over W lanes.

CasADi's C for the step (`runtime/loop/graph.py`) is one function call
per step inside CasADi's own loop machinery. This printer reads the same SX
graph instruction by instruction (CasADi's instruction API) and writes, for
each loop structure, a C function that runs a whole run:

- the step body as straight-line SSA code (one ``const`` per instruction),
  written once in macros (``T``, ``LOAD``, ``LT``, ``ATAN2``...) that the
  preamble defines for ``MARYLAND_LANES`` = W: W = 1 is plain ``double``
  code, W > 1 uses GCC vector types (W runs in lockstep, one per vector lane)
  and glibc's vector maths library (libmvec) for sin, cos, atan2 and exp, or
  scalar libm per lane where it is missing (``MARYLAND_LIBMVEC`` = 0);
- one reciprocal per denominator that is used more than once, and
  multiplication by the reciprocal of constant denominators (division
  throughput dominates the step);
- in the scalar build, independent calls of one function (the three limbs'
  atan2 of an RK4 stage, their sin and cos, the joints' friction exps) packed
  into one 4-lane libmvec call where AVX2 and libmvec are there;
- the measurement noise's draws made in the loop, each lane from its seed
  (`NOISE_DRAWS`);
- the RK4 loop over the steps, the run's metrics (RMS and max joint errors,
  RMS and max platform position errors per axis and as a distance, max |V|,
  max |tau|, max constraint residual, the first non-finite step)
  accumulated per lane as it goes, and the traces written only when asked.

A lane whose state becomes non-finite stops counting at that step (its
metrics freeze, its divergence step is recorded); its neighbours are not
touched, and the loop ends early once every lane has. The same text compiles
for every W: the runtime chooses W for the CPU (`runtime/sim/run_library.py`).

`points_function` prints pointwise maps the same way, twice: W parameter sets
in the lanes (the runs' joint reference for many geometries in one call), and
W consecutive points in the lanes for one parameter set (one geometry's
reference, W times fewer calls of the map's body). A point's output is the
same in both, bit for bit: each lane runs the same instructions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import sympy as sp

from ..runtime.loop.layout import Layout
from ..runtime.loop.metrics import DIVERGED_STEP, RUN_COLUMNS, MetricSpec, Reduction
from ..runtime.model.c_printer import SCALAR_MACROS, Instruction, read_graph, step_body
from .dynamics import EXP_ARGUMENT_LIMIT

__all__ = [
    "Instruction", "RunFunction", "environment_function", "points_function", "read_graph",
    "render", "step_body",
]  # fmt: skip

#: The preamble: the macros of the step bodies for W = MARYLAND_LANES lanes.
PREAMBLE = r"""#include <math.h>
#include <string.h>

#ifndef MARYLAND_LANES
#define MARYLAND_LANES 1
#endif
#ifndef MARYLAND_LIBMVEC
#define MARYLAND_LIBMVEC 0
#endif
#ifndef MARYLAND_SHARED_MVEC /* the runtime sets it where the CPU runs libmvec's AVX2 routines */
#define MARYLAND_SHARED_MVEC MARYLAND_LIBMVEC
#endif
#define W MARYLAND_LANES

#if W == 1
@SCALAR_MACROS@typedef int M;
#define SELECT(m, a, b) ((m) ? (a) : (b))
#define ANY_NEGATIVE(v) ((v) < 0.0)
/* fmin/fmax as the lanes' (minsd/maxsd: a NaN argument gives b): GCC calls libm's
 * otherwise, and every call spills the step's registers. */
static inline double fmin_(double a, double b) { return a < b ? a : b; }
static inline double fmax_(double a, double b) { return a > b ? a : b; }
#undef FMIN
#undef FMAX
#define FMIN(a, b) fmin_(a, b)
#define FMAX(a, b) fmax_(a, b)
#if MARYLAND_LIBMVEC && defined(__AVX2__)
/* Independent scalar calls packed into one 4-lane call of glibc's libmvec. */
#include <immintrin.h>
__m256d _ZGVdN4v_sin(__m256d);
__m256d _ZGVdN4v_cos(__m256d);
__m256d _ZGVdN4vv_atan2(__m256d, __m256d);
__m256d _ZGVdN4v_exp(__m256d);
static inline void unpack_(__m256d v, int n, T *o0, T *o1, T *o2, T *o3) {
  double t[4];
  _mm256_storeu_pd(t, v);
  *o0 = t[0];
  if (n > 1) *o1 = t[1];
  if (n > 2) *o2 = t[2];
  if (n > 3) *o3 = t[3];
}
#define P4_(a, b, c, d) _mm256_set_pd(d, c, b, a)
#define SIN_X1(o0, a0) unpack_(_ZGVdN4v_sin(P4_(a0, a0, a0, a0)), 1, o0, 0, 0, 0)
#define SIN_X2(o0, o1, a0, a1) unpack_(_ZGVdN4v_sin(P4_(a0, a1, a1, a1)), 2, o0, o1, 0, 0)
#define SIN_X3(o0, o1, o2, a0, a1, a2) unpack_(_ZGVdN4v_sin(P4_(a0, a1, a2, a2)), 3, o0, o1, o2, 0)
#define SIN_X4(o0, o1, o2, o3, a0, a1, a2, a3) \
  unpack_(_ZGVdN4v_sin(P4_(a0, a1, a2, a3)), 4, o0, o1, o2, o3)
#define COS_X1(o0, a0) unpack_(_ZGVdN4v_cos(P4_(a0, a0, a0, a0)), 1, o0, 0, 0, 0)
#define COS_X2(o0, o1, a0, a1) unpack_(_ZGVdN4v_cos(P4_(a0, a1, a1, a1)), 2, o0, o1, 0, 0)
#define COS_X3(o0, o1, o2, a0, a1, a2) unpack_(_ZGVdN4v_cos(P4_(a0, a1, a2, a2)), 3, o0, o1, o2, 0)
#define COS_X4(o0, o1, o2, o3, a0, a1, a2, a3) \
  unpack_(_ZGVdN4v_cos(P4_(a0, a1, a2, a3)), 4, o0, o1, o2, o3)
#define ATAN2_X1(o0, y0, x0) \
  unpack_(_ZGVdN4vv_atan2(P4_(y0, y0, y0, y0), P4_(x0, x0, x0, x0)), 1, o0, 0, 0, 0)
#define ATAN2_X2(o0, o1, y0, x0, y1, x1) \
  unpack_(_ZGVdN4vv_atan2(P4_(y0, y1, y1, y1), P4_(x0, x1, x1, x1)), 2, o0, o1, 0, 0)
#define ATAN2_X3(o0, o1, o2, y0, x0, y1, x1, y2, x2) \
  unpack_(_ZGVdN4vv_atan2(P4_(y0, y1, y2, y2), P4_(x0, x1, x2, x2)), 3, o0, o1, o2, 0)
#define ATAN2_X4(o0, o1, o2, o3, y0, x0, y1, x1, y2, x2, y3, x3) \
  unpack_(_ZGVdN4vv_atan2(P4_(y0, y1, y2, y3), P4_(x0, x1, x2, x3)), 4, o0, o1, o2, o3)
#define EXP_X1(o0, a0) unpack_(_ZGVdN4v_exp(P4_(a0, a0, a0, a0)), 1, o0, 0, 0, 0)
#define EXP_X2(o0, o1, a0, a1) unpack_(_ZGVdN4v_exp(P4_(a0, a1, a1, a1)), 2, o0, o1, 0, 0)
#define EXP_X3(o0, o1, o2, a0, a1, a2) unpack_(_ZGVdN4v_exp(P4_(a0, a1, a2, a2)), 3, o0, o1, o2, 0)
#define EXP_X4(o0, o1, o2, o3, a0, a1, a2, a3) \
  unpack_(_ZGVdN4v_exp(P4_(a0, a1, a2, a3)), 4, o0, o1, o2, o3)
#endif

#else /* W lanes in GCC vector types */
typedef double T __attribute__((vector_size(8 * W)));
typedef long long M __attribute__((vector_size(8 * W)));
#define LOAD(a, j) (*(const T *)&(a)[(j) * W])
#define STORE(a, j, v) (*(T *)&(a)[(j) * W] = (v))
#define SPLAT(c) ((T){} + (c))
static inline T select_(M m, T a, T b) { return (T)((m & (M)a) | (~m & (M)b)); }
static inline T truth_(M m) { return (T)(m & (M)SPLAT(1.0)); }
static inline int any_negative_(T v) {
  int any = 0;
  for (int i = 0; i < W; ++i) any |= v[i] < 0.0;
  return any;
}
#define SELECT(m, a, b) select_(m, a, b)
#define ANY_NEGATIVE(v) any_negative_(v)
#define LT(a, b) truth_((a) < (b))
#define LE(a, b) truth_((a) <= (b))
#define EQ(a, b) truth_((a) == (b))
#define NE(a, b) truth_((a) != (b))
#define NOT(a) truth_((a) == 0.0)
#define AND(a, b) truth_(((a) != 0.0) & ((b) != 0.0))
#define OR(a, b) truth_(((a) != 0.0) | ((b) != 0.0))
#define IF_ELSE_ZERO(c, x) select_((c) != 0.0, x, SPLAT(0.0))
/* fmin/fmax as x86's minpd/maxpd (a < b ? a : b: a NaN argument gives b), in every build
 * (C99's would give a where b is NaN; here the NaN goes on to the divergence check). */
#if W == 8 && defined(__AVX512F__)
#include <immintrin.h>
#define FMIN(a, b) ((T)_mm512_min_pd((__m512d)(a), (__m512d)(b)))
#define FMAX(a, b) ((T)_mm512_max_pd((__m512d)(a), (__m512d)(b)))
#elif W == 4 && defined(__AVX__)
#include <immintrin.h>
#define FMIN(a, b) ((T)_mm256_min_pd((__m256d)(a), (__m256d)(b)))
#define FMAX(a, b) ((T)_mm256_max_pd((__m256d)(a), (__m256d)(b)))
#elif W == 2 && defined(__SSE2__)
#include <immintrin.h>
#define FMIN(a, b) ((T)_mm_min_pd((__m128d)(a), (__m128d)(b)))
#define FMAX(a, b) ((T)_mm_max_pd((__m128d)(a), (__m128d)(b)))
#else
#define FMIN(a, b) select_((a) < (b), a, b)
#define FMAX(a, b) select_((a) > (b), a, b)
#endif
#define FABS(a) ((T)((M)(a) & ((M){} + 0x7fffffffffffffffLL)))
static inline T sqrt_(T a) {
  T r;
  for (int i = 0; i < W; ++i) r[i] = __builtin_sqrt(a[i]);
  return r;
}
#define SQRT(a) sqrt_(a)
static inline T floor_(T a) {
  T r;
  for (int i = 0; i < W; ++i) r[i] = __builtin_floor(a[i]);
  return r;
}
#define FLOOR(a) floor_(a)
#if MARYLAND_LIBMVEC
#if W == 8
#define VECTOR_(f) _ZGVeN8v_##f
#define VECTOR2_(f) _ZGVeN8vv_##f
#elif W == 4
#define VECTOR_(f) _ZGVdN4v_##f
#define VECTOR2_(f) _ZGVdN4vv_##f
#elif W == 2
#define VECTOR_(f) _ZGVbN2v_##f
#define VECTOR2_(f) _ZGVbN2vv_##f
#else
#error "libmvec has no variant of this width: use MARYLAND_LANES 1, 2, 4 or 8"
#endif
T VECTOR_(sin)(T);
T VECTOR_(cos)(T);
T VECTOR2_(atan2)(T, T);
T VECTOR_(exp)(T);
#define SIN(a) VECTOR_(sin)(a)
#define COS(a) VECTOR_(cos)(a)
#define ATAN2(a, b) VECTOR2_(atan2)(a, b)
#define EXP(a) VECTOR_(exp)(a)
#else /* no libmvec: libm lane by lane */
static inline T sin_(T a) { T r; for (int i = 0; i < W; ++i) r[i] = sin(a[i]); return r; }
static inline T cos_(T a) { T r; for (int i = 0; i < W; ++i) r[i] = cos(a[i]); return r; }
static inline T exp_(T a) { T r; for (int i = 0; i < W; ++i) r[i] = exp(a[i]); return r; }
static inline T atan2_(T a, T b) {
  T r;
  for (int i = 0; i < W; ++i) r[i] = atan2(a[i], b[i]);
  return r;
}
#define SIN(a) sin_(a)
#define COS(a) cos_(a)
#define ATAN2(a, b) atan2_(a, b)
#define EXP(a) exp_(a)
#endif
/* An exact step's calls: the 4-lane (AVX2) routines the scalar build packs into, wherever
 * the CPU runs them (MARYLAND_SHARED_MVEC), whatever this build's own maths. */
#if MARYLAND_SHARED_MVEC && defined(__AVX2__) && (W != 4 || !MARYLAND_LIBMVEC)
#define EXACT_CALLS_ 1
#include <immintrin.h>
__m256d _ZGVdN4v_sin(__m256d);
__m256d _ZGVdN4v_cos(__m256d);
__m256d _ZGVdN4vv_atan2(__m256d, __m256d);
__m256d _ZGVdN4v_exp(__m256d);
static inline __m256d quarter_(T a, int i) { /* lanes i .. i + 3 (the last repeated) */
  double t[4];
  for (int j = 0; j < 4; ++j) t[j] = a[i + j < W ? i + j : W - 1];
  return _mm256_loadu_pd(t);
}
static inline void put_(T *r, int i, __m256d v) {
  double t[4];
  _mm256_storeu_pd(t, v);
  for (int j = 0; j < 4 && i + j < W; ++j) (*r)[i + j] = t[j];
}
static inline T exact1_(T a, __m256d (*f)(__m256d)) {
  T r = a;
  for (int i = 0; i < W; i += 4) put_(&r, i, f(quarter_(a, i)));
  return r;
}
static inline T exact2_(T a, T b, __m256d (*f)(__m256d, __m256d)) {
  T r = a;
  for (int i = 0; i < W; i += 4) put_(&r, i, f(quarter_(a, i), quarter_(b, i)));
  return r;
}
#define EXACT_SIN(a) exact1_(a, _ZGVdN4v_sin)
#define EXACT_COS(a) exact1_(a, _ZGVdN4v_cos)
#define EXACT_ATAN2(a, b) exact2_(a, b, _ZGVdN4vv_atan2)
#define EXACT_EXP(a) exact1_(a, _ZGVdN4v_exp)
#endif
#endif
#ifndef EXACT_CALLS_ /* W = 1 packs into the 4-lane routines, W = 4 calls them; or libm */
#define EXACT_CALLS_ 0
#endif

#ifndef SIN_X2 /* no packed calls: one call each */
#define SIN_X1(o0, a0) (*(o0) = SIN(a0))
#define COS_X1(o0, a0) (*(o0) = COS(a0))
#define ATAN2_X1(o0, y0, x0) (*(o0) = ATAN2(y0, x0))
#define EXP_X1(o0, a0) (*(o0) = EXP(a0))
#define SIN_X2(o0, o1, a0, a1) (*(o0) = SIN(a0), *(o1) = SIN(a1))
#define SIN_X3(o0, o1, o2, a0, a1, a2) (SIN_X2(o0, o1, a0, a1), *(o2) = SIN(a2))
#define SIN_X4(o0, o1, o2, o3, a0, a1, a2, a3) (SIN_X3(o0, o1, o2, a0, a1, a2), *(o3) = SIN(a3))
#define COS_X2(o0, o1, a0, a1) (*(o0) = COS(a0), *(o1) = COS(a1))
#define COS_X3(o0, o1, o2, a0, a1, a2) (COS_X2(o0, o1, a0, a1), *(o2) = COS(a2))
#define COS_X4(o0, o1, o2, o3, a0, a1, a2, a3) (COS_X3(o0, o1, o2, a0, a1, a2), *(o3) = COS(a3))
#define ATAN2_X2(o0, o1, y0, x0, y1, x1) (*(o0) = ATAN2(y0, x0), *(o1) = ATAN2(y1, x1))
#define ATAN2_X3(o0, o1, o2, y0, x0, y1, x1, y2, x2) \
  (ATAN2_X2(o0, o1, y0, x0, y1, x1), *(o2) = ATAN2(y2, x2))
#define ATAN2_X4(o0, o1, o2, o3, y0, x0, y1, x1, y2, x2, y3, x3) \
  (ATAN2_X3(o0, o1, o2, y0, x0, y1, x1, y2, x2), *(o3) = ATAN2(y3, x3))
#define EXP_X2(o0, o1, a0, a1) (*(o0) = EXP(a0), *(o1) = EXP(a1))
#define EXP_X3(o0, o1, o2, a0, a1, a2) (EXP_X2(o0, o1, a0, a1), *(o2) = EXP(a2))
#define EXP_X4(o0, o1, o2, o3, a0, a1, a2, a3) (EXP_X3(o0, o1, o2, a0, a1, a2), *(o3) = EXP(a3))
#endif
@LIMITED_EXP@
#define ALIGNED_ __attribute__((aligned(64)))
/* A step, inlined into its run (GCC's limits would call the larger, exact ones, and the
 * loop's invariant work on the parameters would stay in every step). */
#define STEP_ static inline __attribute__((always_inline))
/* What an exact step is compiled with: no contraction of a * b + c into FMA, which the
 * compiler decides differently for scalar and vector code. */
#define EXACT_ __attribute__((optimize("fp-contract=off")))
@NOISE_DRAWS@

/* The run ABI, for every structure (arrays lane-minor: element j of lane l at [j * W + l]):
 *   long maryland_run_closed_loop_<structure>(long steps, const double *x0, const double *u,
 *       long u_lanes, const long long *seeds, const double *params, const double *constants,
 *       double *metrics, double *traces)
 * steps     N: the run's rows are t_0 .. t_N (N + 1 evaluations of the step)
 * x0        [n_x][W] initial states
 * u         [N + 1][n_u][u_lanes] reference inputs per row, u_lanes 1 (shared) or W
 * seeds     NULL (u's noise block as given), or [W]: each lane's noise seed; a discrete
 *           step's noise block is then the lane's next sample's draws at each row whose
 *           tick is not 0 (noise_draws_), 0 between
 * params    [n_params][W], constants [n_constants][W]
 * metrics   [n_metrics][W] out (the metric names are in MANIFEST.json)
 * traces    NULL, or [N + 1][n_x + n_y][W] out: the state and the outputs of each row
 * Returns the number of rows computed (fewer than N + 1 once every lane has diverged).
 * The point maps:
 *   void maryland_points_<name>(long n, const double *points, const double *params,
 *       double *out, long *first_bad)
 * points    [n][n_point] shared by the lanes, params [n_params][W] one set per lane
 * out       [n][n_out][W] out
 * first_bad [W] out: per lane the first point whose output is not finite or whose bounded
 *           entries (the IK's reach) leave [-1, 1], or -1
 *   void maryland_points_<name>_along(long n, const double *points, long stride,
 *       const double *params, double *out, double *into, long into_stride, long into_width,
 *       long *first_bad)
 * the same map for one parameter set, W points a call: entry j of point k at
 * points[j * stride + k] (entry-major), params [n_params], out NULL or [n][n_out],
 * first_bad [1]; into NULL, or point k's first into_width outputs at into + k * into_stride
 * The noise:
 *   void maryland_noise_draws(long long seed, long samples, double *out)
 * out       [samples][3] out: the first samples' draws of the run of seed (noise_draws_)
 * The environments (arrays environment-major: entry j of environment e at [e * width + j]):
 *   void maryland_environment_step(long n, long substeps, double *state,
 *       const double *voltage, const double *params, long params_stride,
 *       const double *constants, const long long *seeds, const long long *samples,
 *       double *observed)
 * state     [n][n_x] in and out: each environment's plant, substeps RK4 steps on
 * voltage   NULL (0 V) or [n][3] held over them
 * params    environment e's at params + e * params_stride (0: one set for all)
 * constants [n_constants] shared
 * seeds     NULL (no noise), or [n] with samples [n]: environment e's noise is sample
 *           samples[e] of the run of seeds[e] (noise_sample_)
 * observed  [n][n_observed] out: the observation at the state after the steps */
int maryland_run_lanes(void) { return W; }
"""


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
        The same numbers in every build (W = 1, 2, 4, 8): no FMA contraction, and every
        sin, cos, atan2 and exp through libmvec's 4-lane (AVX2) routines, which the
        scalar build packs its calls into and the 2- and 8-lane builds call four lanes
        at a time (their own routines round differently); libm in every build where
        libmvec is missing. An encoder's rounding makes a run's course depend on the
        last bit of its angles, so the general step is exact: a sweep's row (the lanes)
        and ``simulate`` of it (W = 1) agree bit for bit.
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
    # an exact step calls the routines every build shares (EXACT_SIN ...), restored after
    calls = ("SIN", "COS", "ATAN2", "EXP")
    before = after = ""
    if spec.exact:
        before = (
            "#if EXACT_CALLS_\n"
            + "".join(f'#pragma push_macro("{f}")\n#undef {f}\n' for f in calls)
            + "#define SIN(a) EXACT_SIN(a)\n#define COS(a) EXACT_COS(a)\n"
            "#define ATAN2(a, b) EXACT_ATAN2(a, b)\n#define EXP(a) EXACT_EXP(a)\n#endif\n"
        )
        after = "#if EXACT_CALLS_\n" + "".join(f'#pragma pop_macro("{f}")\n' for f in calls)
        after += "#endif\n"
    noise, draws = "    (void)seeds; /* (this step reads none) */\n", ""
    if spec.noise is not None:
        draws = """  double drawn[W * 3 * NOISE_CHUNK_]; /* each lane's chunk of noise draws */
  int used[W]; /* of it */
  word_ chunks[W]; /* made */
  for (int l = 0; l < W; ++l) used[l] = NOISE_CHUNK_, chunks[l] = 0;
"""
        at, tick = spec.noise
        noise = f"""    if (seeds) {{ /* each lane's next sample's draws at its ticks */
      for (int l = 0; l < W; ++l) {{
        for (int i = 0; i < 3; ++i) uk[({at} + i) * W + l] = 0.0;
        if (uk[{tick} * W + l] == 0.0) continue;
        double *chunk = drawn + l * 3 * NOISE_CHUNK_;
        if (used[l] == NOISE_CHUNK_) noise_chunk_((word_)seeds[l], chunks[l]++, chunk), used[l] = 0;
        for (int i = 0; i < 3; ++i) uk[({at} + i) * W + l] = chunk[3 * used[l] + i];
        ++used[l];
      }}
    }}
"""
    declare, zero, update, final = _accumulators(spec)
    diverged = RUN_COLUMNS.index(DIVERGED_STEP)
    name = spec.symbol.removeprefix("maryland_run_")
    return f"""
/* {name}: {step.n_instructions()} instructions per step; x {n_x}, u {n_u}, params {n_p},
 * constants {n_c}, y {n_y}. */
{before}{exact}STEP_ void step_{name}(const double *restrict x, const double *restrict u,
    const double *restrict p, const double *restrict c, double *restrict x_next,
    double *restrict y) {{
{body}
}}
{after}
{exact}long {spec.symbol}(long steps, const double *x0, const double *u, long u_lanes,
    const long long *seeds, const double *params, const double *constants, double *metrics,
    double *traces) {{
  double x[{n_x} * W] ALIGNED_, x_next[{n_x} * W] ALIGNED_, uk[{n_u} * W] ALIGNED_;
  double p[{n_p} * W] ALIGNED_, c[{n_c} * W] ALIGNED_, y[{n_y} * W] ALIGNED_;
  double diverged[W] ALIGNED_;
{draws}{declare}
  memcpy(x, x0, sizeof x);
  memcpy(p, params, sizeof p);
  memcpy(c, constants, sizeof c);
{zero}
  for (int l = 0; l < W; ++l) diverged[l] = -1.0;
  long k = 0;
  int alive = 1;
  for (; k <= steps && alive; ++k) {{
    const double *row = u + k * {n_u} * u_lanes;
    if (u_lanes == 1)
      for (int j = 0; j < {n_u}; ++j) STORE(uk, j, SPLAT(row[j]));
    else
      memcpy(uk, row, sizeof uk);
{noise}    step_{name}(x, uk, p, c, x_next, y);
    /* A lane whose state is not finite dies at this row: its metrics freeze. */
    T bad = SPLAT(0.0);
    for (int j = 0; j < {n_x}; ++j) {{
      const T v = LOAD(x, j);
      bad += v - v; /* NaN once any entry is NaN or infinite */
    }}
    const T before = LOAD(diverged, 0);
    const T now = SELECT((before < 0.0) & (bad != 0.0), SPLAT((double)k), before);
    STORE(diverged, 0, now);
    const M live = now < 0.0;
{update}
    alive = ANY_NEGATIVE(now);
    if (traces) {{
      double *out = traces + k * {n_x + n_y} * W;
      memcpy(out, x, sizeof x);
      memcpy(out + {n_x} * W, y, sizeof y);
    }}
    memcpy(x, x_next, sizeof x);
  }}
  for (int l = 0; l < W; ++l) {{
{final}
    metrics[{diverged} * W + l] = diverged[l];
  }}
  return k;
}}
"""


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
    return f"""
/* {name}: {function.n_instructions()} instructions per point; point {n_point}, params {n_p},
 * out {n_out}. */
static inline void point_{name}(const double *restrict point, const double *restrict p,
    double *restrict out) {{
{body}
}}

void maryland_points_{name}(long n, const double *points, const double *params, double *out,
    long *first_bad) {{
  double point[{n_point} * W] ALIGNED_, p[{n_p} * W] ALIGNED_, o[{n_out} * W] ALIGNED_;
  memcpy(p, params, sizeof p);
  for (int l = 0; l < W; ++l) first_bad[l] = -1;
  for (long k = 0; k < n; ++k) {{
    for (int j = 0; j < {n_point}; ++j) STORE(point, j, SPLAT(points[k * {n_point} + j]));
    point_{name}(point, p, o);
    memcpy(out + k * {n_out} * W, o, sizeof o);
    for (int l = 0; l < W; ++l) {{
      if (first_bad[l] >= 0) continue;
      int good = 1;
      for (int j = 0; j < {n_out}; ++j) good &= isfinite(o[j * W + l]) != 0;
      for (int j = {low}; j < {high}; ++j) good &= fabs(o[j * W + l]) <= 1.0;
      if (!good) first_bad[l] = k;
    }}
  }}
}}

void maryland_points_{name}_along(long n, const double *points, long stride,
    const double *params, double *out, double *into, long into_stride, long into_width,
    long *first_bad) {{
  double point[{n_point} * W] ALIGNED_, p[{n_p} * W] ALIGNED_, o[{n_out} * W] ALIGNED_;
  double lanes_bad[W] ALIGNED_;
  for (int j = 0; j < {n_p}; ++j) STORE(p, j, SPLAT(params[j]));
  *first_bad = -1;
  for (long k = 0; k < n; k += W) {{
    for (int l = 0; l < W; ++l) {{
      const long at = k + l < n ? k + l : n - 1; /* the last call's spare lanes repeat a point */
      for (int j = 0; j < {n_point}; ++j) point[j * W + l] = points[j * stride + at];
    }}
    point_{name}(point, p, o);
    /* NaN in the lanes whose outputs are not all finite or whose bounded ones leave [-1, 1] */
    T bad = SPLAT(0.0);
    for (int j = 0; j < {n_out}; ++j) {{
      const T v = LOAD(o, j);
      bad += v - v;
    }}
    for (int j = {low}; j < {high}; ++j)
      bad += SELECT(FABS(LOAD(o, j)) <= 1.0, SPLAT(0.0), SPLAT(NAN));
    STORE(lanes_bad, 0, bad);
    for (int l = 0; l < W && k + l < n; ++l) {{
      if (lanes_bad[l] != 0.0 && *first_bad < 0) *first_bad = k + l;
      if (out)
        for (int j = 0; j < {n_out}; ++j) out[(k + l) * {n_out} + j] = o[j * W + l];
      if (into)
        for (int j = 0; j < into_width; ++j) into[(k + l) * into_stride + j] = o[j * W + l];
    }}
  }}
}}
"""


#: The measurement noise's draws, in every build the same (`..runtime.sim.noise` defines
#: them and says why they are made here, in the loop).
NOISE_DRAWS = r"""
/* The measurement noise (runtime/sim/noise.py): sample j (from 0) of the run of seed s
 * reads words 2 j and 2 j + 1 of Philox4x64-10 under key (s, 0) (NumPy's
 * Philox(key=s).random_raw: block b from 1 holds words 4 (b - 1) .. 4 b - 1), four
 * uniforms u = (2 k + 1) 2^-24 from the top 23 bits k of each word's high and low half,
 * and three standard normals by Box-Muller in single precision:
 * r0 (cos, sin)(2 pi u1), r2 cos(2 pi u3) with r = sqrt(-2 log u). A lane draws
 * NOISE_CHUNK_ samples at a time; logf, sinf and cosf are libmvec's 8-lane AVX2 routines
 * element by element in every build where the CPU runs them (MARYLAND_SHARED_MVEC, set
 * apart from the build's own maths; libm elsewhere): a draw does not depend on W or on
 * what is drawn beside it. */
typedef unsigned long long word_;
#define NOISE_CHUNK_ 16 /* samples a lane draws at once: 8 blocks, two 8-lane calls each */
static inline void philox_(word_ counter, word_ key, word_ *out) {
  word_ c0 = counter, c1 = 0, c2 = 0, c3 = 0, k0 = key, k1 = 0;
  for (int round = 0; round < 10; ++round) {
    const unsigned __int128 p0 = (unsigned __int128)0xD2E7470EE14C6C93ULL * c0;
    const unsigned __int128 p2 = (unsigned __int128)0xCA5A826395121157ULL * c2;
    const word_ hi0 = (word_)(p0 >> 64), hi2 = (word_)(p2 >> 64);
    c0 = hi2 ^ c1 ^ k0;
    c1 = (word_)p2;
    c2 = hi0 ^ c3 ^ k1;
    c3 = (word_)p0;
    k0 += 0x9E3779B97F4A7C15ULL;
    k1 += 0xBB67AE8584CAA73BULL;
  }
  out[0] = c0, out[1] = c1, out[2] = c2, out[3] = c3;
}
/* (2 k + 1) 2^-24 for the top 23 bits k of a word's high (half 1) or low (half 0) half. */
static inline float uniform_(word_ w, int half) {
  return (float)((((w >> (32 * half + 9)) & 0x7FFFFF) << 1) | 1) * 0x1p-24f;
}
#if MARYLAND_SHARED_MVEC && defined(__AVX2__)
#include <immintrin.h>
__m256 _ZGVdN8v_logf(__m256);
__m256 _ZGVdN8v_sinf(__m256);
__m256 _ZGVdN8v_cosf(__m256);
#define NOISE_MAP_N_(f, a, n)            \
  for (int i_ = 0; i_ < (n); i_ += 8) \
  _mm256_store_ps((a) + i_, _ZGVdN8v_##f(_mm256_load_ps((a) + i_)))
#else
#define NOISE_MAP_N_(f, a, n) \
  for (int i_ = 0; i_ < (n); ++i_) (a)[i_] = f((a)[i_])
#endif
#define NOISE_MAP_(f, a) NOISE_MAP_N_(f, a, NOISE_CHUNK_)
/* z [NOISE_CHUNK_][3]: the draws of samples chunk NOISE_CHUNK_ .. of the run of key. */
EXACT_ static void noise_chunk_(word_ key, word_ chunk, double *z) {
  float r0[NOISE_CHUNK_] ALIGNED_, r2[NOISE_CHUNK_] ALIGNED_, c1[NOISE_CHUNK_] ALIGNED_;
  float s1[NOISE_CHUNK_] ALIGNED_, c3[NOISE_CHUNK_] ALIGNED_;
  const float two_pi = 0x1.921fb6p+2f;
  for (int b = 0; b < NOISE_CHUNK_ / 2; ++b) {
    word_ w[4];
    philox_(chunk * (NOISE_CHUNK_ / 2) + b + 1, key, w);
    for (int h = 0; h < 2; ++h) { /* sample 2 b + h: words 2 h, 2 h + 1 */
      const int j = 2 * b + h;
      r0[j] = uniform_(w[2 * h], 1), c1[j] = two_pi * uniform_(w[2 * h], 0);
      r2[j] = uniform_(w[2 * h + 1], 1), c3[j] = two_pi * uniform_(w[2 * h + 1], 0);
      s1[j] = c1[j];
    }
  }
  NOISE_MAP_(logf, r0);
  NOISE_MAP_(logf, r2);
  NOISE_MAP_(cosf, c1);
  NOISE_MAP_(sinf, s1);
  NOISE_MAP_(cosf, c3);
  for (int j = 0; j < NOISE_CHUNK_; ++j) {
    const float q0 = sqrtf(-2.0f * r0[j]), q2 = sqrtf(-2.0f * r2[j]);
    z[3 * j] = q0 * c1[j], z[3 * j + 1] = q0 * s1[j], z[3 * j + 2] = q2 * c3[j];
  }
}
/* z [3]: the draws of sample j alone of the run of key, noise_chunk_'s numbers (its
 * block, its half, the same routines on a vector of eight copies). */
EXACT_ static void noise_sample_(word_ key, word_ j, double *z) {
  float r0[8] ALIGNED_, r2[8] ALIGNED_, c1[8] ALIGNED_, s1[8] ALIGNED_, c3[8] ALIGNED_;
  const float two_pi = 0x1.921fb6p+2f;
  word_ w[4];
  philox_(j / 2 + 1, key, w);
  const int h = (int)(j % 2);
  for (int i = 0; i < 8; ++i) {
    r0[i] = uniform_(w[2 * h], 1), c1[i] = two_pi * uniform_(w[2 * h], 0);
    r2[i] = uniform_(w[2 * h + 1], 1), c3[i] = two_pi * uniform_(w[2 * h + 1], 0);
    s1[i] = c1[i];
  }
  NOISE_MAP_N_(logf, r0, 8);
  NOISE_MAP_N_(logf, r2, 8);
  NOISE_MAP_N_(cosf, c1, 8);
  NOISE_MAP_N_(sinf, s1, 8);
  NOISE_MAP_N_(cosf, c3, 8);
  const float q0 = sqrtf(-2.0f * r0[0]), q2 = sqrtf(-2.0f * r2[0]);
  z[0] = q0 * c1[0], z[1] = q0 * s1[0], z[2] = q2 * c3[0];
}
void maryland_noise_draws(long long seed, long samples, double *out) {
  double z[3 * NOISE_CHUNK_];
  for (long k = 0; k < samples; k += NOISE_CHUNK_) {
    noise_chunk_((word_)seed, (word_)(k / NOISE_CHUNK_), z);
    const long n = samples - k < NOISE_CHUNK_ ? samples - k : NOISE_CHUNK_;
    memcpy(out + 3 * k, z, 3 * n * sizeof(double));
  }
}
"""


#: exp at the clamps of the friction's exponents (`..dynamics.EXP_ARGUMENT_LIMIT`): the
#: table's value in every build, and no call where every argument sits at a clamp.
_LIMITED_EXP = r"""
/* exp(+-EXP_LIMIT_), where derive/dynamics.py clamps the friction's exponents (a moving
 * joint's smooth sign, a fast one's Stribeck hump): the correctly rounded value from this
 * table in every build (the routines may differ in the last bit), and no call at all when
 * every argument sits there. */
#define EXP_LIMIT_ @LIMIT@
#define EXP_AT_HIGH_ @HIGH@ /* exp(EXP_LIMIT_) */
#define EXP_AT_LOW_ @LOW@ /* exp(-EXP_LIMIT_) */
#define AT_EXP_LIMIT_(a) ((a) == EXP_LIMIT_ || (a) == -EXP_LIMIT_)
#if W == 1
static inline double exp_raw_(double a) { return EXP(a); }
static inline double exp_limited_(double a) {
  return AT_EXP_LIMIT_(a) ? ((a) > 0.0 ? EXP_AT_HIGH_ : EXP_AT_LOW_) : exp_raw_(a);
}
#undef EXP
#define EXP(a) exp_limited_(a)
#if MARYLAND_LIBMVEC && defined(__AVX2__) /* the packed calls */
static inline void exp_x_(int n, double *o0, double *o1, double *o2, double *o3, double a0,
                          double a1, double a2, double a3) {
  const double a[4] = {a0, a1, a2, a3};
  double *const o[4] = {o0, o1, o2, o3};
  double r[4] = {0.0, 0.0, 0.0, 0.0};
  int call = 0;
  for (int i = 0; i < n; ++i) call |= !AT_EXP_LIMIT_(a[i]);
  if (call) _mm256_storeu_pd(r, _ZGVdN4v_exp(P4_(a0, a1, a2, a3)));
  for (int i = 0; i < n; ++i)
    *o[i] = AT_EXP_LIMIT_(a[i]) ? (a[i] > 0.0 ? EXP_AT_HIGH_ : EXP_AT_LOW_) : r[i];
}
#undef EXP_X1
#undef EXP_X2
#undef EXP_X3
#undef EXP_X4
#define EXP_X1(o0, a0) exp_x_(1, o0, 0, 0, 0, a0, a0, a0, a0)
#define EXP_X2(o0, o1, a0, a1) exp_x_(2, o0, o1, 0, 0, a0, a1, a1, a1)
#define EXP_X3(o0, o1, o2, a0, a1, a2) exp_x_(3, o0, o1, o2, 0, a0, a1, a2, a2)
#define EXP_X4(o0, o1, o2, o3, a0, a1, a2, a3) exp_x_(4, o0, o1, o2, o3, a0, a1, a2, a3)
#endif
#else
static inline int all_(M m) {
  int all = 1;
  for (int i = 0; i < W; ++i) all &= m[i] != 0;
  return all;
}
#define LIMITED_EXP_(name, routine)                                           \
  static inline T name(T a) {                                                 \
    const M at = (a == EXP_LIMIT_) | (a == -EXP_LIMIT_);                      \
    const T table = select_(a > 0.0, SPLAT(EXP_AT_HIGH_), SPLAT(EXP_AT_LOW_)); \
    return all_(at) ? table : select_(at, table, routine(a));                 \
  }
static inline T exp_raw_(T a) { return EXP(a); }
LIMITED_EXP_(exp_limited_, exp_raw_)
#undef EXP
#define EXP(a) exp_limited_(a)
#if EXACT_CALLS_
static inline T exact_exp_raw_(T a) { return EXACT_EXP(a); }
LIMITED_EXP_(exact_exp_limited_, exact_exp_raw_)
#undef EXACT_EXP
#define EXACT_EXP(a) exact_exp_limited_(a)
#endif
#endif
"""


def environment_function(symbol: str, step: ca.Function, observation: ca.Function) -> str:
    """C of the Gymnasium environments' step, ``symbol``: n environments
    W at a time, each a lane (`..runtime.loop.graph.build_environment_step` and
    ``build_environment_observation``; the signature is in the preamble's table)."""
    n_x, n_p, n_c = step.nnz_in(0), step.nnz_in(2), step.nnz_in(3)
    n_o = observation.nnz_out(0)
    advance = step_body(read_graph(step), ("x", "u", "p", "c"), ("x_next",))
    observe = step_body(read_graph(observation), ("x", "z", "p", "c"), ("o",))
    return f"""
/* environment: {step.n_instructions()} instructions per RK4 step, {observation.n_instructions()}
 * per observation; x {n_x}, voltage 3, params {n_p}, constants {n_c}, observed {n_o}. */
STEP_ void environment_step_(const double *restrict x, const double *restrict u,
    const double *restrict p, const double *restrict c, double *restrict x_next) {{
{advance}
}}
STEP_ void environment_observe_(const double *restrict x, const double *restrict z,
    const double *restrict p, const double *restrict c, double *restrict o) {{
{observe}
}}

void {symbol}(long n, long substeps, double *state, const double *voltage,
    const double *params, long params_stride, const double *constants,
    const long long *seeds, const long long *samples, double *observed) {{
  double x[{n_x} * W] ALIGNED_, x_next[{n_x} * W] ALIGNED_, u[3 * W] ALIGNED_;
  double z[3 * W] ALIGNED_, p[{n_p} * W] ALIGNED_, c[{n_c} * W] ALIGNED_;
  double o[{n_o} * W] ALIGNED_;
  for (int j = 0; j < {n_c}; ++j) STORE(c, j, SPLAT(constants[j]));
  if (params_stride == 0) /* one robot for all: its parameters once */
    for (int j = 0; j < {n_p}; ++j) STORE(p, j, SPLAT(params[j]));
  for (int j = 0; j < 3 * W; ++j) z[j] = 0.0;
  for (long k = 0; k < n; k += W) {{
    for (int l = 0; l < W; ++l) {{
      const long e = k + l < n ? k + l : n - 1; /* the last call's spare lanes repeat one */
      for (int j = 0; j < {n_x}; ++j) x[j * W + l] = state[e * {n_x} + j];
      for (int j = 0; j < 3; ++j) u[j * W + l] = voltage ? voltage[e * 3 + j] : 0.0;
      if (params_stride != 0)
        for (int j = 0; j < {n_p}; ++j) p[j * W + l] = params[e * params_stride + j];
      if (seeds) {{
        double draws[3];
        noise_sample_((word_)seeds[e], (word_)samples[e], draws);
        for (int j = 0; j < 3; ++j) z[j * W + l] = draws[j];
      }}
    }}
    for (long s = 0; s < substeps; ++s) {{
      environment_step_(x, u, p, c, x_next);
      memcpy(x, x_next, sizeof x);
    }}
    environment_observe_(x, z, p, c, o);
    for (int l = 0; l < W && k + l < n; ++l) {{
      for (int j = 0; j < {n_x}; ++j) state[(k + l) * {n_x} + j] = x[j * W + l];
      for (int j = 0; j < {n_o}; ++j) observed[(k + l) * {n_o} + j] = o[j * W + l];
    }}
  }}
}}
"""


def _limited_exp() -> str:
    """`_LIMITED_EXP` for `..dynamics.EXP_ARGUMENT_LIMIT`, exp of it correctly rounded."""
    # to 60 digits, far past double's: float() then rounds once, correctly
    high, low = (float(sp.exp(sign * EXP_ARGUMENT_LIMIT).evalf(60)) for sign in (1, -1))
    return (
        _LIMITED_EXP.replace("@LIMIT@", f"{float(EXP_ARGUMENT_LIMIT)!r}")
        .replace("@HIGH@", high.hex())
        .replace("@LOW@", low.hex())
    )


def render(
    runs: Sequence[RunFunction],
    point_maps: Sequence[tuple[ca.Function, slice | None]],
    preamble: str,
    environment: tuple[str, ca.Function, ca.Function] | None = None,
) -> str:
    """The whole C file: ``preamble`` (the generator's comment), the macros, every run,
    every point map (each with its bounded entries, `points_function`) and, given, the
    environments' step (its C name, the step and the observation: `environment_function`)."""
    macros = PREAMBLE.replace("@SCALAR_MACROS@", SCALAR_MACROS)
    macros = macros.replace("@LIMITED_EXP@", _limited_exp()).replace("@NOISE_DRAWS@", NOISE_DRAWS)
    functions = "".join(run_function(spec) for spec in runs)
    maps = "".join(points_function(function, bounded) for function, bounded in point_maps)
    step = environment_function(*environment) if environment is not None else ""
    return preamble + macros + functions + maps + step
