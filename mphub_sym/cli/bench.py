"""``mphub bench``: how fast each stepping path runs the double-track RK4 step (``codegen.bench``).

The compiled paths need a C compiler (``cc`` or ``$CC``), checked before anything is timed: without
one the command exits 2 with one line; ``--no-compile`` times the numpy and SX VM paths only.
"""
from __future__ import annotations

import json

from .rules import UsageError, integer, say

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    parser.add_argument("--repeats", type=integer("--repeats", 1, 1000), default=7,
                        help="repeats per path (median), default 7")
    parser.add_argument("--steps", type=integer("--steps", 1, 10_000_000), default=10000,
                        help="steps of the compiled rollout, default 10000")
    parser.add_argument("--numpy-steps", type=integer("--numpy-steps", 1, 100_000), default=200,
                        help="steps of the numpy and per-call paths, default 200")
    parser.add_argument("--cars", type=integer("--cars", 1, 10_000_000), default=1000,
                        help="cars in the batch, default 1000")
    parser.add_argument("--no-vector", action="store_true", help="skip the libmvec batch")
    parser.add_argument("--fast-math", action="store_true",
                        help="also time a rollout built with -ffast-math (and report its deviation)")
    parser.add_argument("--no-compile", action="store_true",
                        help="time the numpy and SX VM paths only (no C compiler needed)")


def run(args) -> int:
    from codegen import bench
    from mphub_sym.c_build import CodegenError, check_compiler
    if not args.no_compile:
        try:
            check_compiler()
        except CodegenError as exc:
            raise UsageError(str(exc).splitlines()[0] + " (or time the VM paths only: --no-compile)") from None
    rows = bench.measure(repeats=args.repeats, n_steps=args.steps, numpy_steps=args.numpy_steps,
                         n_cars=args.cars, vector=not args.no_vector, fast_math=args.fast_math,
                         compiled=not args.no_compile)
    if args.json:
        say(json.dumps(rows, indent=1))
    else:
        say("double-track car, RK4 at 250 Hz, seed car; medians over repeats (batch: per car-step)"
            + ("; the VM paths only (--no-compile)" if args.no_compile else ""))
        say(bench.format_table(rows))
    return 0
