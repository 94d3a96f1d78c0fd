"""``mphub codegen``: write the generated C (source, header, example program, build line).

Example::

    mphub codegen --out build/c                      # car_step: RK4 at 250 Hz
    mphub codegen --out build/c --function car_diagnostics --function bridge_step
    sh build/c/mphub_car_step_build.sh && ./mphub_car_step_example
"""
from __future__ import annotations

import argparse

__all__ = ["add_arguments", "run"]

_STEP_FUNCTIONS = ("car_step", "bicycle_step", "bridge_step", "coupled_step")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="folder to write the files into (created)")
    parser.add_argument("--function", action="append", default=None, metavar="NAME",
                        help="registry Function to generate (repeatable; default car_step)")
    parser.add_argument("--math", choices=("exact", "vector"), default="exact",
                        help="batch math: exact (libm, bit-identical to the single step; default) or "
                             "vector (glibc libmvec, AVX2)")
    parser.add_argument("--dt", type=float, default=None, help="step in s for the step Functions (default 0.004)")
    parser.add_argument("--build", action="store_true", help="also run the build line and the example")


def run(args) -> int:
    import subprocess

    from mphub_sym import registry

    from .c import generate

    names = args.function or ["car_step"]
    for name in names:
        if name not in registry.REGISTRY:
            raise SystemExit(f"mphub codegen: no registry Function {name!r}; known: {sorted(registry.REGISTRY)}")
    for name in names:
        opts = {"dt": args.dt} if args.dt is not None and name in _STEP_FUNCTIONS else {}
        if name == "car_rollout":
            opts["n_steps"] = 250
        src = generate(registry.get(name, **opts), math=args.math)
        paths = src.write(args.out)
        kernels = ["call"] + (["rollout"] if src.has_rollout else []) + (["batch"] if src.has_batch else [])
        print(f"{name}: {', '.join(str(p) for p in paths.values())}")
        print(f"  entry points: {', '.join(f'{src.prefix}_{k}' for k in kernels)}")
        print(f"  build: (cd {args.out} && {src.build_line()})")
        if args.build:
            subprocess.run(src.build_line(), shell=True, cwd=args.out, check=True)
            result = subprocess.run([f"./{src.prefix}_example"], cwd=args.out, check=True,
                                    capture_output=True, text=True)
            print("  " + result.stdout.strip().replace("\n", "\n  "))
    return 0
