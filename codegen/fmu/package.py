"""The files of an FMU (sources, glue, modelDescription.xml), its compiled binary, and the ``.fmu``
archive written as a whole."""
from __future__ import annotations

import hashlib
import json
import math
import platform
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from string import Template

from mphub_sym.integrate import DT
from mphub_sym.params import BridgeParams, CarParams

from mphub_sym.c_build import BuildOptions, CompileError, compiler_command, run_compiler
from ..c_source import CSource, generate_source
from .description import model_description
from .layout import KINDS, Call, Layout, fmu_layout

__all__ = ["FmuFiles", "fmu_files", "compile_binary", "build_fmu", "platform_folder", "MODEL_IDENTIFIERS",
           "FMU_BUILD_OPTIONS", "rebuild_command"]

_HERE = Path(__file__).resolve().parent

MODEL_IDENTIFIERS = {"car_step": "mphub_car", "coupled_step": "mphub_coupled"}
"""The FMU's model identifier (the binary's name) for each registry Function."""

FMU_BUILD_OPTIONS = BuildOptions(march=None, openmp=False, extra=("-fvisibility=hidden",))
"""How the FMU's binary is compiled: the project's strict warnings and IEEE flags
(``-ffp-contract=off`` ...), the compiler's default target (the binary runs on any x86-64, not only
this CPU), no OpenMP, only the FMI functions exported."""

_FP_CONTRACT_OFF = """\
/* IEEE arithmetic as in CasADi's SX virtual machine whatever the build flags: no fused
   multiply-add contraction (which changes roundings). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize ("fp-contract=off")
#endif
"""


def platform_folder() -> str:
    """The FMI 2.0 folder under ``binaries/`` for this machine (``linux64`` on x86-64 Linux)."""
    system, machine = platform.system(), platform.machine().lower()
    if system == "Linux" and machine in ("x86_64", "amd64"):
        return "linux64"
    if system == "Darwin":
        return "darwin64"
    raise CompileError(f"FMI 2.0 names no binary folder for {system} {machine}; an FMU is built on x86-64 Linux")


def rebuild_command(model_identifier: str, compiler: str = "cc") -> str:
    """The shell line that rebuilds the binary from ``sources/`` (run in that folder)."""
    return (f"{compiler} -O2 -std=c99 -shared -fPIC -ffp-contract=off *.c "
            f"-o ../binaries/{platform_folder()}/{model_identifier}.so -lm")


@dataclass(frozen=True)
class FmuFiles:
    """Everything in an FMU but its binary: ``sources`` maps file names (under ``sources/``) to
    their text; ``c_files`` are the ones to compile."""

    layout: Layout
    model_identifier: str
    model_name: str
    guid: str
    model_description: str
    sources: dict
    c_files: tuple[str, ...]


def _c_real(v: float) -> str:
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(float(v))


def _c_string(text: str) -> str:
    if not text.isascii():
        raise ValueError(f"C string {text!r} is not ASCII")
    return json.dumps(text)


def _rows(items: list[str], per_line: int = 6) -> str:
    return ",\n".join("  " + ", ".join(items[k:k + per_line]) for k in range(0, len(items), per_line))


def _call_line(call: Call, src: CSource) -> str:
    """A C call of a generated Function (the rollout kernel with one step for a step Function, it
    being the fastest path with the same bits; the single call otherwise)."""
    if src.has_rollout and call.function.n_in() >= 2 and len(call.outs) == 1:
        args = ", ".join(["1", *call.args, *call.outs])
        return f"{src.prefix}_rollout({args})"
    return f"{src.prefix}_call({', '.join([*call.args, *call.outs])})"


def _consistency_body(layout: Layout) -> str:
    names = {v.vr: v for v in layout.variables}
    lines = []
    for a, b, what in layout.consistency:
        va, vb = names[a], names[b]
        lines += [f"  if (!(r[{a}] < r[{b}])) {{",
                  f'    fail(c, "the parameters are inconsistent: {what} ({va.name} = %.17g {va.unit}, '
                  f'{vb.name} = %.17g {vb.unit})", r[{a}], r[{b}]);',
                  "    return 1;", "  }"]
    return "\n".join(lines)


def _glue(layout: Layout, model_identifier: str, model_name: str, guid: str, sources: dict[str, CSource]) -> str:
    vs = layout.variables
    kind_code = {"state": "KIND_OUTPUT", "derived": "KIND_OUTPUT", "input": "KIND_INPUT",
                 "parameter": "KIND_TUNABLE", "initial": "KIND_FIXED"}
    flag = lambda v: " | ".join([f for f, on in (("FLAG_LO_OPEN", v.lo_open), ("FLAG_ALLOW_INF", v.allow_inf)) if on]) or "0"
    blocks = {k: layout.block(k) for k in KINDS}
    step_src = sources[layout.step.function.name()]
    derived = [f"  if ({_call_line(call, sources[call.function.name()])}) return 1;" for call in layout.derived]
    values = dict(
        model_identifier=model_identifier, model_name=model_name, function=layout.function, guid=guid,
        dt=repr(layout.dt), dt_text=f"{layout.dt:g}", build_line=rebuild_command(model_identifier),
        includes="\n".join(f'#include "{src.prefix}.h"' for src in sources.values()),
        n_real=len(vs), start_values=_rows([_c_real(v.start) for v in vs]),
        names=_rows([_c_string(v.name) for v in vs]), units=_rows([_c_string(v.unit) for v in vs]),
        kinds=_rows([kind_code[v.kind] for v in vs], 4), flags=_rows([flag(v) for v in vs], 4),
        lo=_rows([_c_real(v.lo) for v in vs]), hi=_rows([_c_real(v.hi) for v in vs]),
        init_target=", ".join(map(str, layout.init_target)) or "0",
        substep_body=f"  return {_call_line(layout.step, step_src)};",
        derived_body="\n".join(derived + ["  return 0;"]),
        consistency_body=_consistency_body(layout))
    for kind, (first, count) in blocks.items():
        values[f"vr_{kind if kind != 'parameter' else 'param'}"] = first
        values[f"n_{kind if kind != 'parameter' else 'param'}"] = count
    values["vr_init"], values["n_init"] = blocks["initial"]
    template = Template((_HERE / "fmi2_glue.c").read_text())
    return template.substitute(values)


