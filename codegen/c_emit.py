"""C loop kernels emitted from a Function's SX instruction list: the rollout and the SoA batch.

CasADi's code generator gives the single call (``codegen.c`` wraps it). The two loop kernels
here need the step's body *inside* a loop, so they print the Function's own instruction list (the
``casadi.OP_*`` sequence that the SX virtual machine executes, in the same order, with the same
operations as CasADi prints them):

* the **rollout** (``<prefix>_rollout``): N steps of a step Function ``(x, u, p...) -> x_next``
  with the loop in C, the state in registers and the parameters loaded once, so the compiler
  hoists every parameter-only expression out of the loop (exact: the same operations, done once);
* the **batch** (``<prefix>_batch``): many cars (or parameter sets) at once, structure of arrays
  (entry ``j`` of car ``k`` at ``a[j * n + k]``), four cars per SIMD lane group with GCC/Clang
  vector extensions, OpenMP threads across lane groups for large batches.

Two math modes: ``"exact"`` calls libm (the batch lane by lane; bit-identical to CasADi's single
call and to the SX VM); ``"vector"`` calls glibc's vector math library (libmvec, x86-64 AVX2
variants, a few ulp per call) in the batch and in the rollout (same-depth calls bundled four at a
time), so that in either mode a car gives the same bits alone as in a batch. An opcode this module does not know raises
``NotImplementedError``.
"""
from __future__ import annotations

import re

import casadi as ca

__all__ = ["MATH_MODES", "LANES", "check_sx_function", "check_step_function", "rollout_signature",
           "batch_signature", "kernels"]

MATH_MODES = ("exact", "vector")
LANES = 4
"""Cars per SIMD lane group in the batch kernel (4 doubles = one AVX2 register)."""

_UNARY_CALL = {
    ca.OP_SQRT: "sqrt", ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan",
    ca.OP_ASIN: "asin", ca.OP_ACOS: "acos", ca.OP_ATAN: "atan", ca.OP_EXP: "exp",
    ca.OP_LOG: "log", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil",
    ca.OP_SINH: "sinh", ca.OP_COSH: "cosh", ca.OP_TANH: "tanh", ca.OP_ASINH: "asinh",
    ca.OP_ACOSH: "acosh", ca.OP_ATANH: "atanh", ca.OP_ERF: "erf", ca.OP_LOG1P: "log1p",
    ca.OP_EXPM1: "expm1",
}
_BINARY_CALL = {ca.OP_ATAN2: "atan2", ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_FMOD: "fmod",
                ca.OP_HYPOT: "hypot", ca.OP_COPYSIGN: "copysign"}
_RESERVED = {"n", "n_steps", "int", "long", "double", "return", "if", "for", "const", "char"}
_ARITH = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_COMPARE = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
_LOGIC = {ca.OP_AND: ("&&", "&"), ca.OP_OR: ("||", "|")}

# glibc's libmvec (>= 2.35) AVX2 variants ("d" ISA, 4 lanes); sqrt is exact per lane anyway.
_LIBMVEC = {"sin", "cos", "tan", "atan", "asin", "acos", "exp", "log", "sinh", "cosh", "tanh",
            "asinh", "acosh", "atanh", "erf", "log1p", "expm1", "atan2", "pow", "hypot"}

_SCALAR_HELPERS = """\
/* fmax/fmin with glibc's semantics (a NaN argument loses; a tie, e.g. +0/-0, returns x) */
static inline double mphub_fmax(double x, double y) { return ((x >= y) | (y != y)) ? x : y; }
static inline double mphub_fmin(double x, double y) { return ((x <= y) | (y != y)) ? x : y; }
static inline double mphub_sign(double x) { return x < 0 ? -1. : x > 0 ? 1. : x; }
"""

