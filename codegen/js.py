"""JavaScript emitted from the SX instruction list of registry Functions.

Each CasADi SX ``Function`` is an algorithm: a list of instructions over a small work vector whose
slots are reused (about 80 slots for 1,650 instructions of the car step). ``emit_function`` walks
that list (``n_instructions``, ``instruction_id``, ``instruction_input``, ``instruction_output``,
``instruction_constant``) and writes one JavaScript function whose work slots are local ``let``
registers. Nothing is ported by hand: the browser runs exactly the registry's expression graph.

Semantics kept from CasADi's virtual machine (C doubles):

* constants are printed with ``repr`` so they round-trip exactly (``inf`` and ``nan`` included);
* ``fmax`` / ``fmin`` ignore a NaN argument like C's ``fmax`` (``Math.max`` would propagate it);
* comparisons and logic yield 0 or 1; ``if_else_zero(c, y)`` is ``c == 0 ? 0 : y``;
* ``atan2`` takes ``(y, x)``; ``sign`` is ``Math.sign``; an unknown opcode raises ``ValueError``.

A generated function takes dense column-major arrays (a 1 x 1 input may also be a number) and
returns an object of ``Float64Array`` outputs keyed by the Function's output names.
"""
from __future__ import annotations

import math
from typing import Sequence

import casadi as ca

__all__ = ["emit_function", "emit_module", "js_number", "UnknownOpcodeError"]


class UnknownOpcodeError(ValueError):
    """An SX instruction that this emitter does not translate."""


def js_number(value: float) -> str:
    """A JavaScript literal of a double that round-trips exactly (``repr``), ``Infinity``, ``NaN``."""
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return repr(value)


_UNARY = {
    ca.OP_ASSIGN: "{0}",
    ca.OP_NEG: "-{0}",
    ca.OP_EXP: "Math.exp({0})",
    ca.OP_LOG: "Math.log({0})",
    ca.OP_SQRT: "Math.sqrt({0})",
    ca.OP_SQ: "{0} * {0}",
    ca.OP_TWICE: "2 * {0}",
    ca.OP_INV: "1 / {0}",
    ca.OP_SIN: "Math.sin({0})",
    ca.OP_COS: "Math.cos({0})",
    ca.OP_TAN: "Math.tan({0})",
    ca.OP_ASIN: "Math.asin({0})",
    ca.OP_ACOS: "Math.acos({0})",
    ca.OP_ATAN: "Math.atan({0})",
    ca.OP_SINH: "Math.sinh({0})",
    ca.OP_COSH: "Math.cosh({0})",
    ca.OP_TANH: "Math.tanh({0})",
    ca.OP_ASINH: "Math.asinh({0})",
    ca.OP_ACOSH: "Math.acosh({0})",
    ca.OP_ATANH: "Math.atanh({0})",
    ca.OP_FLOOR: "Math.floor({0})",
    ca.OP_CEIL: "Math.ceil({0})",
    ca.OP_FABS: "Math.abs({0})",
    ca.OP_SIGN: "Math.sign({0})",
    ca.OP_NOT: "({0} === 0 ? 1 : 0)",
    ca.OP_LOG1P: "Math.log1p({0})",
    ca.OP_EXPM1: "Math.expm1({0})",
}

_BINARY = {
    ca.OP_ADD: "{0} + {1}",
    ca.OP_SUB: "{0} - {1}",
    ca.OP_MUL: "{0} * {1}",
    ca.OP_DIV: "{0} / {1}",
    ca.OP_POW: "Math.pow({0}, {1})",
    ca.OP_CONSTPOW: "Math.pow({0}, {1})",
    ca.OP_FMOD: "{0} % {1}",
    ca.OP_ATAN2: "Math.atan2({0}, {1})",
    ca.OP_FMIN: "_fmin({0}, {1})",
    ca.OP_FMAX: "_fmax({0}, {1})",
    ca.OP_HYPOT: "Math.hypot({0}, {1})",
    ca.OP_COPYSIGN: "_copysign({0}, {1})",
    ca.OP_LT: "({0} < {1} ? 1 : 0)",
    ca.OP_LE: "({0} <= {1} ? 1 : 0)",
    ca.OP_EQ: "({0} === {1} ? 1 : 0)",
    ca.OP_NE: "({0} !== {1} ? 1 : 0)",
    ca.OP_AND: "({0} !== 0 && {1} !== 0 ? 1 : 0)",
    ca.OP_OR: "({0} !== 0 || {1} !== 0 ? 1 : 0)",
    ca.OP_IF_ELSE_ZERO: "({0} === 0 ? 0 : {1})",
}

_HELPERS = """\
function _fmax(a, b) { return a !== a ? b : (b !== b ? a : (a > b ? a : b)); }
function _fmin(a, b) { return a !== a ? b : (b !== b ? a : (a < b ? a : b)); }
function _copysign(a, b) { const m = Math.abs(a); return (b < 0 || Object.is(b, -0)) ? -m : m; }
"""
"""C semantics of fmax/fmin (a NaN argument is ignored) and copysign."""

_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def _check_sx(f: ca.Function) -> None:
    if not isinstance(f, ca.Function):
        raise TypeError(f"emit_function needs a casadi.Function, got {type(f).__name__}")
    if not f.is_a("SXFunction"):
        raise ValueError(f"{f.name()}: only SX Functions have an instruction list; "
                         f"build it with SX symbols or call .expand() first")


def _js_identifier(name: str) -> str:
    ident = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    if not ident or ident[0].isdigit():
        ident = "_" + ident
    return ident


