"""The ``mphub`` command line: one console script, a subcommand per main job.

This is the one module of ``mphub_sym`` that imports ``ocp`` and ``codegen``. Each subcommand lives
in a module with ``add_arguments(parser)`` and ``run(args) -> int``; the table below names them.
"""
from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = {
    "verify": ("mphub_sym.verify", "run the model verification table (layer 1)"),
    "lap": ("ocp.cli", "solve the minimum-lap-time problem and write the racing line"),
    "demo": ("mphub_sym.cli_demo", "build the browser demo (solving the lap first if needed)"),
    "codegen": ("codegen.c_cli", "generate C sources, header and example for the registry Functions"),
    "bench": ("codegen.bench", "benchmark the stepping paths (numpy, SX VM, compiled C)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mphub", description="Multiphysics Hub symbolic core")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        sp = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(sp)
        sp.set_defaults(_run=module.run)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
