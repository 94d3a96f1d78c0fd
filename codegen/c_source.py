"""C source, header, example program and build line for one registry Function.

The single call is CasADi's own generated C (``casadi.CodeGenerator``) behind a plain signature;
the rollout and batch loops come from ``codegen.c_emit`` (the same Function's instruction list).
Nothing here is physics: every number comes from the Function.
"""
from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from mphub_sym.car import INPUT_NAMES, INPUT_UNITS, OCP_INPUT_NAMES, OCP_INPUT_UNITS, STATE_NAMES, STATE_UNITS
from mphub_sym.params import BridgeParams, CarParams, range_text

from mphub_sym.c_build import BuildOptions
from .c_emit import _SCALAR_HELPERS, MATH_MODES, check_step_function, kernels

__all__ = ["CSource", "VectorField", "generate_source", "c_identifier", "vector_fields", "index_macro"]


def c_identifier(name: str) -> str:
    """``name`` made into a C identifier (``-`` and other characters become ``_``)."""
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return out if out and not out[0].isdigit() else "_" + out


MAX_PREFIX_LENGTH = 48
"""Longest C symbol prefix: its symbols (``<prefix>_rollout``, ``<prefix>_casadi_...``) stay within
the 63 significant characters C guarantees for an identifier."""


def check_prefix(prefix) -> str:
    """``prefix`` if it can prefix the generated C symbols and file names: a str of at most
    :data:`MAX_PREFIX_LENGTH` characters that starts with a letter and holds only letters, digits
    and single underscores (a C identifier that CasADi's code generator accepts in
    ``<prefix>_casadi``); else ``ValueError`` (``TypeError`` for what is not a str)."""
    if not isinstance(prefix, str):
        raise TypeError(f"the C prefix must be a str, got {type(prefix).__name__} {prefix!r:.60}")
    if not (re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", prefix) and len(prefix) <= MAX_PREFIX_LENGTH
            and ca.Function.check_name(f"{prefix}_casadi")):
        raise ValueError(f"the C prefix must be an identifier of at most {MAX_PREFIX_LENGTH} characters: a letter, "
                         f"then letters, digits and single underscores, not ending in one; got {prefix!r:.80}")
    return prefix


@dataclass(frozen=True)
class VectorField:
    """One named entry of a Function's input vector: its position, name, SI unit and meaning
    (``doc``; for a parameter, its admissible range in ``range``, e.g. ``(0, inf)``)."""

    index: int
    name: str
    unit: str
    doc: str
    range: str = ""


_STATE_DOCS = ("global x position of the centre of gravity", "global y position of the centre of gravity",
               "heading (yaw angle), positive to the left", "forward velocity in the body frame",
               "lateral velocity in the body frame, positive to the left", "yaw rate, positive to the left")
_INPUT_DOCS = ("steer angle of the front wheels, positive to the left",
               "throttle: share of each rear tyre's friction-ellipse headroom, negative brakes (clipped to [-1, 1])",
               "handbrake: 1 locks the rear wheels (clipped to [0, 1])")
_OCP_INPUT_DOCS = ("steer angle of the front wheels, positive to the left", "total drive force",
                   "total brake force (positive brakes)")


def _param_fields(cls) -> tuple[VectorField, ...]:
    docs = cls.field_docs()
    return tuple(VectorField(i, n, docs[n]["unit"], docs[n]["doc"], range_text(docs[n]))
                 for i, n in enumerate(cls.names()))


def _named(names, units, docs) -> tuple[VectorField, ...]:
    return tuple(VectorField(i, n, u, d) for i, (n, u, d) in enumerate(zip(names, units, docs)))


