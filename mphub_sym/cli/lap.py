"""``mphub lap``: solve the minimum-lap-time problem and write the racing line.

Every input is checked before any work (:func:`lap_inputs`, shared with ``mphub demo``); the
result is written as one set (``ocp.write_outputs``): a converged lap replaces ``--out``, one that
did not converge (or was interrupted) goes to ``OUT/unconverged/``. Exit status 0 solved, 1 not
converged, 2 bad input, 130 interrupted.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

from .rules import (EXIT_INTERRUPTED, EXIT_NOT_CONVERGED, EXIT_OK, Interrupts, UsageError, input_file,
                    integer, lap_progress, output_folder, real, say, warn)

__all__ = ["add_arguments", "run", "add_track_arguments", "add_step_argument", "load_track_arg",
           "load_car_arg", "LapInputs"]


def add_track_arguments(parser: argparse.ArgumentParser) -> None:
    """``--track``, ``--smoothing``, ``--allow-crossings``, ``--clip-inner-width`` (lap, demo)."""
    parser.add_argument("--track", default="default",
                        help="a shipped circuit by name (mphub tracks lists them, e.g. Spa, berlin_2018), "
                             "'default' (the embedded circuit) or a CSV file x_m,y_m,w_tr_right_m,w_tr_left_m")
    parser.add_argument("--smoothing", type=real("--smoothing", 0, 1e6, unit="m^2"), default=None,
                        help="periodic smoothing spline s (m^2) of the centre line (default 10 for surveyed "
                             "tracks, 0 for 'default')")
    parser.add_argument("--allow-crossings", action="store_true", default=None,
                        help="accept a centre line that crosses itself (a figure-eight with an overpass)")
    parser.add_argument("--clip-inner-width", action="store_true", default=None,
                        help="where a corner is tighter than its inner half-width, clip that width to "
                             "0.9 times the corner radius")


def add_step_argument(parser: argparse.ArgumentParser, *names: str) -> None:
    from ocp.solver.lap import STEP_RANGE_M
    lo, hi = STEP_RANGE_M
    parser.add_argument(*(names or ("--step",)), dest="step", default=3.0,
                        type=real("--step", lo, hi, unit="m",
                                  why="longer intervals cut corners, shorter ones only cost time"),
                        help=f"collocation interval length in m, {lo:g} to {hi:g} (default 3)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub lap``."""
    add_track_arguments(parser)
    parser.add_argument("--car", default="seed", help="car: seed, tum-racecar or a .toml file (mphub car --show seed)")
    add_step_argument(parser, "--step")
    parser.add_argument("--out", default="lap_out", help="output folder (default lap_out)")
    parser.add_argument("--warm-start", default=None, metavar="JSON",
                        help="racing_line.json of an earlier solve as initial guess")
    parser.add_argument("--max-iter", type=integer("--max-iter", 0, 100_000), default=3000,
                        help="IPOPT iteration limit (default 3000)")
    parser.add_argument("--tol", type=real("--tol", 1e-10, 1e-2,
                                           why="below 1e-10 IPOPT cannot get there in floating point, above 1e-2 the "
                                               "lap is not an optimum"),
                        default=1e-6, help="IPOPT's convergence tolerance (default 1e-6). A looser one, e.g. 1e-3, "
                                           "stops sooner with the lap near the optimum (berlin_2018: 25 iterations "
                                           "instead of 38, 6e-6 off) with its multipliers less converged (--sensitivities "
                                           "checks the KKT residual and says when that makes them unreliable)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--no-compile", action="store_true",
                        help="evaluate the NLP in CasADi's virtual machine instead of compiled C")
    parser.add_argument("--quiet", action="store_true", help="no per-iteration progress")
    from ocp.output.telemetry import DEFAULT_RATE_HZ, RATE_RANGE_HZ
    parser.add_argument("--rate", nargs="?", const=DEFAULT_RATE_HZ, default=None, metavar="HZ",
                        type=real("--rate", *RATE_RANGE_HZ, unit="Hz",
                                  why="below 1 Hz a corner is one sample, above 10 kHz the files only grow"),
                        help=f"also write the lap over time at HZ samples a second (default {DEFAULT_RATE_HZ:g}): "
                             f"telemetry.csv and telemetry.mf4 (ASAM MDF 4), {RATE_RANGE_HZ[0]:g} to "
                             f"{RATE_RANGE_HZ[1]:g} Hz")
    parser.add_argument("--sensitivities", nargs="?", const="", default=None, metavar="MAP_PARAM",
                        type=_car_parameter,
                        help="also write the lap time's derivatives to every car parameter (sensitivities.json, "
                             ".csv, plots) and print the top 10; MAP_PARAM names the parameter of the track map "
                             "(default: the top-ranked one)")
    parser.add_argument("--kinds", type=_kinds, default=None, metavar="LIST",
                        help="with --sensitivities: the parameter kinds to print and plot, setup first, e.g. "
                             "setup,environment,model or all (default setup: what a team changes; every "
                             "parameter is in sensitivities.json and .csv whatever this says)")