def _input_reads(f: ca.Function) -> list[str]:
    """One line per input: a 1 x 1 input may be passed as a number."""
    lines = []
    for i in range(f.n_in()):
        name = "a" + str(i)
        if f.sparsity_in(i).numel() == 1:
            lines.append(f"  const {name} = (typeof in{i} === 'number') ? [in{i}] : in{i};")
        else:
            lines.append(f"  const {name} = in{i};")
    return lines


def _body_lines(f: ca.Function) -> list[str]:
    """Translate every instruction; raises ``UnknownOpcodeError`` on an opcode not handled."""
    in_index = [f.sparsity_in(i).find() for i in range(f.n_in())]
    out_index = [f.sparsity_out(i).find() for i in range(f.n_out())]
    lines = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins = f.instruction_input(k)
        outs = f.instruction_output(k)
        if op == ca.OP_INPUT:
            lines.append(f"  w{outs[0]} = a{ins[0]}[{in_index[ins[0]][ins[1]]}];")
        elif op == ca.OP_OUTPUT:
            lines.append(f"  o{outs[0]}[{out_index[outs[0]][outs[1]]}] = w{ins[0]};")
        elif op == ca.OP_CONST:
            lines.append(f"  w{outs[0]} = {js_number(f.instruction_constant(k))};")
        elif op in _UNARY:
            lines.append(f"  w{outs[0]} = " + _UNARY[op].format(f"w{ins[0]}") + ";")
        elif op in _BINARY:
            lines.append(f"  w{outs[0]} = " + _BINARY[op].format(f"w{ins[0]}", f"w{ins[1]}") + ";")
        else:
            raise UnknownOpcodeError(
                f"{f.name()}: instruction {k} has opcode {_OP_NAMES.get(op, op)} ({op}), which the "
                f"JavaScript emitter does not translate")
    return lines


def emit_function(f: ca.Function, name: str | None = None) -> str:
    """The JavaScript source of one function evaluating the SX Function ``f``.

    Parameters
    ----------
    f : an SX ``casadi.Function`` (e.g. ``mphub_sym.registry.car_step()``).
    name : JavaScript name; defaults to ``f.name()``.

    Returns
    -------
    str
        ``function <name>(in0, in1, ...) {...}`` returning ``{<output name>: Float64Array}``;
        outputs are dense and column-major.
    """
    _check_sx(f)
    name = _js_identifier(name or f.name())
    body = _body_lines(f)
    args = ", ".join(f"in{i}" for i in range(f.n_in()))
    n_work = max(f.sz_w(), 1)
    lines = [f"// {f.name()}: {f.n_instructions()} SX instructions, {f.sz_w()} work registers",
             f"function {name}({args}) {{"]
    for i in range(f.n_in()):
        numel = f.sparsity_in(i).numel()
        lines.append(f"  if (in{i} === undefined || (typeof in{i} !== 'number' && in{i}.length !== {numel})) "
                     f"throw new RangeError('{name}: input {f.name_in(i)} needs {numel} values');")
    lines += _input_reads(f)
    lines.append("  let " + ", ".join(f"w{j} = 0" for j in range(n_work)) + ";")
    for i in range(f.n_out()):
        lines.append(f"  const o{i} = new Float64Array({f.sparsity_out(i).numel()});")
    lines += body
    outs = ", ".join(f"{_js_identifier(f.name_out(i))}: o{i}" for i in range(f.n_out()))
    lines.append(f"  return {{{outs}}};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _signature(f: ca.Function, name: str) -> str:
    """Input and output names and shapes of ``f`` as a JavaScript object literal."""
    def port(n, sp):
        return f"{{name: '{n}', rows: {sp.size1()}, cols: {sp.size2()}}}"
    ins = ", ".join(port(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in()))
    outs = ", ".join(port(f.name_out(i), f.sparsity_out(i)) for i in range(f.n_out()))
    return f"  {name}: {{inputs: [{ins}], outputs: [{outs}], instructions: {f.n_instructions()}}}"


def emit_module(functions: Sequence[ca.Function] | dict, style: str = "esm",
                global_name: str = "mphubPhysics", header: str = "") -> str:
    """A JavaScript file with the given Functions.

    Parameters
    ----------
    functions : Functions (named by ``f.name()``) or a dict ``js_name -> Function``.
    style : ``"esm"`` (an ES module with ``export``s, for node) or ``"classic"`` (a classic script
        that defines ``globalThis[global_name]``, which pages opened from ``file://`` can load).
    global_name : the global of the classic variant.
    header : comment lines placed at the top.

    Both variants share the same generated body; ``signatures`` describes each function's ports.
    """
    if style not in ("esm", "classic"):
        raise ValueError(f"style must be 'esm' or 'classic', got {style!r}")
    items = list(functions.items()) if isinstance(functions, dict) else [(f.name(), f) for f in functions]
    names = [_js_identifier(n) for n, _ in items]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate JavaScript function names: {names}")
    body = _HELPERS + "\n" + "\n".join(emit_function(f, n) for n, (_, f) in zip(names, items))
    body += "const signatures = {\n" + ",\n".join(_signature(f, n) for n, (_, f) in zip(names, items)) + "\n};\n"
    exported = ", ".join(names + ["signatures"])
    top = "".join(f"// {line}\n" for line in header.splitlines())
    top += "// Generated by mphub codegen.js from the CasADi SX instruction lists. Do not edit.\n"
    if style == "esm":
        return top + body + f"export {{{exported}}};\n"
    indented = "".join("  " + line + "\n" if line else "\n" for line in body.splitlines())
    return (top + "(function () {\n  'use strict';\n" + indented
            + f"  globalThis.{_js_identifier(global_name)} = {{{exported}}};\n}})();\n")