_VECTOR_HELPERS = """\
/* four cars in one register (GCC/Clang vector extensions); selects work on the bit patterns.
   These helpers are static, so their argument-passing ABI never crosses the library boundary:
   GCC's note about it (-Wpsabi, on targets without AVX) does not apply. */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi"
#endif
typedef double mphub_v4d __attribute__((vector_size(32)));
typedef long long mphub_v4l __attribute__((vector_size(32)));
static inline mphub_v4d mphub_v_load(const double *a) { mphub_v4d v; memcpy(&v, a, sizeof v); return v; }
static inline void mphub_v_store(double *a, mphub_v4d v) { memcpy(a, &v, sizeof v); }
static inline mphub_v4d mphub_v_splat(double c) { mphub_v4d v = {c, c, c, c}; return v; }
static inline mphub_v4d mphub_v_select(mphub_v4l m, mphub_v4d a, mphub_v4d b) {
  return (mphub_v4d)((m & (mphub_v4l)a) | (~m & (mphub_v4l)b));
}
static inline mphub_v4d mphub_v_bool(mphub_v4l m) { return (mphub_v4d)(m & (mphub_v4l)mphub_v_splat(1.)); }
static inline mphub_v4d mphub_v_fmax(mphub_v4d x, mphub_v4d y) { return mphub_v_select((x >= y) | (y != y), x, y); }
static inline mphub_v4d mphub_v_fmin(mphub_v4d x, mphub_v4d y) { return mphub_v_select((x <= y) | (y != y), x, y); }
static inline mphub_v4d mphub_v_sign(mphub_v4d x) {
  return mphub_v_select(x < 0, mphub_v_splat(-1.), mphub_v_select(x > 0, mphub_v_splat(1.), x));
}
static inline mphub_v4d mphub_v_fabs(mphub_v4d x) {
  mphub_v4l mask = {0x7fffffffffffffffLL, 0x7fffffffffffffffLL, 0x7fffffffffffffffLL, 0x7fffffffffffffffLL};
  return (mphub_v4d)((mphub_v4l)x & mask);
}
"""


def check_sx_function(fn: ca.Function) -> None:
    """Raise ``ValueError`` unless ``fn`` is an SX Function with dense inputs and outputs."""
    if not fn.is_a("SXFunction"):
        raise ValueError(f"the C loop kernels need an SX Function; {fn.name()!r} is a {fn.class_name()} "
                         "(expand it first: fn.expand())")
    for kind, n, sparsity in (("input", fn.n_in(), fn.sparsity_in), ("output", fn.n_out(), fn.sparsity_out)):
        for i in range(n):
            if not sparsity(i).is_dense():
                raise ValueError(f"{fn.name()!r} {kind} {i} ({sparsity(i).dim()}) is sparse; the C loop "
                                 "kernels need dense inputs and outputs")
    if fn.has_free():
        raise ValueError(f"{fn.name()!r} has free variables")
    names = fn.name_in() + fn.name_out()
    for name in names:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*", name) or re.fullmatch(r"w\d+", name) \
                or name in _RESERVED:
            raise ValueError(f"{fn.name()!r}: input/output name {name!r} cannot be a C argument name here")
    if len(set(names)) != len(names):
        raise ValueError(f"{fn.name()!r}: input and output names must be distinct, got {names}")


def check_step_function(fn: ca.Function) -> None:
    """Raise ``ValueError`` unless ``fn`` is a step ``(x, u, p...) -> x_next`` that can be rolled out:
    one output of the size of input 0, at least two inputs."""
    check_sx_function(fn)
    if fn.n_in() < 2 or fn.n_out() != 1 or fn.nnz_out(0) != fn.nnz_in(0):
        raise ValueError(f"{fn.name()!r} is not a step (x, u, p...) -> x_next: a rollout needs at least two "
                         "inputs and one output of the size of the first input")


def _constant(value: float) -> str:
    if value != value:
        return "NAN"
    if value in (float("inf"), float("-inf")):
        return "INFINITY" if value > 0 else "(-INFINITY)"
    text = repr(float(value))
    return text if ("." in text or "e" in text) else text + "."


def _opname(op: int) -> str:
    names = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    return names.get(op, str(op))