def _car_parameter(text: str) -> str:
    """``--sensitivities`` argument: a car parameter's name (or empty: the top-ranked one)."""
    from mphub_sym.params import CarParams
    if text and text not in CarParams.names():
        raise argparse.ArgumentTypeError(f"unknown car parameter {text!r} (mphub car --show seed lists them)")
    return text


def _kinds(text: str) -> tuple[str, ...]:
    """``--kinds`` argument: a comma-separated list of parameter kinds, or ``all``."""
    from ocp.studies.sensitivities import parse_kinds
    try:
        return parse_kinds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def load_track_arg(args):
    """The track of ``--track`` and its options, or :class:`UsageError` naming the problem."""
    import ocp
    try:
        return ocp.load_track(args.track, smoothing=args.smoothing, allow_crossings=args.allow_crossings,
                              clip_inner_width=args.clip_inner_width)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--track: {exc}") from None


def load_car_arg(text: str):
    """``(car, label, source file or None)`` of ``--car``, or :class:`UsageError`."""
    from mphub_sym.params import CAR_NAMES, car_by_name, named_car
    if named_car(text) is None:
        p = Path(text)
        if not text.strip():
            raise UsageError(f"--car is empty: use one of {', '.join(CAR_NAMES)} or a .toml file")
        if p.is_dir():
            raise UsageError(f"--car {text} is a directory, not a .toml car file")
        if not text.endswith(".toml") and not p.exists():
            raise UsageError(f"--car: unknown car {text!r}: use one of {', '.join(CAR_NAMES)} or a .toml file")
        input_file(text, "--car")
    try:
        car = car_by_name(text)
    except ValueError as exc:
        raise UsageError(f"--car: {exc}") from None
    if named_car(text):
        return car, named_car(text), None
    return car, Path(text).stem, str(Path(text).resolve())


def load_warm_start(path: str | None, track, out: Path):
    """The ``--warm-start`` racing line (validated against ``mphub.racing_line/2`` or ``/1``), or None."""
    if path is None:
        return None
    import ocp
    from ocp.formats.racing_line import RacingLineError
    input_file(path, "--warm-start")
    try:
        line = ocp.RacingLine.from_json(path)
    except (RacingLineError, OSError) as exc:
        raise UsageError(f"--warm-start: {exc}") from None
    if line.s_m[-1] > track.length * 1.05:
        raise UsageError(f"--warm-start {path}: its line is {line.s_m[-1]:.0f} m long but the track is "
                         f"{track.length:.0f} m: it belongs to another track")
    p = Path(path).resolve()
    if p.parent == out or out in p.parents:
        warn(f"note: the warm start {path} lies in the output folder; it has been read, and a converged "
             f"result of this run will replace it (an unconverged one goes to {out / 'unconverged'})")
    return line


@dataclass
class LapInputs:
    """Everything ``mphub lap`` needs, checked."""

    out: Path
    track: object
    car: object
    car_label: str
    car_source: str | None
    warm: object
    n_intervals: int