def _guid(layout: Layout, model_identifier: str, sources: dict[str, CSource]) -> str:
    """A GUID determined by the content: the same car, Function and code give the same GUID."""
    h = hashlib.sha256()
    h.update(model_identifier.encode())
    h.update(repr(layout.variables).encode())
    h.update(repr(layout.dt).encode())
    for src in sources.values():
        h.update(src.source.encode())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=5)) + "}"


def fmu_files(function: str = "car_step", car: CarParams | None = None, bridge: BridgeParams | None = None,
              dt: float = DT, car_label: str = "seed") -> FmuFiles:
    """The sources and modelDescription.xml of the FMU of ``function`` (``car_step`` or
    ``coupled_step``) for ``car`` (``seed_car()`` by default; ``car_label`` names it in the model
    name) and, for ``coupled_step``, ``bridge`` (``seed_bridge()``)."""
    from mphub_sym import __version__
    layout = fmu_layout(function, car, bridge, dt, car_label)
    model_identifier = MODEL_IDENTIFIERS[function]
    model_name = f"mphub-sym {function} ({car_label})"
    sources = {}
    for call in (layout.step, *layout.derived):
        sources.setdefault(call.function.name(), generate_source(call.function))
    guid = _guid(layout, model_identifier, sources)
    files = {}
    for src in sources.values():
        files[f"{src.prefix}.c"] = _FP_CONTRACT_OFF + src.source
        files[f"{src.prefix}.h"] = src.header
    files[f"{model_identifier}.c"] = _glue(layout, model_identifier, model_name, guid, sources)
    files["mphub_fmi2.h"] = (_HERE / "mphub_fmi2.h").read_text()
    c_files = tuple(sorted(n for n in files if n.endswith(".c")))
    what = ("the double-track race car" if function == "car_step" else
            "the double-track race car crossing a three-span viaduct (vehicle-bridge interaction)")
    description = (f"{what}, {car_label} car: RK4 at {1 / layout.dt:g} Hz ({layout.dt:g} s internal step; a "
                   f"communication step must be a whole multiple of it), generated by mphub-sym from its CasADi model")
    xml = model_description(layout, model_identifier, model_name, guid, description, list(c_files), __version__)
    return FmuFiles(layout=layout, model_identifier=model_identifier, model_name=model_name, guid=guid,
                    model_description=xml, sources=files, c_files=c_files)


def compile_binary(sources_dir: Path, c_files, output: Path, options: BuildOptions = FMU_BUILD_OPTIONS) -> None:
    """Compile the FMU's sources into the shared library ``output`` with the system C compiler
    (``cc`` or ``$CC``). Raises ``CompilerNotFoundError`` or ``CompileError`` (with its output)."""
    cmd = [*compiler_command(), *options.flags(), "-I", str(sources_dir),
           *[str(Path(sources_dir) / f) for f in c_files], "-o", str(output), *options.libs]
    run_compiler(cmd, "the FMU")


def _zip_entry(zf: zipfile.ZipFile, name: str, data: bytes, mode: int = 0o644) -> None:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o100000 | mode) << 16
    zf.writestr(info, data)


def build_fmu(path, function: str = "car_step", car: CarParams | None = None, bridge: BridgeParams | None = None,
              dt: float = DT, car_label: str = "seed") -> FmuFiles:
    """Build the FMU and write it to ``path`` (a ``.fmu`` file, replaced as a whole).

    The archive holds ``modelDescription.xml``, the C sources under ``sources/`` (the generated
    code of the registry Functions and the FMI glue: a source FMU) and the binary compiled from
    them, ``binaries/linux64/<model identifier>.so``. Returns the ``FmuFiles``.
    """
    import io

    from mphub_sym.atomic import atomic_write_bytes
    files = fmu_files(function, car, bridge, dt, car_label)
    folder = platform_folder()
    with tempfile.TemporaryDirectory(prefix="mphub-fmu-") as tmp:
        src_dir = Path(tmp) / "sources"
        src_dir.mkdir()
        for name, text in files.sources.items():
            (src_dir / name).write_text(text)
        binary = Path(tmp) / f"{files.model_identifier}.so"
        compile_binary(src_dir, files.c_files, binary)
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as zf:
            _zip_entry(zf, "modelDescription.xml", files.model_description.encode())
            for name in sorted(files.sources):
                _zip_entry(zf, f"sources/{name}", files.sources[name].encode())
            _zip_entry(zf, f"binaries/{folder}/{files.model_identifier}.so", binary.read_bytes(), 0o755)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue())
    return files