# How each target prints an instruction: "scalar" (one car, as CasADi's code generator does) and
# "vector" (four cars in an mphub_v4d). {0}, {1} are the operands; {c} a constant's literal; {f}
# a libm function's name and {args} its operands.
_TEMPLATES = {
    "scalar": {
        "const": "{c}", "arith": "({0}{op}{1})", "compare": "({0}{op}{1})", "logic": "({0}{op}{1})",
        "call": "{f}({args})", "fmax_c": "({1}>{0}?{1}:{0})", "fmin_c": "({1}<{0}?{1}:{0})",
        ca.OP_NEG: "(-{0})", ca.OP_SQ: "({0}*{0})", ca.OP_TWICE: "(2.*{0})", ca.OP_INV: "(1./{0})",
        ca.OP_NOT: "(!{0})", ca.OP_FABS: "fabs({0})", ca.OP_SIGN: "mphub_sign({0})",
        ca.OP_IF_ELSE_ZERO: "({0}?{1}:0)", ca.OP_FMAX: "mphub_fmax({0},{1})",
        ca.OP_FMIN: "mphub_fmin({0},{1})",
    },
    "vector": {
        "const": "mphub_v_splat({c})", "arith": "({0}{op}{1})", "compare": "mphub_v_bool({0}{op}{1})",
        "logic": "mphub_v_bool(({0}!=0){op}({1}!=0))", "call": "mphub_v_{f}({args})",
        "fmax_c": "mphub_v_select({1}>{0},{1},{0})", "fmin_c": "mphub_v_select({1}<{0},{1},{0})",
        ca.OP_NEG: "(-{0})", ca.OP_SQ: "({0}*{0})", ca.OP_TWICE: "(mphub_v_splat(2.)*{0})",
        ca.OP_INV: "(mphub_v_splat(1.)/{0})", ca.OP_NOT: "mphub_v_bool({0}==0)",
        ca.OP_FABS: "mphub_v_fabs({0})", ca.OP_SIGN: "mphub_v_sign({0})",
        ca.OP_IF_ELSE_ZERO: "mphub_v_select({0}!=0,{1},mphub_v_splat(0.))",
        ca.OP_FMAX: "mphub_v_fmax({0},{1})", ca.OP_FMIN: "mphub_v_fmin({0},{1})",
    },
}


def _libm_name(op: int) -> str | None:
    """The libm function of a call opcode (``atan``, ``atan2``, ...), else None."""
    return _UNARY_CALL.get(op) or _BINARY_CALL.get(op)


def _expression(target: str, fn: ca.Function, k: int, op: int, a: list[str], const_first: bool = False,
                math: str = "exact", calls: set | None = None) -> str:
    """Instruction k as C for ``target`` (``"scalar"`` or ``"vector"``, see ``_TEMPLATES``).

    ``const_first``: the first operand is a constant that is not NaN. Then ``fmax(c, e)`` is
    exactly ``e > c ? e : c`` (a NaN ``e`` or a tie gives ``c``, as glibc's fmax does), which
    compilers emit as one ``maxsd``; likewise ``fmin``. Vector libm calls go to libmvec in the
    ``"vector"`` math mode, else lane by lane; ``calls`` collects the helpers they need.
    """
    t = _TEMPLATES[target]
    if const_first and op in (ca.OP_FMAX, ca.OP_FMIN):
        return t["fmax_c" if op == ca.OP_FMAX else "fmin_c"].format(*a)
    if op == ca.OP_CONST:
        return t["const"].format(c=_constant(fn.instruction_constant(k)))
    if op == ca.OP_ASSIGN:
        return a[0]
    for kind, table in (("arith", _ARITH), ("compare", _COMPARE)):
        if op in table:
            return t[kind].format(*a, op=table[op])
    if op in _LOGIC:
        return t["logic"].format(*a, op=_LOGIC[op][0 if target == "scalar" else 1])
    name = _libm_name(op)
    if name is not None:
        if target == "vector":
            if math == "vector" and name in _LIBMVEC:
                calls.add(("mvec", name, len(a)))
                return f"_ZGVdN4{'v' * len(a)}_{name}({', '.join(a)})"
            calls.add(("lane", name, len(a)))
        return t["call"].format(f=name, args=",".join(a) if target == "scalar" else ", ".join(a))
    if op in t:
        return t[op].format(*a)
    raise NotImplementedError(f"{fn.name()!r}: instruction {k} has opcode {_opname(op)}, which the C "
                              "kernel emitter does not handle")


def _call_helpers(calls: set) -> str:
    lines = []
    for kind, name, arity in sorted(calls):
        params = ", ".join(f"mphub_v4d a{i}" for i in range(arity))
        if kind == "mvec":
            lines.append(f"extern mphub_v4d _ZGVdN4{'v' * arity}_{name}({params});")
        else:
            lanes = " ".join(f"r[{l}] = {name}({', '.join(f'a{i}[{l}]' for i in range(arity))});"
                             for l in range(LANES))
            lines.append(f"static inline mphub_v4d mphub_v_{name}({params}) {{ mphub_v4d r; {lanes} return r; }}")
    return "\n".join(lines) + "\n"



