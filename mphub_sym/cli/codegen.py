"""``mphub codegen``: write the generated C (source, header, example program, build line).

Example::

    mphub codegen --out build/c                      # car_step: RK4 at 250 Hz
    mphub codegen --out build/c --function car_diagnostics --function bridge_step
    mphub codegen --out build/c --car tum-racecar    # the example program set to that car
    sh build/c/mphub_car_step_build.sh && build/c/mphub_car_step_example

The files of a run are published as one set into ``--out`` with a manifest (``mphub_sym.atomic``):
a run replaces the files of the same names that an earlier codegen wrote there and keeps the
others (the files of other Functions, and every file of the user's: the folder may be the user's
C project). A user's file with the name of one to write, or a folder holding another command's
result (a lap, a demo), is refused before any work; so is a folder where the files cannot be
created or the earlier ones cannot be replaced. With ``--build`` the example program is built and
run in the staging folder, so it is published with the sources.
"""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from .rules import UsageError, say, time_step

__all__ = ["add_arguments", "run", "codegen_files", "CODEGEN_KIND"]

_STEP_FUNCTIONS = ("car_step", "bicycle_step", "bridge_step", "coupled_step", "car_ocp_step", "car_rollout")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mphub_sym.registry import DT_RANGE
    parser.add_argument("--out", required=True, help="folder to write the files into (created)")
    parser.add_argument("--function", action="append", default=None, metavar="NAME",
                        help="registry Function to generate (repeatable; default car_step)")
    parser.add_argument("--math", choices=("exact", "vector"), default="exact",
                        help="batch math: exact (libm, bit-identical to the single step; default) or "
                             "vector (glibc libmvec, AVX2)")
    parser.add_argument("--dt", type=time_step(), default=None,
                        help=f"step in s for the step Functions, {DT_RANGE} (default 0.004)")
    parser.add_argument("--car", default="seed",
                        help="car whose parameter values the example program sets: seed, tum-racecar or a .toml file")
    parser.add_argument("--build", action="store_true", help="also run the build line and the example")


CODEGEN_KIND = "mphub.codegen/1"


def codegen_files(names, build: bool = False) -> tuple[str, ...]:
    """Every name a run for the Functions ``names`` writes: sources, header, example, build
    script, and with ``build`` the example program (without, a program you built with the script
    is yours, and kept)."""
    suffixes = (".c", ".h", "_example.c", "_build.sh") + (("_example",) if build else ())
    return tuple(f"mphub_{n}{suffix}" for n in names for suffix in suffixes)


def _folder(text: str, names, build: bool) -> Path:
    from .rules import output_folder
    return output_folder(text, kinds=(CODEGEN_KIND,), names=codegen_files(names, build))


def run(args) -> int:
    import subprocess

    from mphub_sym import registry
    from mphub_sym.atomic import StagingFolder

    from codegen.c import generate

    from .lap import load_car_arg
    car, label, _source = load_car_arg(args.car)
    names = args.function or ["car_step"]
    for name in names:
        if name not in registry.REGISTRY:
            raise UsageError(f"--function: no registry Function {name!r}; known: {', '.join(sorted(registry.REGISTRY))}")
    out = _folder(args.out, names, args.build)
    sources = []
    for name in names:
        opts = {"dt": args.dt} if args.dt is not None and name in _STEP_FUNCTIONS else {}
        if name == "car_rollout":
            opts["n_steps"] = 250
        sources.append(generate(registry.get(name, **opts), math=args.math, car=car, car_label=label))
    with StagingFolder(out, kind=CODEGEN_KIND, names=codegen_files(names, args.build), merge=True) as staging:
        runs = {}
        for src in sources:
            src.write(staging.path)
            if args.build:
                subprocess.run(["sh", str(staging.path / f"{src.prefix}_build.sh")], check=True)
                runs[src.prefix] = subprocess.run([f"./{src.prefix}_example"], cwd=staging.path, check=True,
                                                  capture_output=True, text=True).stdout
        staging.commit()
    for name, src in zip(names, sources):
        files = [out / f"{src.prefix}{suffix}" for suffix in (".c", ".h", "_example.c", "_build.sh")]
        kernels = ["call"] + (["rollout"] if src.has_rollout else []) + (["batch"] if src.has_batch else [])
        say(f"{name}: {', '.join(str(p) for p in files)}")
        say(f"  entry points: {', '.join(f'{src.prefix}_{k}' for k in kernels)}")
        say(f"  build: sh {shlex.quote(str(files[3]))}")
        say(f"    which runs: cd {shlex.quote(str(out))} && {src.build_line()}")
        if args.build:
            say("  " + runs[src.prefix].strip().replace("\n", "\n  "))
    return 0
