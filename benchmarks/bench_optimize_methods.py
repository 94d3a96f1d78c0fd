"""The joint multi-track NLP against the outer method, on the same tracks and free parameters.

    python3 benchmarks/bench_optimize_methods.py                                  # rounded_rectangle + handling_track, 5 m
    python3 benchmarks/bench_optimize_methods.py --tracks berlin_2018,modena_2019 --step 3

tum-racecar with ``wing`` 0..1 and ``brake_split_f`` 0.4..0.8 free, weights 2 and 1. A warm-up
optimum of each method first (so that the compiled interval libraries are cached), then
``--repeat`` times each method in turn (``ocp.optimize_setup`` with ``method="joint"`` and
``"outer"``, in this process; ``--no-warm-up`` when the libraries are cached from an earlier run). Prints the medians of wall and CPU time (this process's), IPOPT's
iterations of the joint NLP, L-BFGS-B's iterations and evaluations of the outer method (and the
IPOPT iterations of its laps), each optimum and the difference of the objectives.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

FREE = {"wing": (0.0, 1.0), "brake_split_f": (0.4, 0.8)}


def timed(run):
    """``run()``'s result, wall and CPU seconds."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = run()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", default="rounded_rectangle,handling_track")
    ap.add_argument("--weights", default="2,1")
    ap.add_argument("--step", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats of each method (median)")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="skip the warm-up optimum of each method (the compiled libraries are already cached)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    import mphub_sym as ms
    from ocp.studies.optimize import optimize_setup

    tracks, weights = args.tracks.split(","), [float(w) for w in args.weights.split(",")]
    car = ms.tum_racecar()
    solve = {m: (lambda m=m: optimize_setup(tracks, car, FREE, weights=weights, step_m=args.step, method=m))
             for m in ("joint", "outer")}
    for m in solve if not args.no_warm_up else ():
        solve[m]()                                                   # warm-up: the compiled libraries cached
    runs = {m: [] for m in solve}
    for _ in range(max(1, args.repeat)):
        for m in solve:
            runs[m].append(timed(solve[m]))
    figures = {"tracks": tracks, "weights": weights, "step_m": args.step, "repeat": args.repeat}
    for m, rs in runs.items():
        opt = rs[-1][0]
        laps = [lap.iterations for lap in opt.laps]
        figures[m] = {"converged": all(r[0].converged for r in rs), "wall_s": statistics.median(r[1] for r in rs),
                      "cpu_s": statistics.median(r[2] for r in rs), "objective_s": opt.objective_s,
                      "iterations": opt.iterations, "evaluations": len(opt.history) if m == "outer" else 1,
                      "optimum": {n: v["optimum"] for n, v in opt.free.items()},
                      "laps_s": [t["lap_time_s_optimum"] for t in opt.tracks], "final_lap_iterations": laps}
        f = figures[m]
        print(f"{m:6s} wall {f['wall_s']:8.2f} s  cpu {f['cpu_s']:8.2f} s  objective {f['objective_s']:.5f} s  "
              f"iterations {f['iterations']} ({f['evaluations']} evaluations)  optimum "
              + ", ".join(f"{n} {v:.4f}" for n, v in f["optimum"].items()) + f"  converged {f['converged']}")
    j, o = figures["joint"], figures["outer"]
    figures["objective_difference_s"] = j["objective_s"] - o["objective_s"]
    figures["wall_ratio_outer_over_joint"] = o["wall_s"] / j["wall_s"]
    figures["cpu_ratio_outer_over_joint"] = o["cpu_s"] / j["cpu_s"]
    print(f"{', '.join(tracks)} at {args.step:g} m: outer / joint = {figures['wall_ratio_outer_over_joint']:.2f} x wall, "
          f"{figures['cpu_ratio_outer_over_joint']:.2f} x CPU; objectives differ by "
          f"{figures['objective_difference_s']:+.2e} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(figures, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
