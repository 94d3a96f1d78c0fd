"""Lap-time sensitivities of every car parameter against one solve and against re-solving.

    python3 benchmarks/bench_sensitivities.py                         # berlin_2018, tum-racecar, 3 m
    python3 benchmarks/bench_sensitivities.py --track default --resolves 4
    python3 benchmarks/bench_sensitivities.py --all-resolves          # all 2 n re-solves (long)

In one process: a cold solve (``solve_lap``; the compiled interval library cached), then
``ocp.sensitivities`` of every car parameter (the first call builds its SX functions; then the
median of ``--repeats``), then the re-solves a user would otherwise run for central differences:
two warm-started solves per parameter (``p (1 +- 1 %)``, IPOPT's default tolerance). By default
only ``--resolves`` parameters are re-solved and the cost of the 2 n re-solves is their mean times
2 n (said so in the output); ``--all-resolves`` runs them all. Ratios are printed, medians of the
repeats; timings on a shared machine are noisy.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="berlin_2018", help="a shipped circuit or 'default' (default berlin_2018)")
    ap.add_argument("--car", default="tum-racecar")
    ap.add_argument("--step", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the sensitivities (median)")
    ap.add_argument("--resolves", type=int, default=4,
                    help="parameters re-solved (2 solves each) to time the finite-difference way (default 4)")
    ap.add_argument("--all-resolves", action="store_true", help="re-solve every parameter (2 n solves)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    import ocp
    from mphub_sym.params import car_by_name
    from ocp.studies.sensitivities import sensitivities

    track = ocp.load_track(args.track)
    car = car_by_name(args.car)
    t0 = time.perf_counter()
    lap = ocp.solve_lap(track, car, step_m=args.step, car_name=args.car)
    solve_wall = time.perf_counter() - t0
    print(f"{track.name}, {args.car}, {args.step:g} m ({lap.n_intervals} intervals): lap {lap.lap_time_s:.3f} s, "
          f"{lap.iterations} iterations, IPOPT {lap.solve_s:.2f} s, solve_lap {solve_wall:.2f} s", flush=True)
    first = sensitivities(lap)
    costs = [sensitivities(lap).cost_s for _ in range(max(1, args.repeats))]
    sens_s = statistics.median(costs)
    parts = {k: round(v, 3) for k, v in sensitivities(lap).timings.items()}
    n = len(first.names)
    print(f"sensitivities of {n} parameters: first call {first.cost_s:.3f} s (builds the SX functions), "
          f"median {sens_s:.3f} s of {len(costs)}  {parts}")
    print(f"  / IPOPT time of the solve: {sens_s / lap.solve_s:.3f}   / solve_lap wall: {sens_s / solve_wall:.3f}"
          f"   (first call: {first.cost_s / lap.solve_s:.3f} of IPOPT)")

    names = list(first.ranked()) if args.all_resolves else list(first.ranked())[:args.resolves]
    resolve_s = []
    for name in names:
        v = getattr(car, name)
        if v == 0 or v != v or v in (float("inf"),):
            continue
        for k in (1, -1):
            t1 = time.perf_counter()
            try:
                ocp.solve_lap(track, car.replace(**{name: v * (1 + 0.01 * k)}), step_m=args.step, warm_start=lap)
            except ValueError:      # +1 % outside the parameter's range
                continue
            resolve_s.append(time.perf_counter() - t1)
        print(f"  re-solved {name} +-1 %: {resolve_s[-2:]}", flush=True)
    mean = statistics.mean(resolve_s)
    total = mean * 2 * n if not args.all_resolves else sum(resolve_s)
    how = "measured" if args.all_resolves else f"estimated: {2 * n} x the mean of {len(resolve_s)} measured"
    print(f"2 n = {2 * n} warm-started re-solves: {total:.1f} s ({how}; {mean:.2f} s each)")
    print(f"  ratio re-solves / sensitivities: {total / sens_s:.0f}x")
    if args.json:
        from mphub_sym.atomic import atomic_write_text
        atomic_write_text(args.json, json.dumps(
            {"track": track.name, "car": args.car, "step_m": args.step, "n_intervals": lap.n_intervals,
             "solve_ipopt_s": lap.solve_s, "solve_wall_s": solve_wall, "iterations": lap.iterations,
             "sensitivities_first_s": first.cost_s, "sensitivities_median_s": sens_s,
             "n_parameters": n, "resolve_mean_s": mean, "resolves_total_s": total,
             "resolves_measured": len(resolve_s), "parts_s": parts}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