def _lane_groups(ks: list[int], ops: list[int], level: list[int], grouped) -> dict[int, tuple[int, int, list[int]]]:
    """Instructions ``k`` that ``grouped(op)`` names a libmvec function for, bundled four at a time
    per (``level[k]``, function): ``k -> (group id, lane, members)``. With the dependency depth as
    level, bundled instructions never depend on each other, so each bundle's operands exist before
    its first member; distinct levels give one call per instruction."""
    buckets: dict[tuple[int, str], list[int]] = {}
    for k in ks:
        name = grouped(ops[k])
        if name is not None:
            buckets.setdefault((level[k], name), []).append(k)
    groups = {}
    gid = 0
    for members in buckets.values():
        for start in range(0, len(members), LANES):
            chunk = members[start:start + LANES]
            for lane, k in enumerate(chunk):
                groups[k] = (gid, lane, chunk)
            gid += 1
    return groups


def _body(fn, expression, read, write, indent: str, ctype: str, order: str = "level",
          grouped=None, calls: set | None = None) -> list[str]:
    """The instruction list as C statements, one single-assignment variable per instruction.

    ``order="casadi"`` keeps CasADi's sequence; ``"level"`` (default) emits the same statements in
    order of dependency depth (stable), so that independent chains, e.g. the four wheels' slip
    angles and tyre curves, stand side by side and the processor overlaps them. Only the order of
    independent statements changes: every operation and operand is the same, so are the results.
    Measured on the car step: rollout 2.25 -> 1.66 us/step, vector batch 626 -> 518 ns/car-step
    (best of 15, one core); ordering by height (critical path first) or putting the libm calls
    first or last within a level was slower.

    ``grouped(op)``: for the scalar rollout in the vector math mode, the libmvec function of an
    opcode (or None). Such calls go through four-lane calls, unused lanes repeating the first; in
    the ``"level"`` order the same-depth calls of one function, e.g. the four wheels' tyre curves,
    share one. ``calls`` collects the functions.
    """
    n = fn.n_instructions()
    slot_def: dict[int, int] = {}
    deps: list[list[int]] = []
    ops = []
    for k in range(n):
        op = fn.instruction_id(k)
        ops.append(op)
        if op in (ca.OP_INPUT, ca.OP_CONST):
            deps.append([])
        else:
            deps.append([slot_def[w] for w in fn.instruction_input(k)])
        if op != ca.OP_OUTPUT:
            slot_def[fn.instruction_output(k)[0]] = k
    if order == "casadi":
        sequence = list(range(n))
    elif order == "level":
        depth = [0] * n
        for k in range(n):
            if deps[k]:
                depth[k] = 1 + max(depth[d] for d in deps[k])
        sequence = sorted(range(n), key=lambda k: (depth[k], k))
    else:
        raise ValueError(f"order must be 'level' or 'casadi', got {order!r}")
    groups = {}
    if grouped is not None:
        groups = _lane_groups(sequence, ops, depth if order == "level" else list(range(n)), grouped)
    out = []
    for k in sequence:
        op = ops[k]
        if k in groups:
            gid, lane, members = groups[k]
            if lane == 0:
                name = grouped(op)
                arity = len(deps[k])
                calls.add(("mvec", name, arity))
                args = []
                for i in range(arity):
                    operands = [f"t{deps[m][i]}" for m in members]
                    operands += [operands[0]] * (LANES - len(members))
                    args.append(f"(mphub_v4d){{{', '.join(operands)}}}")
                out.append(f"{indent}const mphub_v4d g{gid} = _ZGVdN4{'v' * arity}_{name}({', '.join(args)});")
            out.append(f"{indent}const {ctype} t{k} = g{gid}[{lane}];")
        elif op == ca.OP_INPUT:
            i, j = fn.instruction_input(k)
            out.append(f"{indent}const {ctype} t{k} = {read(i, j)};")
        elif op == ca.OP_OUTPUT:
            i, j = fn.instruction_output(k)
            out.append(f"{indent}{write(i, j, 't%d' % deps[k][0])};")
        else:
            first = deps[k][0] if deps[k] else None
            const_first = first is not None and ops[first] == ca.OP_CONST \
                and fn.instruction_constant(first) == fn.instruction_constant(first)
            out.append(f"{indent}const {ctype} t{k} = {expression(k, op, [f't{d}' for d in deps[k]], const_first)};")
    return out