def vector_fields(fn: ca.Function, i: int) -> tuple[VectorField, ...] | None:
    """The named entries of input ``i`` of a registry Function, or None for an input without names.

    Car parameters ``p`` are the fields of ``CarParams`` in vector order, bridge parameters ``pb``
    those of ``BridgeParams``; a car state ``x`` (or ``x0``) is ``X, Y, psi, vx, vy, r``; a car input
    ``u`` is ``delta, thr, hb`` (``delta, F_drive, F_brake`` for the lap-time Functions ``car_ocp_*``).
    This is the one definition of those positions: the generated header's index macros, the example
    program and the FMU's value references are all made from it.
    """
    name, n = fn.name_in(i), fn.nnz_in(i)
    if not fn.sparsity_in(i).is_column():
        return None
    if name == "p" and n == CarParams.size():
        return _param_fields(CarParams)
    if name == "pb" and n == BridgeParams.size():
        return _param_fields(BridgeParams)
    if name in ("x", "x0") and n == len(STATE_NAMES):
        return _named(STATE_NAMES, STATE_UNITS, _STATE_DOCS)
    if name == "u" and n == len(INPUT_NAMES):
        if fn.name().startswith("car_ocp"):
            return _named(OCP_INPUT_NAMES, OCP_INPUT_UNITS, _OCP_INPUT_DOCS)
        return _named(INPUT_NAMES, INPUT_UNITS, _INPUT_DOCS)
    return None


def index_macro(prefix: str, input_name: str, field: str) -> str:
    """The header's macro for one named entry, e.g. ``MPHUB_CAR_STEP_P_m`` (the position of ``m`` in
    ``p``)."""
    return f"{prefix.upper()}_{input_name.upper()}_{field}"


def _is_step(fn: ca.Function) -> bool:
    try:
        check_step_function(fn)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class CSource:
    """Generated C for one Function.

    Attributes
    ----------
    function : the CasADi Function's name. prefix : C symbol prefix (``mphub_<function>``).
    math : batch math mode. source, header, example : file contents.
    has_rollout, has_batch : which loop kernels the source has.
    """

    function: str
    prefix: str
    math: str
    source: str
    header: str
    example: str
    has_rollout: bool
    has_batch: bool

    def libs(self) -> tuple[str, ...]:
        """Libraries to link: libm, and glibc's libmvec in the vector math mode."""
        return ("-lmvec", "-lm") if self.math == "vector" else ("-lm",)

    def build_options(self, **changes) -> BuildOptions:
        """``BuildOptions`` for this source's shared library (``changes`` override fields)."""
        return BuildOptions(libs=self.libs(), **changes)

    def build_line(self, compiler: str = "cc") -> str:
        """One shell line, run in the folder of the written files, that builds the example program
        (every word shell-quoted; ``compiler`` may be a command with arguments, e.g. ``"ccache gcc"``)."""
        flags = [f for f in BuildOptions().flags() if f not in ("-fPIC", "-shared")]
        return shlex.join([*shlex.split(compiler), *flags, f"{self.prefix}.c", f"{self.prefix}_example.c",
                           "-o", f"{self.prefix}_example", *self.libs()])

    def build_script(self) -> str:
        """``<prefix>_build.sh``: the build line, run in the script's own folder (so that
        ``sh path/to/<prefix>_build.sh`` works from anywhere, spaces in the path included)."""
        return (f"#!/bin/sh\n# Build {self.prefix}_example beside this script (generated by mphub-sym).\n"
                f'cd "$(dirname "$0")" && {self.build_line()}\n')

    def write(self, out_dir) -> dict[str, Path]:
        """Write ``<prefix>.c``, ``<prefix>.h``, ``<prefix>_example.c`` and ``<prefix>_build.sh`` (the
        build script) into ``out_dir`` (created); returns the paths by kind."""
        from mphub_sym.atomic import atomic_write_text
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = {"source": (f"{self.prefix}.c", self.source), "header": (f"{self.prefix}.h", self.header),
                 "example": (f"{self.prefix}_example.c", self.example),
                 "build": (f"{self.prefix}_build.sh", self.build_script())}
        paths = {}
        for kind, (name, text) in files.items():
            paths[kind] = atomic_write_text(out / name, text)
        return paths


def _call_signature(fn: ca.Function, prefix: str) -> str:
    ins = [f"const double *{fn.name_in(i)}" for i in range(fn.n_in())]
    outs = [f"double *{fn.name_out(i)}" for i in range(fn.n_out())]
    return f"int {prefix}_call({', '.join(ins + outs)})"


