"""``mphub optimize``: the setup with the least (weighted) lap time on one or several tracks.

``--free NAME=LO:HI`` (repeated) names the setup fields to optimise within their bounds (``wing``
for the level of the car's aero map). ``--method joint`` (the default where it can): the free
parameters are variables of one NLP holding every track's lap, one solve. ``--method outer``: an
L-BFGS-B on the weighted sum of lap times with the exact sensitivities as gradient, each track's
lap warm-started from its previous one (on ``--workers`` Dask processes, as ``mphub sweep`` does).
Writes ``optimize.json``, ``car.toml`` (the optimum car, usable as ``--car``), ``laps/TRACK/`` (each
optimum racing line) and ``optimize_gain.png`` into ``--out`` as one set
(``ocp.studies.optimize_output``).

Refused before any work (exit 2, one line): an unknown name, a field of another kind than setup,
a bound outside the field's range, LO >= HI, weights that do not match the tracks. Ctrl-C keeps
the best point found (written to ``OUT/unconverged``, exit 130) and a re-run with the same free
parameters continues from it. Exit status 0 converged, 1 not converged, 2 bad input, 130
interrupted.
"""
from __future__ import annotations

import argparse
import contextlib
import time

from .rules import (EXIT_INTERRUPTED, EXIT_NOT_CONVERGED, EXIT_OK, Interrupts, UsageError, integer, lap_progress,
                    output_folder, say, warn)

__all__ = ["add_arguments", "run", "parse_free"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub optimize``."""
    from .lap import add_step_argument
    parser.add_argument("--track", action="append", required=True, metavar="TRACK",
                        help="a shipped circuit by name, 'default' or a CSV file; repeat for several tracks")
    parser.add_argument("--weights", default=None, metavar="W,...",
                        help="one positive weight per track (default all 1): the objective is sum w_i T_i")
    parser.add_argument("--car", default="seed", help="the starting car: seed, tum-racecar or a .toml file")
    parser.add_argument("--free", action="append", required=True, type=parse_free, metavar="NAME=LO:HI",
                        help="a setup field to optimise within [LO, HI] (wing: the aero map's level); repeat")
    add_step_argument(parser, "--step")
    parser.add_argument("--out", default="optimize_out", help="output folder (default optimize_out)")
    parser.add_argument("--method", choices=("auto", "joint", "outer"), default="auto",
                        help="joint: the parameters as variables of one NLP holding every track's lap; outer: "
                             "L-BFGS-B on the exact sensitivities, a warm lap per track and step; auto (default): "
                             "joint where every free parameter can be a variable")
    parser.add_argument("--workers", type=integer("--workers", 0, 256), default=0,
                        help="Dask worker processes for the outer method's laps of several tracks (default 0: in "
                             "this process; the joint method uses none)")
    parser.add_argument("--max-iter", type=integer("--max-iter", 1, 100_000), default=3000,
                        help="IPOPT iteration limit of each lap (default 3000)")
    parser.add_argument("--no-plots", action="store_true", help="skip optimize_gain.png")
    parser.add_argument("--quiet", action="store_true", help="no per-iteration progress")


def parse_free(text: str) -> tuple[str, float, float]:
    """``NAME=LO:HI`` as ``(name, lo, hi)``; argparse's one-line refusal otherwise."""
    name, eq, rest = text.partition("=")
    lo, colon, hi = rest.partition(":")
    try:
        if not (eq and colon and name.strip()):
            raise ValueError
        return name.strip(), float(lo), float(hi)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=LO:HI (e.g. wing=0:1)") from None


def _weights(text, n: int):
    if text is None:
        return None
    try:
        w = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"--weights {text}: not a comma-separated list of numbers") from None
    if len(w) != n:
        raise UsageError(f"--weights {text}: {len(w)} weights for {n} track{'s' * (n > 1)}; give one per --track")
    if not all(x > 0 and x < float("inf") for x in w):
        raise UsageError(f"--weights {text}: every weight must be a positive finite number")
    return w


def _inputs(args):
    """Every input checked before any work: ``(out, tracks, car, base, free, weights)``."""
    import ocp
    from ocp.studies.optimize import check_free, resolve_method
    from ocp.studies.optimize_output import OPTIMIZE_FILES
    from mphub_sym.params import named_car

    from .lap import load_car_arg
    out = output_folder(args.out, kinds=("mphub.optimize/1",), names=OPTIMIZE_FILES)
    tracks = []
    for text in args.track:
        try:
            tracks.append(ocp.load_track(text))
        except (OSError, ValueError) as exc:
            raise UsageError(f"--track {text}: {exc}") from None
    if len({t.name for t in tracks}) < len(tracks):
        raise UsageError("--track: a track is given twice")
    car, label, source = load_car_arg(args.car)
    base = named_car(label) or _base_of(source)
    names = [n for n, _, _ in args.free]
    if len(set(names)) < len(names):
        raise UsageError(f"--free: {next(n for n in names if names.count(n) > 1)} is given twice")
    try:
        free = check_free({n: (lo, hi) for n, lo, hi in args.free}, car)
    except ValueError as exc:
        raise UsageError(f"--free: {exc}") from None
    try:
        args.method = resolve_method(args.method, list(free))
    except ValueError as exc:
        raise UsageError(f"--method {args.method}: {exc}") from None
    try:
        for tr in tracks:
            ocp.check_lap_inputs(tr, car, args.step, args.max_iter)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return out, tracks, car, base, free, _weights(args.weights, len(tracks))