def rollout_signature(fn: ca.Function, prefix: str) -> str:
    """``int <prefix>_rollout(int n_steps, const double *x0, const double *u_steps, const double *p...,
    double *x_traj)``: ``u_steps`` holds input 1 for each step (``n_steps`` rows), ``x_traj`` the
    state after each step (``n_steps`` rows), the other inputs are held."""
    names = [fn.name_in(i) for i in range(fn.n_in())]
    ins = [f"const double *restrict {names[0]}0", f"const double *restrict {names[1]}_steps"]
    ins += [f"const double *restrict {n}" for n in names[2:]]
    return f"int {prefix}_rollout(int n_steps, {', '.join(ins)}, double *restrict {names[0]}_traj)"


def batch_signature(fn: ca.Function, prefix: str) -> str:
    """``int <prefix>_batch(int n, const double *in..., double *out...)``, every array SoA ``(size, n)``."""
    ins = [f"const double *restrict {fn.name_in(i)}" for i in range(fn.n_in())]
    outs = [f"double *restrict {fn.name_out(i)}" for i in range(fn.n_out())]
    return f"int {prefix}_batch(int n, {', '.join(ins + outs)})"


def _rollout(fn: ca.Function, prefix: str, order: str, math: str, calls: set) -> str:
    nx, nu = fn.nnz_in(0), fn.nnz_in(1)
    names = [fn.name_in(i) for i in range(fn.n_in())]
    X, U = f"{names[0]}_traj", f"{names[1]}_steps"

    def read(i, j):
        if i == 0:
            return f"xs_[{j}]"
        if i == 1:
            return f"{U}[s_ * {nu} + {j}]"
        return f"{names[i]}[{j}]"

    def write(i, j, w):
        return f"{X}[s_ * {nx} + {j}] = {w}"

    lines = [f"/* {fn.name()} rollout: {fn.n_instructions()} SX instructions per step */",
             rollout_signature(fn, prefix) + " {",
             f"  double xs_[{nx}];",
             f"  memcpy(xs_, {names[0]}0, sizeof xs_);",
             "  for (long s_ = 0; s_ < n_steps; ++s_) {"]
    def grouped(op):
        name = _libm_name(op)
        return name if math == "vector" and name in _LIBMVEC else None

    lines += _body(fn, lambda k, op, a, c: _expression("scalar", fn, k, op, a, c), read, write,
                   "    ", "double", order, grouped, calls)
    lines += [f"    memcpy(xs_, {X} + s_ * {nx}, sizeof xs_);", "  }", "  return 0;", "}", ""]
    return "\n".join(lines)