def _casadi_part(fn: ca.Function, prefix: str) -> str:
    cg = ca.CodeGenerator(f"{prefix}_casadi", {"with_header": False})
    cg.add(fn)
    text = cg.dump()
    return ("/* ---- CasADi's generated C for the single call. Its calling convention passes work\n"
            "   arrays (iw, w, mem) that an SX Function does not use, hence the one warning\n"
            "   silenced for this part only. Its fmax/fmin go to the helpers below, which have the SX\n"
            "   VM's semantics on ties (fmax(-0., +0.) is -0.): compilers expand the builtins inline\n"
            "   with other tie rules. ---- */\n"
            f"{_SCALAR_HELPERS}"
            "#define fmax(x, y) mphub_fmax(x, y)\n#define fmin(x, y) mphub_fmin(x, y)\n"
            "#pragma GCC diagnostic push\n#pragma GCC diagnostic ignored \"-Wunused-parameter\"\n"
            f"{text}\n#pragma GCC diagnostic pop\n#undef fmax\n#undef fmin\n")


def _call_wrapper(fn: ca.Function, prefix: str) -> str:
    sizes = {k: max(1, getattr(fn, f"sz_{k}")()) for k in ("arg", "res", "iw", "w")}
    lines = [f"/* {fn.name()} once: inputs then outputs, dense column-major; returns 0 on success */",
             _call_signature(fn, prefix) + " {",
             f"  const casadi_real *arg_[{sizes['arg']}];", f"  casadi_real *res_[{sizes['res']}];",
             f"  casadi_int iw_[{sizes['iw']}];", f"  casadi_real w_[{sizes['w']}];"]
    lines += [f"  arg_[{i}] = {fn.name_in(i)};" for i in range(fn.n_in())]
    lines += [f"  res_[{i}] = {fn.name_out(i)};" for i in range(fn.n_out())]
    lines += [f"  return {fn.name()}(arg_, res_, iw_, w_, 0);", "}", ""]
    return "\n".join(lines)


def _describe(fn: ca.Function) -> str:
    ins = ", ".join(f"{fn.name_in(i)}[{fn.nnz_in(i)}]" for i in range(fn.n_in()))
    outs = ", ".join(f"{fn.name_out(i)}[{fn.nnz_out(i)}]" for i in range(fn.n_out()))
    return f"{fn.name()}({ins}) -> ({outs})"