def _base_of(source) -> str:
    """The named car a car file starts from (its ``base``, default seed)."""
    from mphub_sym.params import named_car, read_toml_file
    data, _ = read_toml_file(source, "car file")
    data = data.get("car", data)
    return named_car(data.get("base", "seed")) or "seed"


def _progress(quiet: bool):
    lap = lap_progress(quiet=True)

    def progress(info: dict) -> None:
        if "stage" in info:
            lap(info)
        elif "values" in info:
            values = ", ".join(f"{k} {v:.5g}" for k, v in info["values"].items())
            say(f"  outer {info['iteration']:3d}  objective {info['objective_s']:10.4f} s  {values}  "
                f"{info['elapsed_s']:6.1f} s")
        elif not quiet and info.get("iteration", 0) % 5 == 0:
            say(f"  joint iter {info['iteration']:4d}  objective {info['objective']:10.4f}  "
                f"violation {info['inf']:8.2e}  {info['elapsed_s']:6.1f} s")
    return progress


def run(args) -> int:
    """Check, optimise, write, summarise; see the module docstring for the exit status."""
    t0 = time.perf_counter()
    out, tracks, car, base, free, weights = _inputs(args)
    from ocp.studies.optimize import optimize_setup
    from ocp.studies.optimize_output import resume_point, write_optimum

    start = resume_point(out, list(free))
    say(f"mphub optimize: {', '.join(t.name for t in tracks)}, car {args.car}, step {args.step:g} m, free "
        + ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, (lo, hi) in free.items())
        + (f"; continuing from {out}'s " + ", ".join(f"{n} = {v:.6g}" for n, v in start.items()) if start else ""))
    with Interrupts("optimize", what="stopping at the next iteration and keeping the best point found") as stop, \
            _client(args.workers if args.method == "outer" else 0, len(tracks)) as client:
        opt = optimize_setup(tracks, car, free, weights=weights, step_m=args.step, start=start,
                             method=args.method, progress=_progress(args.quiet), should_stop=stop,
                             max_iter=args.max_iter, client=client)
        stop.check()
        where = write_optimum(opt, out, base, plots=not args.no_plots)
    for t in opt.tracks:
        a, b = t["lap_time_s_start"], t["lap_time_s_optimum"]
        gain = f"gain {a - b:+.3f} s" if a is not None and b is not None else "not converged"
        say(f"  {t['track']:24s} start {_s(a)}  optimum {_s(b)}  {gain}  (weight {t['weight']:g})")
    for n, v in opt.free.items():
        say(f"  {n:16s} {v['start']:.6g} -> {v['optimum']:.6g} {v['unit']}  in [{v['lo']:g}, {v['hi']:g}]  "
            f"dT/dp {v['dT_dp']:+.4g} s/{v['unit']}")
    say(f"objective {opt.objective_s:.3f} s  {opt.method}  iterations {opt.iterations}  "
        f"wall {time.perf_counter() - t0:.1f} s; wrote optimize.json, car.toml, laps/ to {where}")
    if opt.stopped:
        warn(f"mphub optimize: interrupted; the best point found was written to {where}; run the same command "
             f"again to continue from it")
        return EXIT_INTERRUPTED
    if not opt.converged:
        warn(f"mphub optimize: did not converge; the best point found was written to {where}")
        return EXIT_NOT_CONVERGED
    return EXIT_OK


def _s(t) -> str:
    return f"{t:9.3f} s" if t is not None else "        - s"


@contextlib.contextmanager
def _client(workers: int, n_tracks: int):
    """A Dask LocalCluster's client for several tracks' laps (its workers ignore Ctrl-C, which the
    search handles, as ``mphub sweep``'s do), or None."""
    if workers == 0 or n_tracks < 2:
        yield None
        return
    from ocp.studies.sweep.run import local_cluster, workers_ignore_sigint
    with workers_ignore_sigint():
        cluster, client = local_cluster(workers, dashboard_address=None)
        try:
            yield client
        finally:
            client.close()
            cluster.close()
