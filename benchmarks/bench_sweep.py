"""Setup-sweep benchmark: laps per minute of a 16-point (or 8-point) grid, a serial loop against Dask
LocalClusters of 1 and 2 worker processes (same run, ratios printed), IPOPT iterations cold and
warm-started, peak memory per worker.

    python3 benchmarks/bench_sweep.py                        # handling_track, 3 m, m x Cl 4 x 4
    python3 benchmarks/bench_sweep.py --track Spa --step 5 --repeat 1
    python3 benchmarks/bench_sweep.py --json bench_sweep.json
    python3 benchmarks/bench_sweep.py --berlin --repeat 1      # tum-racecar, berlin_2018 3 m, 8 points

Every configuration solves the same 16 points in the same warm-start order (the sweep's tree:
each point from a solved neighbour, primal-dual on the same grid). The serial loop calls the
worker's task (``ocp.studies.sweep.worker.solve_point``) in this process and writes each point's folder
as the sweep does; the clusters run ``ocp.sweep`` into a fresh folder after each worker has made
a zero-iteration solve (imports, model Functions, the compiled library loaded: what this process
has done in the cold pass); the cluster start-up and that warm-up are reported apart. A cold pass (every point from the
quasi-steady initial guess) first fills the compile cache and gives the cold iterations.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

SPEC = {"car": "seed", "tracks": ["handling_track"], "step_m": 3.0,
        "vary": {"m": "1200:1500:4", "Cl": "0.8:1.4:4"}}
BERLIN = {"car": "tum-racecar", "tracks": ["berlin_2018"], "step_m": 3.0,
          "vary": {"m": "1150:1300:4", "Cl": "1.5:1.7:2"}}
"""A realistic sweep (``--berlin``): tum-racecar on berlin_2018 at 3 m, mass x downforce 4 x 2."""


def _peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2


def _tasks(plan, warm_of):
    from ocp.studies.sweep.worker import PointTask
    for p in sorted(plan.points, key=lambda q: (q.depth, q.index)):
        yield p, PointTask.of(plan, p, warm_of(p))


def serial(plan, warm: bool) -> dict:
    """The points one after the other in this process (warm: from the parent's result)."""
    from ocp.studies.sweep import store
    from ocp.studies.sweep.worker import WarmStart, solve_point
    solved = {}
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        for p, task in _tasks(plan, lambda p: solved.get(p.parent) if warm else None):
            res = solve_point(task)
            store.write_point(out, p, res)
            if res["success"]:
                solved[p.index] = WarmStart.from_result(res, p.folder)
            solved.setdefault(("it", res["warm_start"]), []).append(res["iterations"])
            solved.setdefault("ok", []).append(res["success"])
        wall = time.perf_counter() - t0
    return {"wall_s": wall, "laps_per_min": len(plan.points) / wall * 60, "converged": sum(solved["ok"]),
            "iterations": {k[1]: v for k, v in solved.items() if isinstance(k, tuple)}}


def warm_up(track, step_m: float, car: str) -> float:
    """A zero-iteration solve: imports the solver, builds the model Functions and loads the
    compiled library in this process (what a fresh worker's first point pays); returns its s."""
    t0 = time.perf_counter()
    import ocp
    from mphub_sym.params import car_by_name
    ocp.solve_lap(track, car_by_name(car), step_m=step_m, max_iter=0)
    return time.perf_counter() - t0


def on_cluster(spec, plan, workers: int) -> dict:
    """``ocp.sweep`` on the LocalCluster ``mphub sweep`` starts (``local_cluster`` inside
    ``workers_ignore_sigint``) of ``workers`` processes, started and warmed up first."""
    import ocp
    from ocp.studies.sweep.run import local_cluster, workers_ignore_sigint
    t0 = time.perf_counter()
    with workers_ignore_sigint():
        cluster, client = local_cluster(workers, dashboard_address="127.0.0.1:0")
        try:
            client.wait_for_workers(workers)
            start = time.perf_counter() - t0
            first = client.run(warm_up, next(iter(plan.tracks.values())), float(plan.spec.step_m), spec["car"])
            with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
                t1 = time.perf_counter()
                df = ocp.sweep(spec, client, out=Path(tmp) / "out", plots=False)
                wall = time.perf_counter() - t1
            rss = client.run(_peak_rss_gb)
        finally:
            client.close()
            cluster.close()
    return {"wall_s": wall, "start_s": start, "warm_up_s": max(first.values()), "laps_per_min": len(df) / wall * 60,
            "converged": int(df["converged"].sum()),
            "iterations": {k: df.loc[df["warm_start"] == k, "iterations"].astype(int).tolist()
                           for k in ("cold", "primal-dual")},
            "peak_rss_gb_per_worker": sorted(rss.values()), "workers_used": int(df["worker"].nunique())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default=None, help=f"default {SPEC['tracks'][0]} ({BERLIN['tracks'][0]} with --berlin)")
    ap.add_argument("--step", type=float, default=SPEC["step_m"])
    ap.add_argument("--berlin", action="store_true",
                    help="the realistic sweep: tum-racecar on berlin_2018, m x Cl 4 x 2 (8 points)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each warm configuration, in rotated order (medians printed)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()
    import ocp
    from ocp.studies.sweep.spec import plan as make_plan
    base = BERLIN if args.berlin else SPEC
    spec = {**base, "tracks": [args.track or base["tracks"][0]], "step_m": args.step}
    plan = make_plan(ocp.studies.sweep.spec.spec_from_dict(spec))
    n = len(plan.points)
    print(f"{n} points on {spec['tracks'][0]} at {args.step:g} m: {', '.join(f'{k} {v}' for k, v in spec['vary'].items())}")
    cold = serial(plan, warm=False)
    print(f"cold serial pass (fills the compile cache): {cold['wall_s']:.1f} s, median iterations "
          f"{statistics.median(cold['iterations']['cold']):g}")
    configs = {"serial": lambda: serial(plan, warm=True), "cluster_1": lambda: on_cluster(spec, plan, 1),
               "cluster_2": lambda: on_cluster(spec, plan, 2)}
    runs = {k: [] for k in configs}
    order = list(configs)
    for r in range(args.repeat):   # rotated order: a drifting machine load hits every configuration alike
        for k in order[r % 3:] + order[:r % 3]:
            runs[k].append(configs[k]())
    med = {k: statistics.median(r["laps_per_min"] for r in v) for k, v in runs.items()}
    warm_it = [i for r in runs["cluster_2"] for i in r["iterations"]["primal-dual"]]
    cold_it = cold["iterations"]["cold"]
    rss = max(g for r in runs["cluster_2"] for g in r["peak_rss_gb_per_worker"])
    print(f"{'run':<26}{'laps/min (median)':>18}{'ratio to serial':>17}{'converged':>11}")
    for k, label in (("serial", "serial loop, warm"), ("cluster_1", "LocalCluster, 1 worker"),
                     ("cluster_2", "LocalCluster, 2 workers")):
        conv = min(r["converged"] for r in runs[k])
        print(f"{label:<26}{med[k]:>18.1f}{med[k] / med['serial']:>17.2f}{conv:>8}/{n}")
    print(f"cold serial pass: {n / cold['wall_s'] * 60:.1f} laps/min")
    print(f"not in laps/min: cluster start-up median {statistics.median(r['start_s'] for r in runs['cluster_2']):.1f} s "
          f"(2 workers), then a fresh worker's warm-up (imports, model Functions, library load) median "
          f"{statistics.median(r['warm_up_s'] for r in runs['cluster_2']):.1f} s")
    ratio = statistics.median(warm_it) / statistics.median(cold_it)
    print(f"IPOPT iterations: cold median {statistics.median(cold_it):g} (all {n} points cold), warm-started median "
          f"{statistics.median(warm_it):g} ({ratio:.0%} of cold)")
    print(f"peak memory per worker (2 workers): {rss:.2f} GB; this process (serial loops): {_peak_rss_gb():.2f} GB")
    if args.json:
        from mphub_sym.atomic import atomic_write_text
        atomic_write_text(args.json, json.dumps({"spec": spec, "cold": cold, "runs": runs, "median_laps_per_min": med,
                                                 "iterations_ratio": ratio}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