def _batch(fn: ca.Function, prefix: str, math: str, parallel_min: int, order: str) -> tuple[str, set]:
    calls: set = set()
    n_in, n_out = fn.n_in(), fn.n_out()
    ins = [fn.name_in(i) for i in range(n_in)]
    outs = [fn.name_out(i) for i in range(n_out)]
    lane_params = ", ".join([f"const double *restrict {n}, long ld_{n}" for n in ins]
                            + [f"double *restrict {n}, long ld_{n}" for n in outs])
    body = _body(fn, lambda k, op, a, c: _expression("vector", fn, k, op, a, c, math, calls),
                 lambda i, j: f"mphub_v_load({ins[i]} + {j} * ld_{ins[i]})",
                 lambda i, j, w: f"mphub_v_store({outs[i]} + {j} * ld_{outs[i]}, {w})", "  ", "mphub_v4d", order)
    lanes = [f"/* {fn.name()} on {LANES} cars at once, math mode {math!r}. The body is throughput-bound;",
             "   register-pressure-aware scheduling (GCC) spills less (~10 % here). Scheduling reorders",
             "   independent instructions only: the results are unchanged. */",
             "#if defined(__GNUC__) && !defined(__clang__)",
             "#pragma GCC push_options",
             '#pragma GCC optimize ("schedule-insns", "sched-pressure")',
             "#endif",
             f"static void {prefix}_lanes({lane_params}) {{"]
    lanes += body + ["}"]
    lanes += ["#if defined(__GNUC__) && !defined(__clang__)", "#pragma GCC pop_options", "#endif", ""]

    call_main = ", ".join([f"{n} + k_, n" for n in ins] + [f"{n} + k_, n" for n in outs])
    call_tail = ", ".join([f"t_{n}, {LANES}" for n in ins] + [f"t_{n}, {LANES}" for n in outs])
    tail = ["  if (n_main_ < n) {", "    long m_ = n - n_main_;"]
    tail += [f"    double t_{n}[{fn.nnz_in(i) * LANES}];" for i, n in enumerate(ins)]
    tail += [f"    double t_{n}[{fn.nnz_out(i) * LANES}];" for i, n in enumerate(outs)]
    tail += [f"    for (long j_ = 0; j_ < {fn.nnz_in(i)}; ++j_) for (long l_ = 0; l_ < {LANES}; ++l_)"
             f" t_{n}[j_ * {LANES} + l_] = {n}[j_ * n + n_main_ + (l_ < m_ ? l_ : m_ - 1)];" for i, n in enumerate(ins)]
    tail += [f"    {prefix}_lanes({call_tail});"]
    tail += [f"    for (long j_ = 0; j_ < {fn.nnz_out(i)}; ++j_) for (long l_ = 0; l_ < m_; ++l_)"
             f" {n}[j_ * n + n_main_ + l_] = t_{n}[j_ * {LANES} + l_];" for i, n in enumerate(outs)]
    tail += ["  }"]
    main = [batch_signature(fn, prefix) + " {",
            "  long n_main_ = (long)n / %d * %d;" % (LANES, LANES),
            "  if (n < 0) return 1;",
            "#ifdef _OPENMP",
            f"  #pragma omp parallel for schedule(dynamic, 8) if (n >= {int(parallel_min)}) "
            f"num_threads({prefix}_threads > 0 ? {prefix}_threads : omp_get_max_threads())",
            "#endif",
            f"  for (long k_ = 0; k_ < n_main_; k_ += {LANES}) {prefix}_lanes({call_main});"]
    main += tail + ["  return 0;", "}", ""]
    return "\n".join(lanes + main), calls


def kernels(fn: ca.Function, prefix: str, math: str = "exact", rollout: bool = True,
            parallel_min: int = 256, order: str = "level") -> str:
    """C text of the loop kernels of the SX Function ``fn``: helpers, ``<prefix>_rollout`` (if
    ``rollout`` and ``fn`` is a step), ``<prefix>_batch`` and ``<prefix>_set_threads``.

    Parameters
    ----------
    fn : SX Function with dense inputs and outputs.
    prefix : C symbol prefix, e.g. ``mphub_car_step``.
    math : ``"exact"`` (libm lane by lane) or ``"vector"`` (libmvec, x86-64 AVX2, glibc >= 2.35).
    rollout : also emit the rollout kernel (needs a step Function, see ``check_step_function``).
    parallel_min : batches of at least this many cars use all OpenMP threads.
    order : statement order, ``"level"`` (dependency depth, default) or ``"casadi"`` (see ``_body``).

    Returns
    -------
    str : C99 text needing ``<math.h>``, ``<string.h>``, ``_SCALAR_HELPERS`` before it and, with
    ``-fopenmp``, ``<omp.h>``.
    """
    if math not in MATH_MODES:
        raise ValueError(f"math must be one of {MATH_MODES}, got {math!r}")
    check_sx_function(fn)
    parts = [_VECTOR_HELPERS]
    if math == "vector":
        parts.append('#if !defined(__x86_64__) || !defined(__AVX2__)\n#error "math mode vector calls glibc\'s '
                     'libmvec AVX2 variants: it needs x86-64 with AVX2 (e.g. -march=native on an AVX2 CPU)"\n#endif\n')
    rollout_calls: set = set()
    if rollout:
        check_step_function(fn)
        rollout_text = _rollout(fn, prefix, order, math, rollout_calls)
    batch, calls = _batch(fn, prefix, math, parallel_min, order)
    threads = [f"static int {prefix}_threads = 0;",
               f"/* threads of the batch kernel (0: OpenMP's default); returns the previous setting */",
               f"int {prefix}_set_threads(int n_threads) {{ int old = {prefix}_threads; "
               f"{prefix}_threads = n_threads; return old; }}", ""]
    parts.append(_call_helpers(calls | rollout_calls))
    if rollout:
        parts.append(rollout_text)
    parts += ["\n".join(threads), batch]
    return "\n".join(parts)
