"""SX graphs as C statements: CasADi's instruction API read into straight-line SSA code.

`read_graph` turns an SX function into `Instruction`s, every result named
once (``v<k>``), so that each value is a C ``const`` and register allocation
is the compiler's; `step_body` prints them as C statements in macros (``T``,
``LOAD``, ``STORE``, ``LT``, ``ATAN2``, ...) that the including file defines:
one reciprocal per denominator used more than once, multiplication by the
reciprocal of a constant denominator, and optionally independent calls of
atan2, sin and cos packed into one 4-lane call (``ATAN2_X3(...)``); in an exact
step, every variable denominator through its reciprocal, and the packed calls those of
the project's own maths, exp among them (``OWN_EXP_X3(...)``).

`OWN_MATHS` is the project's exp, sin, cos and atan2, the same operations in every
build and in the export: an exact step (a run whose encoders make its course hang on
the last bit) and the export call them, so both give the same bits on any machine
whose compiler does not contract a * b + c (libm's and libmvec's routines differ in
the last bit, and a count can flip on it).

`SCALAR_MACROS` defines them for plain C99 doubles: the standalone C export
(`..interop.c_export`) includes them as they are, and the whole-run generator
(``derive/run_c.py``) for its one-lane build, beside its own for W lanes of GCC
vector types. Runtime code, no SymPy.
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from ..fileio import template

#: Elementwise operations the printer knows, as the preamble's macro names.
_MACROS = {
    ca.OP_LT: "LT",
    ca.OP_LE: "LE",
    ca.OP_EQ: "EQ",
    ca.OP_NE: "NE",
    ca.OP_AND: "AND",
    ca.OP_OR: "OR",
    ca.OP_NOT: "NOT",
    ca.OP_IF_ELSE_ZERO: "IF_ELSE_ZERO",
    ca.OP_FMIN: "FMIN",
    ca.OP_FMAX: "FMAX",
    ca.OP_SQRT: "SQRT",
    ca.OP_FABS: "FABS",
    ca.OP_SIGN: "SIGN",  # d|x|/dx, in the loop's Jacobian (no run or export uses it)
    ca.OP_SIN: "SIN",
    ca.OP_COS: "COS",
    ca.OP_ATAN2: "ATAN2",
    ca.OP_ACOS: "ACOS",  # the IK's theta3 (the standalone export; no run uses it)
    ca.OP_EXP: "EXP",  # the joints' friction: its smooth sign and Stribeck hump
    ca.OP_FLOOR: "FLOOR",  # an encoder's count
}
_ARITHMETIC = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}

#: The project's exp, sin, cos and atan2 on ``T`` (``exp_own_`` ...), given ``SPLAT``,
#: ``U_``, ``own_bits_``, ``own_double_`` and ``OWN_CHOOSE_``: one text for every build's
#: exact step and for the C export, so that they agree to the bit where libm's and
#: libmvec's routines differ in the last (an encoder's count can hang on it).
OWN_MATHS = template(__file__, "own_maths.c.in")

#: The printed statements' macros for plain C99 doubles (one value per ``T``), and the
#: project's exp, sin, cos and atan2 on them (`OWN_MATHS`).
SCALAR_MACROS = (
    r"""typedef double T;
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
#define SIGN(a) ((a) < 0.0 ? -1.0 : (a) > 0.0 ? 1.0 : (a))
#define SIN(a) sin_own_(a)
#define COS(a) cos_own_(a)
#define ATAN2(a, b) atan2_own_(a, b)
#define ACOS(a) acos(a)
#define EXP(a) exp_own_(a)
#define FLOOR(a) floor(a)
#define FMA(a, b, c) fma(a, b, c)
#include <stdint.h>
#include <string.h>
typedef uint64_t U_;
static inline U_ own_bits_(T d) {
  U_ u;
  memcpy(&u, &d, sizeof u);
  return u;
}
static inline T own_double_(U_ u) {
  T d;
  memcpy(&d, &u, sizeof d);
  return d;
}
#define OWN_CHOOSE_(m, a, b) ((m) ? (a) : (b))
typedef char own_double_is_64_bits_[sizeof(T) == 8 ? 1 : -1]; /* the bit tricks need it */
"""
    + OWN_MATHS
)
#: Calls worth packing into one vector call in the scalar build: libmvec's (exp is always
#: the project's own); an exact step packs its own exp too (`OWN_MATHS` on four doubles).
_PACKED = (ca.OP_ATAN2, ca.OP_SIN, ca.OP_COS)
_PACK_WIDTH = 4
_OP_NAMES = {getattr(ca, name): name for name in dir(ca) if name.startswith("OP_")}


@dataclass(frozen=True)
class Instruction:
    """One SX instruction in SSA form.

    ``op`` is CasADi's opcode; ``args`` the SSA names it reads (for OP_INPUT
    the input index and element, for OP_OUTPUT the value written); ``out`` its
    SSA name (for OP_OUTPUT the output index and element); ``value`` the
    constant of OP_CONST.
    """

    op: int
    args: tuple
    out: object
    value: float = 0.0


def read_graph(function: ca.Function) -> list[Instruction]:
    """The instructions of SX ``function``, each result given its own name (SSA).

    CasADi's work vector reuses slots; renaming every result makes each value
    a C ``const`` and leaves register allocation to the C compiler.
    """
    if not function.is_a("SXFunction"):
        raise TypeError(f"{function.name()} is not an SX function: the printer reads SX graphs")
    names: dict[int, str] = {}
    program = []
    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        inputs, outputs = function.instruction_input(k), function.instruction_output(k)
        if op == ca.OP_OUTPUT:
            program.append(Instruction(op, (names[inputs[0]],), tuple(outputs)))
            continue
        if op in (ca.OP_INPUT, ca.OP_CONST):
            args: tuple = tuple(inputs)
        else:
            args = tuple(names[i] for i in inputs)
        name = f"v{k}"
        program.append(Instruction(op, args, name, function.instruction_constant(k)))
        names[outputs[0]] = name
    unknown = {i.op for i in program} - {
        *_MACROS, *_ARITHMETIC, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_SQ, ca.OP_TWICE,
        ca.OP_NEG, ca.OP_ASSIGN,
    }  # fmt: skip
    if unknown:
        raise ValueError(
            f"{function.name()} uses operations the printer does not know: "
            + ", ".join(sorted(_OP_NAMES.get(op, str(op)) for op in unknown))
        )
    return program


def _packed_groups(
    program: list[Instruction], calls: Sequence[int]
) -> tuple[dict[int, list[list[int]]], set[int]]:
    """Independent calls of one function (each of ``calls``' operations), packed in groups
    of up to four.

    A call can run anywhere after its arguments are computed and before its
    result is first used; calls whose windows overlap can share one vector
    call. Intervals stabbed greedily at their earliest end (optimal for
    interval stabbing), four at a time.

    Returns
    -------
    dict of int to list of list of int
        Position in ``program`` -> the groups (instruction indices) to emit
        just before it.
    set of int
        The instructions that a group replaces.
    """
    defined = {i.out: n for n, i in enumerate(program) if isinstance(i.out, str)}
    first_use: dict[str, int] = {}
    for n, instruction in enumerate(program):
        if instruction.op not in (ca.OP_INPUT, ca.OP_CONST):
            for arg in instruction.args:
                first_use.setdefault(arg, n)
    groups: dict[int, list[list[int]]] = collections.defaultdict(list)
    replaced: set[int] = set()
    for op in calls:
        windows = sorted(
            (
                (max(defined[a] for a in program[n].args), first_use[str(program[n].out)], n)
                for n, i in enumerate(program)
                if i.op == op
            ),
            key=lambda window: (window[1], window[2]),
        )
        while windows:
            end = windows[0][1]
            members = [w for w in windows if w[0] < end][:_PACK_WIDTH]
            if len(members) > 1:
                groups[end].append(sorted(w[2] for w in members))
                replaced.update(w[2] for w in members)
            for w in members:
                windows.remove(w)
    return groups, replaced


def _gathered(program: list[Instruction], calls: Sequence[int]) -> list[Instruction]:
    """``program`` reordered so that independent calls of one function (each of ``calls``'
    operations) sit side by side, up to four, and the window packing (`_packed_groups`)
    packs them: each group is
    emitted once all its members' arguments are, and the instructions that read a member
    wait for it; everything else keeps its order. CasADi's order puts each call's first
    user right after it (a joint's friction exps), so that calls whose arguments are
    ready together rarely overlap in their windows. The values are the same (SSA); only
    where the C compiler contracts a * b + c could the order matter, so the printer
    gathers only exact steps. ``program`` itself where no order packs them."""
    positions = [n for n, i in enumerate(program) if i.op in calls]
    if not positions:
        return program
    defined = {i.out: n for n, i in enumerate(program) if isinstance(i.out, str)}
    users: dict[str, list[int]] = collections.defaultdict(list)
    for n, instruction in enumerate(program):
        if instruction.op not in (ca.OP_INPUT, ca.OP_CONST):
            for arg in instruction.args:
                users[arg].append(n)

    def downstream(n: int) -> set[int]:
        seen, stack = set(), [n]
        while stack:
            for user in users.get(str(program[stack.pop()].out), ()):
                if user not in seen:
                    seen.add(user)
                    stack.append(user)
        return seen

    group_of: dict[int, tuple[int, ...]] = {}
    for op in calls:
        ready = sorted(
            (max(defined[a] for a in program[n].args), n) for n in positions if program[n].op == op
        )
        group: list[int] = []
        reach: set[int] = set()
        for _, n in [*ready, (0, -1)]:  # (-1: the end, closing the last group)
            if n < 0 or len(group) == _PACK_WIDTH or n in reach:
                group_of.update({member: tuple(group) for member in group})
                group, reach = [], set()
            if n >= 0:
                group.append(n)
                reach |= downstream(n)
    emitted: set[str] = set()
    order: list[Instruction] = []

    def is_ready(n: int) -> bool:
        instruction = program[n]
        return instruction.op in (ca.OP_INPUT, ca.OP_CONST) or all(
            a in emitted for a in instruction.args
        )

    waiting, done = list(range(len(program))), set()
    while waiting:
        rest = []
        for n in waiting:
            if n in done:
                continue
            members = group_of.get(n, (n,))
            if all(is_ready(m) for m in members):
                for m in members:
                    order.append(program[m])
                    done.add(m)
                    out = program[m].out
                    if isinstance(out, str):
                        emitted.add(out)
            else:
                rest.append(n)
        if len(rest) == len(waiting):  # two groups wait for each other: no such order
            return program
        waiting = rest
    return order


def step_body(
    program: list[Instruction],
    inputs: Sequence[str],
    outputs: Sequence[str],
    pack: bool = True,
    exact: bool = False,
) -> str:
    """C statements of the step: ``inputs``/``outputs`` name its argument arrays in order;
    ``pack`` packs independent atan2, sin and cos calls (`_packed_groups`); ``exact``
    divides by every variable through its reciprocal, used once or more: each statement's
    rounding then depends on the statement alone, so two graphs holding one expression (a
    run's step and the export's functions) compute it to the same bits; its packed calls
    are the project's own maths (``OWN_SIN_X3`` ..., exp's too: `OWN_MATHS` lane by lane,
    the same bits as a call each)."""
    denominators = collections.Counter(i.args[1] for i in program if i.op == ca.OP_DIV)
    constants = {i.out: i.value for i in program if i.op == ca.OP_CONST}
    # A constant that only ever divides becomes a factor (its reciprocal): not a variable.
    read = {
        arg
        for i in program
        if i.op not in (ca.OP_INPUT, ca.OP_CONST)
        for k, arg in enumerate(i.args)
        if not (i.op == ca.OP_DIV and k == 1 and arg in constants)
    }
    # an exact step packs its own maths (`OWN_MATHS`, exp among them): ``OWN_SIN_X3`` ...
    calls, prefix = ((*_PACKED, ca.OP_EXP), "OWN_") if exact else (_PACKED, "")
    if exact and pack:
        program = _gathered(program, calls)
    groups, replaced = _packed_groups(program, calls) if pack else ({}, set())
    lines: list[str] = []
    reciprocals: set[str] = set()
    for n, instruction in enumerate(program):
        for group in groups.get(n, []):
            group_calls = [program[k] for k in group]
            results = [str(c.out) for c in group_calls]
            lines.append(f"T {', '.join(results)};")
            arguments = ", ".join(a for c in group_calls for a in c.args)
            pointers = ", ".join(f"&{r}" for r in results)
            macro = f"{prefix}{_MACROS[group_calls[0].op]}_X{len(group_calls)}"
            lines.append(f"{macro}({pointers}, {arguments});")
        if n in replaced or (instruction.op == ca.OP_CONST and instruction.out not in read):
            continue
        lines.append(
            _statement(instruction, inputs, outputs, denominators, constants, reciprocals, exact)
        )
    return "\n".join(f"  {line}" for line in lines)


def _statement(
    i: Instruction,
    inputs: Sequence[str],
    outputs: Sequence[str],
    denominators: collections.Counter,
    constants: dict,
    reciprocals: set[str],
    exact: bool,
) -> str:
    a, out = i.args, i.out
    if i.op == ca.OP_INPUT:
        return f"const T {out} = LOAD({inputs[a[0]]}, {a[1]});"
    if i.op == ca.OP_OUTPUT:
        return f"STORE({outputs[out[0]]}, {out[1]}, {a[0]});"  # type: ignore[index]
    if i.op == ca.OP_CONST:
        return f"const T {out} = SPLAT({i.value!r});"
    if i.op == ca.OP_DIV and a[1] in constants:
        return f"const T {out} = {a[0]} * {1.0 / constants[a[1]]!r};"
    if i.op == ca.OP_DIV and (exact or denominators[a[1]] > 1):
        first = a[1] not in reciprocals
        reciprocals.add(a[1])
        share = f"const T r_{a[1]} = 1.0 / {a[1]}; " if first else ""
        return f"{share}const T {out} = {a[0]} * r_{a[1]};"
    if i.op in _ARITHMETIC:
        return f"const T {out} = {a[0]} {_ARITHMETIC[i.op]} {a[1]};"
    if i.op == ca.OP_SQ:
        return f"const T {out} = {a[0]} * {a[0]};"
    if i.op == ca.OP_TWICE:
        return f"const T {out} = {a[0]} + {a[0]};"
    if i.op == ca.OP_NEG:
        return f"const T {out} = -{a[0]};"
    if i.op == ca.OP_ASSIGN:
        return f"const T {out} = {a[0]};"
    return f"const T {out} = {_MACROS[i.op]}({', '.join(a)});"
