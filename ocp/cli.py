"""``mphub lap``: solve the minimum-lap-time problem and write the racing line.

Kept light at import (the solver is imported when the command runs).
"""
from __future__ import annotations

import argparse
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub lap``."""
    parser.add_argument("--track", default="default", help="track CSV (x_m,y_m,w_tr_right_m,w_tr_left_m) or 'default'")
    parser.add_argument("--car", default="seed", help="car: seed, tum-racecar or a .toml file")
    parser.add_argument("--step", type=float, default=3.0, help="collocation step in m (default 3)")
    parser.add_argument("--out", default="lap_out", help="output folder (default lap_out)")
    parser.add_argument("--smoothing", type=float, default=None,
                        help="periodic smoothing spline s (m^2) of the centre line (default 10 for files, 0 for 'default')")
    parser.add_argument("--warm-start", default=None, help="racing_line.json of an earlier solve as initial guess")
    parser.add_argument("--max-iter", type=int, default=3000, help="IPOPT iteration limit")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--no-compile", action="store_true",
                        help="evaluate the NLP in CasADi's virtual machine instead of compiled C")
    parser.add_argument("--quiet", action="store_true", help="no per-iteration progress")


def _printer(quiet: bool):
    def progress(d: dict) -> None:
        if "stage" in d:
            print(f"  {d['stage']}", flush=True)
        elif not quiet:
            print(f"  iter {d['iteration']:4d}  lap {d['objective']:10.4f} s  inf {d['inf']:9.2e}  "
                  f"{d['elapsed_s']:7.1f} s", flush=True)
    return progress


def run(args) -> int:
    """Solve, write the files, print a summary; exit status 1 when IPOPT did not converge."""
    t0 = time.perf_counter()
    import ocp
    from mphub_sym.params import car_by_name
    try:
        track = ocp.load_track(args.track, smoothing=args.smoothing)
        car = car_by_name(args.car)
        warm = ocp.RacingLine.from_json(args.warm_start) if args.warm_start else None
    except (ValueError, FileNotFoundError) as exc:
        print(f"mphub lap: {exc}", file=sys.stderr)
        return 2
    name = args.car if not args.car.endswith(".toml") else "custom"
    print(f"mphub lap: track {track.name} ({track.length:.0f} m), car {name}, step {args.step} m", flush=True)
    from codegen.c_build import CodegenError
    try:
        result = ocp.solve_lap(track, car, step_m=args.step, warm_start=warm, progress=_printer(args.quiet),
                               car_name=name, max_iter=args.max_iter, compile=not args.no_compile)
    except CodegenError as exc:
        print(f"mphub lap: {exc}", file=sys.stderr)
        return 2
    from ocp.checks import interval_defects
    defects = interval_defects(result)
    paths = ocp.write_outputs(result, args.out, plots=not args.no_plots,
                              extra_summary={"interval_defects": defects})
    wall = time.perf_counter() - t0
    print(f"lap time {result.lap_time_s:.3f} s  status {result.status}  iterations {result.iterations}  "
          f"IPOPT {result.solve_s:.1f} s  build {result.build_s:.1f} s  wall {wall:.1f} s")
    print("largest interval defect (RK4 of the explicit model from each node): "
          + ", ".join(f"{k} {v:.2g}" for k, v in defects["max"].items()) + " (SI units)")
    print(f"wrote {', '.join(sorted(paths))} to {args.out}")
    if not result.success:
        print(f"mphub lap: IPOPT did not converge ({result.status}); best iterate written. "
              f"Worst violations:", file=sys.stderr)
        for v in result.violations[:5]:
            print(f"  {v['kind']:40s} at s = {v['s_m']:8.1f} m: {v['value']:.3g}", file=sys.stderr)
        return 1
    return 0
