"""``mphub codegen``: write the generated C (source, header, example program, build line).

Example::

    mphub codegen --out build/c                      # car_step: RK4 at 250 Hz
    mphub codegen --out build/c --function car_diagnostics --function bridge_step
    mphub codegen --out build/c --car tum-racecar    # the example program set to that car
    sh build/c/mphub_car_step_build.sh && build/c/mphub_car_step_example

The files are written one by one with write-then-rename into ``--out`` (other files there are left
alone: the folder may be the user's C project).
"""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from .rules import UsageError, real, say

__all__ = ["add_arguments", "run"]

_STEP_FUNCTIONS = ("car_step", "bicycle_step", "bridge_step", "coupled_step", "car_ocp_step", "car_rollout")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mphub_sym.registry import MAX_DT
    parser.add_argument("--out", required=True, help="folder to write the files into (created)")
    parser.add_argument("--function", action="append", default=None, metavar="NAME",
                        help="registry Function to generate (repeatable; default car_step)")
    parser.add_argument("--math", choices=("exact", "vector"), default="exact",
                        help="batch math: exact (libm, bit-identical to the single step; default) or "
                             "vector (glibc libmvec, AVX2)")
    parser.add_argument("--dt", type=real("--dt", 0, MAX_DT, lo_open=True, unit="s"), default=None,
                        help=f"step in s for the step Functions, in (0, {MAX_DT:g}] (default 0.004)")
    parser.add_argument("--car", default="seed",
                        help="car whose parameter values the example program sets: seed, tum-racecar or a .toml file")
    parser.add_argument("--build", action="store_true", help="also run the build line and the example")


def _folder(text: str) -> Path:
    if not text.strip():
        raise UsageError("--out is empty: name a folder for the C files")
    p = Path(text).expanduser()
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {text} is a file, not a folder")
    from mphub_sym.atomic import ResultFolderError, check_can_create
    try:   # the files are created inside --out (or inside the folders made for it)
        check_can_create(p / "file", "--out", text)
    except ResultFolderError as exc:
        raise UsageError(str(exc)) from None
    return p


def run(args) -> int:
    import subprocess

    from mphub_sym import registry

    from codegen.c import generate

    from .lap import load_car_arg
    car, label, _source = load_car_arg(args.car)
    out = _folder(args.out)
    names = args.function or ["car_step"]
    for name in names:
        if name not in registry.REGISTRY:
            raise UsageError(f"--function: no registry Function {name!r}; known: {', '.join(sorted(registry.REGISTRY))}")
    for name in names:
        opts = {"dt": args.dt} if args.dt is not None and name in _STEP_FUNCTIONS else {}
        if name == "car_rollout":
            opts["n_steps"] = 250
        src = generate(registry.get(name, **opts), math=args.math, car=car, car_label=label)
        paths = src.write(out)
        kernels = ["call"] + (["rollout"] if src.has_rollout else []) + (["batch"] if src.has_batch else [])
        say(f"{name}: {', '.join(str(p) for p in paths.values())}")
        say(f"  entry points: {', '.join(f'{src.prefix}_{k}' for k in kernels)}")
        say(f"  build: sh {shlex.quote(str(paths['build']))}")
        say(f"    which runs: cd {shlex.quote(str(out))} && {src.build_line()}")
        if args.build:
            subprocess.run(["sh", str(paths["build"])], check=True)
            result = subprocess.run([f"./{src.prefix}_example"], cwd=out, check=True,
                                    capture_output=True, text=True)
            say("  " + result.stdout.strip().replace("\n", "\n  "))
    return 0
