"""A setup optimum against a single lap solve, and the joint NLP against the outer method, in one process.

    python3 benchmarks/bench_optimize.py                      # berlin_2018, tum-racecar, 3 m, wing + brake split
    python3 benchmarks/bench_optimize.py --track default --step 8 --outer
    python3 benchmarks/bench_optimize.py --tracks rounded_rectangle,handling_track --step 5 --repeat 3
    python3 benchmarks/bench_optimize.py --tracks berlin_2018,modena_2019 --step 3 --repeat 3 --no-warm-up

One track (``--track``): first a warm-up lap and a warm-up optimum (so that both compiled interval
libraries are cached and neither side pays a compile), then ``--repeat`` times: a cold
``solve_lap`` of the start car, and ``ocp.optimize_setup`` with two free parameters (``wing``
0..1 and ``brake_split_f`` 0.4..0.8), which holds the start car's lap, the joint NLP, the optimum
car's warm lap and its sensitivities. The ratio of the medians of their wall times is printed (the
issue's budget: 3). ``--outer`` also times the outer method (L-BFGS-B on the exact sensitivities).

Several tracks (``--tracks A,B``, weights ``--weights``, default 2 and 1): the same free
parameters by the joint NLP over every track and by the outer method, a warm-up optimum of each
(``--no-warm-up`` when the libraries are cached from an earlier run), then ``--repeat`` times each
in turn. Prints the medians of wall and CPU time (this process's, and with ``--workers N`` the
outer method's laps on a Dask LocalCluster of ``N`` processes, whose CPU time is added), IPOPT's iterations of the joint NLP, L-BFGS-B's iterations and lap evaluations, each
optimum and the difference of the objectives.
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


def _interleaved(solve: dict, repeat: int) -> dict:
    """``{name: [(result, wall_s, cpu_s), ...]}``: ``repeat`` rounds, each running every one of
    ``solve`` in turn (so that a change of the shared machine's load falls on all of them)."""
    runs = {k: [] for k in solve}
    for _ in range(max(1, repeat)):
        for k, run in solve.items():
            runs[k].append(timed(run))
    return runs


def one_track(args, car) -> dict:
    """The one-track optimum against a single lap solve (and the outer method with ``--outer``)."""
    import ocp
    from ocp.studies.optimize import optimize_setup

    track = ocp.load_track(args.track)
    solve = {"lap": lambda: ocp.solve_lap(track, car, step_m=args.step),
             "optimize": lambda: optimize_setup(track, car, FREE, step_m=args.step)}
    if args.outer:
        solve["outer"] = lambda: optimize_setup(track, car, FREE, step_m=args.step, method="outer")
    for k in ("lap", "optimize") if not args.no_warm_up else ():
        solve[k]()                                                   # warm-up: both compiled libraries cached
    runs = _interleaved(solve, args.repeat)
    med = {k: (statistics.median(r[1] for r in rs), statistics.median(r[2] for r in rs)) for k, rs in runs.items()}
    lap, opt = runs["lap"][-1][0], runs["optimize"][-1][0]
    values = {n: round(v["optimum"], 4) for n, v in opt.free.items()}
    (lap_s, lap_cpu), (opt_s, opt_cpu) = med["lap"], med["optimize"]
    print(f"{track.name}, {args.car}, {args.step:g} m ({lap.n_intervals} intervals): lap {lap.lap_time_s:.3f} s in "
          f"{lap_s:.2f} s wall, {lap_cpu:.2f} s CPU ({lap.iterations} iterations)")
    print(f"optimum {values}: lap {opt.tracks[0]['lap_time_s_optimum']:.3f} s, {opt.iterations} joint iterations, "
          f"{opt_s:.2f} s wall = {opt_s / lap_s:.2f} x the lap solve (CPU {opt_cpu / lap_cpu:.2f} x; budget 3 x)")
    figures = {"track": track.name, "step_m": args.step, "repeat": args.repeat, "lap_s": lap_s, "lap_cpu_s": lap_cpu,
               "optimize_s": opt_s, "optimize_cpu_s": opt_cpu, "ratio": opt_s / lap_s, "cpu_ratio": opt_cpu / lap_cpu,
               "lap_iterations": lap.iterations, "joint_iterations": opt.iterations, "optimum": values,
               "lap_time_s_start": opt.tracks[0]["lap_time_s_start"],
               "lap_time_s_optimum": opt.tracks[0]["lap_time_s_optimum"]}
    if args.outer:
        outer, outer_s = runs["outer"][-1][0], med["outer"][0]
        print(f"outer method: {outer.iterations} L-BFGS-B iterations, lap {outer.laps[0].lap_time_s:.3f} s, "
              f"{outer_s:.2f} s = {outer_s / lap_s:.2f} x the lap solve; "
              f"optimum {({n: round(v['optimum'], 4) for n, v in outer.free.items()})}")
        figures.update(outer_s=outer_s, outer_ratio=outer_s / lap_s)
    return figures


def methods(args, car, client=None) -> dict:
    """The joint NLP over several tracks against the outer method (its laps on ``client``'s Dask
    workers when one is given: their CPU time is added to this process's)."""
    from ocp.studies.optimize import optimize_setup

    tracks, weights = args.tracks.split(","), [float(w) for w in args.weights.split(",")]

    def outer():
        before = sum(client.run(time.process_time).values()) if client is not None else 0.0
        opt = optimize_setup(tracks, car, FREE, weights=weights, step_m=args.step, method="outer", client=client)
        opt.times["workers_cpu_s"] = sum(client.run(time.process_time).values()) - before if client else 0.0
        return opt
    solve = {"joint": lambda: optimize_setup(tracks, car, FREE, weights=weights, step_m=args.step, method="joint"),
             "outer": outer}
    for m in solve if not args.no_warm_up else ():
        solve[m]()                                                   # warm-up: the compiled libraries cached
    runs = _interleaved(solve, args.repeat)
    figures = {"tracks": tracks, "weights": weights, "step_m": args.step, "repeat": args.repeat,
               "outer_workers": args.workers}
    for m, rs in runs.items():
        opt = rs[-1][0]
        figures[m] = {"converged": all(r[0].converged for r in rs), "wall_s": statistics.median(r[1] for r in rs),
                      "cpu_s": statistics.median(r[2] + r[0].times.get("workers_cpu_s", 0.0) for r in rs),
                      "objective_s": opt.objective_s,
                      "iterations": opt.iterations, "evaluations": len(opt.history) if m == "outer" else 1,
                      "optimum": {n: v["optimum"] for n, v in opt.free.items()},
                      "laps_s": [t["lap_time_s_optimum"] for t in opt.tracks],
                      "final_lap_iterations": [lap.iterations for lap in opt.laps]}
        f = figures[m]
        print(f"{m:6s} wall {f['wall_s']:8.2f} s  cpu {f['cpu_s']:8.2f} s  objective {f['objective_s']:.5f} s  "
              f"iterations {f['iterations']} ({f['evaluations']} evaluations)  optimum "
              + ", ".join(f"{n} {v:.4f}" for n, v in f["optimum"].items()) + f"  converged {f['converged']}")
    j, o = figures["joint"], figures["outer"]
    figures.update(objective_difference_s=j["objective_s"] - o["objective_s"],
                   wall_ratio_outer_over_joint=o["wall_s"] / j["wall_s"],
                   cpu_ratio_outer_over_joint=o["cpu_s"] / j["cpu_s"])
    print(f"{', '.join(tracks)} at {args.step:g} m: outer / joint = {figures['wall_ratio_outer_over_joint']:.2f} x "
          f"wall, {figures['cpu_ratio_outer_over_joint']:.2f} x CPU; objectives differ by "
          f"{figures['objective_difference_s']:+.2e} s")
    return figures


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="berlin_2018")
    ap.add_argument("--tracks", default=None, metavar="A,B",
                    help="compare the joint NLP and the outer method on these tracks instead")
    ap.add_argument("--weights", default="2,1", help="the tracks' weights (with --tracks)")
    ap.add_argument("--car", default="tum-racecar")
    ap.add_argument("--step", type=float, default=3.0)
    ap.add_argument("--repeat", type=int, default=1, help="timed repeats of each (median)")
    ap.add_argument("--outer", action="store_true", help="also time the outer method on the one track")
    ap.add_argument("--workers", type=int, default=0,
                    help="with --tracks: the outer method's laps on a Dask LocalCluster of this many processes")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="skip the warm-up runs (the compiled libraries are already cached)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    from mphub_sym.params import car_by_name
    car = car_by_name(args.car)
    if args.tracks and args.workers:
        from ocp.studies.sweep.run import local_cluster
        cluster, client = local_cluster(args.workers, dashboard_address=None)
        try:
            figures = methods(args, car, client)
        finally:
            client.close()
            cluster.close()
    else:
        figures = methods(args, car) if args.tracks else one_track(args, car)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(figures, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
