"""``mphub fmu``: the car (or the car on the viaduct) as an FMI 2.0 co-simulation FMU.

Example::

    mphub fmu                                        # seed car, car_step -> car.fmu
    mphub fmu --car tum-racecar --out tum.fmu
    mphub fmu --function coupled_step --out coupled.fmu

Every input is checked before any work (the car, the Function, the output file and the C
compiler, and that an existing ``--out`` is an FMU this command wrote, which it may replace: any
other file of that name is the user's and is refused, as is one that cannot be replaced, e.g.
immutable); the ``.fmu`` is written as a whole (a temporary file renamed over ``--out``), so an
existing FMU there is replaced only by a complete new one. Exit status 0 written, 2 bad input.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from . import rules
from .rules import UsageError, say, time_step

__all__ = ["add_arguments", "run", "output_file"]

_FUNCTIONS = ("car_step", "coupled_step")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mphub_sym.registry import DT_RANGE
    parser.add_argument("--car", default="seed", help="car: seed, tum-racecar or a .toml file (mphub car --show seed)")
    parser.add_argument("--function", default="car_step", metavar="NAME",
                        help="registry Function: car_step (the car; default) or coupled_step (the car on the "
                             "three-span viaduct, with the viaduct's modal state, deflections and DAF)")
    parser.add_argument("--out", default="car.fmu", help="the .fmu file to write (default car.fmu; replaced if there)")
    parser.add_argument("--dt", type=time_step(), default=0.004,
                        help=f"internal RK4 step in s, {DT_RANGE} (default 0.004, 250 Hz); a "
                             "communication step must be a whole multiple of it")


def output_file(text: str, option: str = "--out", suffix: str = ".fmu") -> Path:
    """The output file as an absolute path, or :class:`UsageError` (:func:`rules.output_file`: an
    existing file there must be an FMU this command wrote; missing parent folders are created)."""
    return rules.output_file(text, option, suffix, _written_by_us,
                             "an FMU written by mphub fmu (no mphub-sym modelDescription.xml in it)",
                             why_suffix="importers recognise an FMU by it", example="car")


def _written_by_us(path: Path) -> bool:
    """Whether ``path`` is a zip archive whose ``modelDescription.xml`` names mphub-sym as its
    generation tool (an FMU of this command, which a new one may replace)."""
    import zipfile
    try:
        with zipfile.ZipFile(path) as z:
            head = z.read("modelDescription.xml")[:16384]
    except (OSError, KeyError, zipfile.BadZipFile, RuntimeError, ValueError):
        return False
    return b'generationTool="mphub-sym ' in head


def _check_build_tools() -> None:
    from mphub_sym.c_build import CodegenError, compiler_command
    from codegen.fmu import platform_folder
    try:
        platform_folder()
    except CodegenError as exc:
        raise UsageError(str(exc)) from None
    compiler = compiler_command()
    if shutil.which(compiler[0]) is None:
        raise UsageError(f"no C compiler: {compiler[0]!r} was not found; mphub fmu compiles the FMU's binary "
                         "(install one, or set CC, e.g. CC=gcc)")


def run(args) -> int:
    from .lap import load_car_arg

    if args.function not in _FUNCTIONS:
        raise UsageError(f"--function: an FMU is made from {' or '.join(_FUNCTIONS)}, not {args.function!r}")
    car, label, _ = load_car_arg(args.car)
    out = output_file(args.out)
    _check_build_tools()

    from codegen.fmu import build_fmu
    files = build_fmu(out, args.function, car, dt=args.dt, car_label=label)
    lay = files.layout
    counts = {k: lay.block(k)[1] for k in ("input", "state", "derived", "parameter", "initial")}
    say(f"wrote {out} ({out.stat().st_size / 1024:.0f} kB): FMI 2.0 co-simulation FMU {files.model_identifier} "
        f"of {args.function} ({label} car), RK4 at {1 / lay.dt:g} Hz")
    say(f"  {counts['input']} inputs, {counts['state'] + counts['derived']} outputs ({counts['state']} states, "
        f"{counts['derived']} diagnostics), {counts['parameter']} tunable parameters, {counts['initial']} initial "
        f"values; communication steps: whole multiples of {lay.dt:g} s")
    say(f"  sources/ rebuild it: {', '.join(files.c_files)}; binaries/linux64/{files.model_identifier}.so")
    return 0