def _header(fn: ca.Function, prefix: str, math: str, has_rollout: bool, has_batch: bool) -> str:
    from .c_emit import batch_signature, rollout_signature
    guard = prefix.upper() + "_H"
    lines = [f"/* {prefix}.h: generated by mphub-sym (codegen.c) from the registry Function",
             f"   {_describe(fn)}.",
             "   Every array is double; a matrix argument is dense column-major. */",
             f"#ifndef {guard}", f"#define {guard}", ""]
    for i in range(fn.n_in()):
        lines.append(f"#define {prefix.upper()}_SIZE_{fn.name_in(i)} {fn.nnz_in(i)}")
    for i in range(fn.n_out()):
        lines.append(f"#define {prefix.upper()}_SIZE_{fn.name_out(i)} {fn.nnz_out(i)}")
    for i in range(fn.n_in()):
        lines += _index_macros(fn, i, prefix)
    lines += ["", "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
              "/* one evaluation (CasADi's generated code); returns 0 on success */",
              _call_signature(fn, prefix) + ";"]
    if has_rollout:
        n0, n1 = fn.name_in(0), fn.name_in(1)
        lines += ["", f"/* n_steps steps from {n0}0: {n1}_steps is n_steps rows of {fn.nnz_in(1)} (row s = "
                  f"input of step s), {n0}_traj gets n_steps rows of {fn.nnz_in(0)}",
                  f"   (row s = state after step s + 1); the other inputs are held. */",
                  rollout_signature(fn, prefix).replace("restrict ", "") + ";"]
    if has_batch:
        lines += ["", f"/* n independent evaluations, structure of arrays: entry j of evaluation k at a[j * n + k];",
                  f"   math mode {math!r}; OpenMP threads for n >= 256 when compiled with -fopenmp */",
                  batch_signature(fn, prefix).replace("restrict ", "") + ";",
                  "/* threads for the batch (0: OpenMP's default); returns the previous setting */",
                  f"int {prefix}_set_threads(int n_threads);"]
    lines += ["", "#ifdef __cplusplus", "}", "#endif", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def _index_macros(fn: ca.Function, i: int, prefix: str) -> list[str]:
    """``#define`` lines naming each entry of input i (its unit, range and meaning as a comment)."""
    fields = vector_fields(fn, i)
    if fields is None:
        return []
    name = fn.name_in(i)
    first = fields[0]
    lines = ["", f"/* entries of {name} by name, SI units: {name}[{index_macro(prefix, name, first.name)}] is "
             f"{first.name} ({first.doc}, {first.unit}) */"]
    width = max(len(index_macro(prefix, name, f.name)) for f in fields)
    for f in fields:
        rng = f" {f.range}" if f.range else ""
        lines.append(f"#define {index_macro(prefix, name, f.name):<{width}} {f.index:2d}  /* [{f.unit}]{rng}: {f.doc} */")
    return lines


def _default_vector(fn: ca.Function, i: int, car: CarParams | None = None) -> list[float]:
    """Example values of input i: the car (default the seed car) or the seed bridge for parameter
    inputs, else a gentle state."""
    name, n = fn.name_in(i), fn.nnz_in(i)
    if name == "p" and n == CarParams.size():
        from mphub_sym.params import seed_car
        return list((car or seed_car()).vector())
    if name == "pb" and n == BridgeParams.size():
        from mphub_sym.params import seed_bridge
        return list(seed_bridge().vector())
    if name in ("x", "x0") and n == 6:
        return [0.0, 0.0, 0.0, 20.0, 0.0, 0.0]
    if name == "u" and n == 3:
        return [0.05, 0.3, 0.0]
    return [0.0] * n


def _c_number(v: float) -> str:
    if v == float("inf"):
        return "INFINITY"
    if v == float("-inf"):
        return "-INFINITY"
    return repr(float(v))


def _named_assignments(fn: ca.Function, i: int, prefix: str, car: CarParams | None = None,
                       car_label: str = "seed") -> list[str]:
    """Lines setting input i entry by entry through the header's names (none for an unnamed input)."""
    fields = vector_fields(fn, i)
    if fields is None:
        return []
    name = fn.name_in(i)
    label = " ".join(car_label.replace("*/", "* /").split())   # inside a C comment
    what = {"p": f"the car ({label}; edit any line to change it)", "pb": "the viaduct span (seed_bridge())"}
    lines = [f"  /* {name}: {what.get(name, 'by name')} */"]
    sets = [f"  {name}[{index_macro(prefix, name, f.name)}] = {_c_number(v)};"
            for f, v in zip(fields, _default_vector(fn, i, car))]
    width = max(map(len, sets))
    return lines + [f"{line:<{width}}  /* [{f.unit}] */" for line, f in zip(sets, fields)]


def _example(fn: ca.Function, prefix: str, has_rollout: bool, has_batch: bool, car: CarParams | None = None,
             car_label: str = "seed") -> str:
    lines = [f"/* {prefix}_example.c: use the generated {fn.name()} from plain C. Build with the line in",
             f"   {prefix}_build.sh. */", "#include <math.h>", "#include <stdio.h>",
             f'#include "{prefix}.h"', "", "int main(void) {"]
    for i in range(fn.n_in()):
        if vector_fields(fn, i) is not None:
            lines.append(f"  static double {fn.name_in(i)}[{prefix.upper()}_SIZE_{fn.name_in(i)}];")
            continue
        vals = ", ".join(_c_number(v) for v in _default_vector(fn, i, car))
        lines.append(f"  static const double {fn.name_in(i)}[{fn.nnz_in(i)}] = {{{vals}}};")
    for i in range(fn.n_in()):
        lines += _named_assignments(fn, i, prefix, car, car_label)
    for i in range(fn.n_out()):
        lines.append(f"  static double {fn.name_out(i)}[{fn.nnz_out(i)}];")
    args = ", ".join([fn.name_in(i) for i in range(fn.n_in())] + [fn.name_out(i) for i in range(fn.n_out())])
    out0 = fn.name_out(0)
    lines += [f"  if ({prefix}_call({args})) return 1;",
              f'  printf("{fn.name()}: {out0}[0] = %.17g\\n", {out0}[0]);']
    if has_rollout:
        n0, n1 = fn.name_in(0), fn.name_in(1)
        nx, nu = fn.nnz_in(0), fn.nnz_in(1)
        held = "".join(f", {fn.name_in(i)}" for i in range(2, fn.n_in()))
        lines += ["  enum { N = 1000 };", f"  static double {n1}_steps[N * {nu}], {n0}_traj[N * {nx}];",
                  f"  for (int s_ = 0; s_ < N; ++s_) for (int j_ = 0; j_ < {nu}; ++j_) {n1}_steps[s_ * {nu} + j_] = {n1}[j_];",
                  f"  if ({prefix}_rollout(N, {n0}, {n1}_steps{held}, {n0}_traj)) return 1;",
                  f'  printf("rollout of %d steps: last {n0}[0] = %.17g\\n", N, {n0}_traj[(N - 1) * {nx}]);']
    if has_batch:
        lines += ["  enum { CARS = 8 };"]
        for i in range(fn.n_in()):
            nm, n = fn.name_in(i), fn.nnz_in(i)
            lines += [f"  static double b_{nm}[{n} * CARS];",
                      f"  for (int j_ = 0; j_ < {n}; ++j_) for (int k_ = 0; k_ < CARS; ++k_) b_{nm}[j_ * CARS + k_] = {nm}[j_];"]
        for i in range(fn.n_out()):
            lines.append(f"  static double b_{fn.name_out(i)}[{fn.nnz_out(i)} * CARS];")
        bargs = ", ".join([f"b_{fn.name_in(i)}" for i in range(fn.n_in())] + [f"b_{fn.name_out(i)}" for i in range(fn.n_out())])
        lines += [f"  if ({prefix}_batch(CARS, {bargs})) return 1;",
                  f'  printf("batch of %d: {out0}[0] of the last = %.17g\\n", CARS, b_{out0}[CARS - 1]);']
    lines += ["  return 0;", "}", ""]
    return "\n".join(lines)


def generate_source(fn: ca.Function, math: str = "exact", prefix: str | None = None, car: CarParams | None = None,
                    car_label: str = "seed") -> CSource:
    """Generate the C for ``fn``: the single call (always), and for an SX Function with dense I/O the
    batch kernel, plus the rollout kernel when ``fn`` is a step ``(x, u, p...) -> x_next``.

    Parameters
    ----------
    fn : a registry Function (``casadi.Function``).
    math : batch math mode, ``"exact"`` (default, bit-identical to the single call) or ``"vector"``.
    prefix : C symbol prefix; ``mphub_<fn.name()>`` by default.
    car, car_label : the car whose parameter values the example program sets (default the seed car).
    """
    if not isinstance(fn, ca.Function):
        raise TypeError(f"generate_source needs a casadi.Function, got {type(fn).__name__}")
    if math not in MATH_MODES:
        raise ValueError(f"math must be one of {MATH_MODES}, got {math!r}")
    prefix = c_identifier(f"mphub_{fn.name()}") if prefix is None else check_prefix(prefix)
    if car is not None and not isinstance(car, CarParams):
        raise TypeError(f"car must be a CarParams (or None for the seed car), got {type(car).__name__} {car!r:.60}")
    if not isinstance(car_label, str):
        raise TypeError(f"car_label must be a str, got {type(car_label).__name__} {car_label!r:.60}")
    dense = all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())) and \
        all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out()))
    has_batch = fn.is_a("SXFunction") and dense and not fn.has_free()
    has_rollout = has_batch and _is_step(fn)
    parts = [f"/* {prefix}.c: generated by mphub-sym (codegen.c) from the registry Function",
             f"   {_describe(fn)}; do not edit. Batch math mode: {math!r}. */",
             "#include <math.h>", "#include <string.h>", "#ifdef _OPENMP", "#include <omp.h>", "#endif", "",
             _casadi_part(fn, prefix), _call_wrapper(fn, prefix)]
    if has_batch:
        parts.append(kernels(fn, prefix, math, rollout=has_rollout))
    return CSource(function=fn.name(), prefix=prefix, math=math, source="\n".join(parts),
                   header=_header(fn, prefix, math, has_rollout, has_batch),
                   example=_example(fn, prefix, has_rollout, has_batch, car, car_label),
                   has_rollout=has_rollout, has_batch=has_batch)
