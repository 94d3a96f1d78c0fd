"""The ``mphub`` command line: one console script, a subcommand per job.

This package is the one place that imports both ``ocp`` and ``codegen``. Each subcommand is a
module with ``add_arguments(parser)`` and ``run(args) -> int`` (heavy imports inside ``run``, so
that ``mphub --help`` stays fast); the table below names them. The rules they share (validation,
exit codes, Ctrl-C, progress) are in :mod:`mphub_sym.cli.rules`.
"""
from __future__ import annotations

import importlib
import sys
import traceback

from .rules import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, Parser, UsageError

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

SUBCOMMANDS = {
    "verify": ("mphub_sym.cli.verify", "run the model verification table (layer 1)"),
    "lap": ("mphub_sym.cli.lap", "solve the minimum-lap-time problem and write the racing line"),
    "demo": ("mphub_sym.cli.demo", "build the browser demo (solving the lap first if needed)"),
    "tracks": ("mphub_sym.cli.tracks", "list the circuits shipped with the package"),
    "car": ("mphub_sym.cli.car", "print a car's parameters as a commented TOML file to edit"),
    "codegen": ("mphub_sym.cli.codegen", "generate C sources, header and example for the registry Functions"),
    "bench": ("mphub_sym.cli.bench", "benchmark the stepping paths (numpy, SX VM, compiled C)"),
    "handling": ("mphub_sym.cli.handling", "handling analysis: trim, grip limit, ISO 4138 diagram, root locus, ISO 7401 step steer"),
    "fmu": ("mphub_sym.cli.fmu", "build an FMI 2.0 co-simulation FMU of the car (or the car on the viaduct)"),
    "sweep": ("mphub_sym.cli.sweep", "solve a setup sweep (many laps) on Dask distributed, resumable"),
    "compare": ("mphub_sym.cli.compare", "compare racing lines of one track: time delta, speed, offset, where the time goes"),
    "ggv": ("mphub_sym.cli.ggv", "the car's g-g-V envelope: quasi-steady acceleration limits at each speed, by optimisation"),
}


def _version() -> str:
    from mphub_sym import __version__
    return __version__


def build_parser() -> Parser:
    parser = Parser(prog="mphub", description="Multiphysics Hub symbolic core: race car, aero and "
                    "vehicle-bridge interaction from one set of CasADi expressions")
    parser.add_argument("--version", action="version", version=f"mphub {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = importlib.import_module(module_name)
        sp = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(sp)
        sp.add_argument("--debug", action="store_true", help="show the traceback of an internal error")
        sp.set_defaults(_run=module.run)
    return parser


def main(argv=None) -> int:
    """Run ``mphub`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:
            raise UsageError(f"unrecognized arguments: {' '.join(extra)} (see mphub {args.command} --help)",
                             prog=f"mphub {args.command}")
    except UsageError as exc:
        print(f"{exc.prog or 'mphub'}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    name = f"mphub {args.command}"
    from mphub_sym.atomic import ResultFolderError
    try:
        return int(args._run(args) or 0)
    except (UsageError, ResultFolderError) as exc:   # the latter: a folder changed under the run
        print(f"{name}: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:   # the reader of standard output stopped reading: not an error of ours
        from .rules import quiet_stdout
        quiet_stdout()
        return 0
    except KeyboardInterrupt:
        print(f"\n{name}: aborted; nothing was written (earlier results are unchanged)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # an internal error: a bug, reported in one line
        if args.debug:
            traceback.print_exc()
        first = (str(exc).splitlines() or [""])[0]
        print(f"{name}: internal error: {type(exc).__name__}: {first}"
              + ("" if args.debug else "; re-run with --debug for the traceback"), file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
