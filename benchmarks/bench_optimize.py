"""A setup optimum against a single lap solve, in one process.

    python3 benchmarks/bench_optimize.py                      # berlin_2018, tum-racecar, 3 m, wing + brake split
    python3 benchmarks/bench_optimize.py --track default --step 8 --outer

First a warm-up lap and a warm-up optimum (so that both compiled interval libraries are cached and
neither side pays a compile), then ``--repeat`` times: a cold ``solve_lap`` of the start car, and
``ocp.optimize_setup`` with two free parameters (``wing`` 0..1 and ``brake_split_f`` 0.4..0.8),
which holds the start car's lap, the joint NLP, the optimum car's warm lap and its
sensitivities. The ratio of the medians of their wall times is printed (the issue's budget: 3).
``--outer`` also times the outer method (L-BFGS-B on the exact sensitivities) on the same track.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="berlin_2018")
    ap.add_argument("--car", default="tum-racecar")
    ap.add_argument("--step", type=float, default=3.0)
    ap.add_argument("--repeat", type=int, default=1, help="timed repeats of each (median)")
    ap.add_argument("--outer", action="store_true", help="also time the outer method on the same track")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    import ocp
    from mphub_sym.params import car_by_name
    from ocp.studies.optimize import optimize_setup

    track = ocp.load_track(args.track)
    car = car_by_name(args.car)
    free = {"wing": (0.0, 1.0), "brake_split_f": (0.4, 0.8)}
    ocp.solve_lap(track, car, step_m=args.step)                      # warm-up: compiled library cached
    optimize_setup(track, car, free, step_m=args.step)               # warm-up: the joint library cached
    laps, opts, outers = [], [], []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        lap = ocp.solve_lap(track, car, step_m=args.step)
        laps.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        opt = optimize_setup(track, car, free, step_m=args.step)
        opts.append(time.perf_counter() - t0)
        if args.outer:
            t0 = time.perf_counter()
            outer = optimize_setup(track, car, free, step_m=args.step, method="outer")
            outers.append(time.perf_counter() - t0)
    lap_s, opt_s = statistics.median(laps), statistics.median(opts)
    values = {n: round(v["optimum"], 4) for n, v in opt.free.items()}
    print(f"{track.name}, {args.car}, {args.step:g} m ({lap.n_intervals} intervals): lap {lap.lap_time_s:.3f} s in "
          f"{lap_s:.2f} s ({lap.iterations} iterations)")
    print(f"optimum {values}: lap {opt.tracks[0]['lap_time_s_optimum']:.3f} s, {opt.iterations} joint iterations, "
          f"{opt_s:.2f} s = {opt_s / lap_s:.2f} x the lap solve (budget 3 x)")
    figures = {"track": track.name, "step_m": args.step, "lap_s": lap_s, "optimize_s": opt_s,
               "ratio": opt_s / lap_s, "optimum": values, "lap_time_s_optimum": opt.tracks[0]["lap_time_s_optimum"]}
    if outers:
        outer_s = statistics.median(outers)
        lap_outer = outer.tracks[0]["lap_time_s_optimum"]
        print(f"outer method: {outer.iterations} L-BFGS-B iterations, lap {lap_outer:.3f} s, "
              f"{outer_s:.2f} s = {outer_s / lap_s:.2f} x the lap solve; "
              f"optimum {({n: round(v['optimum'], 4) for n, v in outer.free.items()})}")
        figures.update(outer_s=outer_s, outer_ratio=outer_s / lap_s)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(figures, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