def lap_inputs(args) -> LapInputs:
    """Check every input of ``mphub lap`` before any work; :class:`UsageError` on the first problem."""
    import ocp
    from ocp.output.lap_files import LAP_FILES, LAP_KINDS
    if args.kinds is not None and args.sensitivities is None:
        raise UsageError("--kinds chooses the sensitivities shown: it needs --sensitivities")
    out = output_folder(args.out, kinds=LAP_KINDS, names=LAP_FILES)
    track = load_track_arg(args)
    car, label, source = load_car_arg(args.car)
    try:
        n = ocp.check_lap_inputs(track, car, args.step, args.max_iter)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    warm = load_warm_start(args.warm_start, track, out)
    return LapInputs(out, track, car, label, source, warm, n)


def _report_failure(result) -> None:
    warn(f"mphub lap: IPOPT did not converge ({result.status}). Worst violations:")
    for v in result.violations[:5]:
        warn(f"  {v['kind']:40s} at s = {v['s_m']:8.1f} m: {v['value']:.3g}")


def run(args) -> int:
    """Solve, write the files, print a summary; see the module docstring for the exit status."""
    t0 = time.perf_counter()
    inp = lap_inputs(args)
    import ocp
    from mphub_sym.c_build import CodegenError
    from ocp.solver.checks import interval_defects

    say(f"mphub lap: track {inp.track.name} ({inp.track.length:.0f} m), car {inp.car_label}, step {args.step:g} m "
        f"({inp.n_intervals} intervals)")
    with Interrupts("lap") as stop:
        try:
            result = ocp.solve_lap(inp.track, inp.car, step_m=args.step, warm_start=inp.warm,
                                   progress=lap_progress(args.quiet), car_name=inp.car_label,
                                   max_iter=args.max_iter, tol=args.tol, compile=not args.no_compile, should_stop=stop,
                                   car_source=inp.car_source)
        except CodegenError as exc:
            raise UsageError(str(exc).splitlines()[0] + " (or solve without compiling: --no-compile)") from None
        stop.check()
        defects = interval_defects(result)
        extra = {"interval_defects": defects, "ipopt_tol": args.tol}
        if result.stopped:
            extra["stopped_by"] = "Ctrl-C (interrupted by the user)"
        if args.sensitivities is not None:
            from ocp.studies.sensitivities import DEFAULT_KINDS, report_lines, write_outputs_with_sensitivities
            kinds = args.kinds or DEFAULT_KINDS
            paths, sens = write_outputs_with_sensitivities(result, inp.out, plots=not args.no_plots, extra_summary=extra,
                                                           map_parameter=args.sensitivities or None,
                                                           telemetry_hz=args.rate, kinds=kinds)
            for line in report_lines(sens, kinds=kinds) if sens is not None else ["no sensitivities: no multipliers"]:
                say(line)
        else:
            paths = ocp.write_outputs(result, inp.out, plots=not args.no_plots, extra_summary=extra,
                                      telemetry_hz=args.rate)
    where = next(iter(paths.values())).parent
    wall = time.perf_counter() - t0
    say(f"lap time {result.lap_time_s:.3f} s  status {result.status}  iterations {result.iterations}  "
        f"IPOPT {result.solve_s:.1f} s  build {result.build_s:.1f} s  wall {wall:.1f} s")
    say("largest interval defect (RK4 of the explicit model from each node): "
        + ", ".join(f"{k} {v:.2g}" for k, v in defects["max"].items()) + " (SI units)")
    say(f"wrote {', '.join(sorted(paths))} to {where}" + (" (no plots: --no-plots)" if args.no_plots else ""))
    if result.stopped:
        warn(f"mphub lap: interrupted after {result.iterations} iterations; the best iterate was written to {where} "
             f"as unconverged" + (" (the converged lap in the folder is unchanged)" if where != inp.out else ""))
        return EXIT_INTERRUPTED
    if not result.success:
        _report_failure(result)
        warn(f"mphub lap: the best iterate was written to {where} as unconverged")
        return EXIT_NOT_CONVERGED
    return EXIT_OK
