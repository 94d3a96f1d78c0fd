"""Lap-time benchmark: lap time, IPOPT iterations, solve / build / wall time and peak memory.

    python3 benchmarks/bench_lap.py                       # berlin_2018, tum-racecar, 3 m
    python3 benchmarks/bench_lap.py --refine              # berlin at 5, 3 and 2 m
    python3 benchmarks/bench_lap.py --all                 # every shipped circuit, cold
    python3 benchmarks/bench_lap.py --track default --car seed --repeat 3
    python3 benchmarks/bench_lap.py --cold --repeat 3     # berlin cold (empty cache) and warm
    python3 benchmarks/bench_lap.py --command --cold --repeat 3   # the same, the whole mphub lap command
    python3 benchmarks/bench_lap.py --all --ipopt fast_step_computation=no   # an IPOPT option against the default

Each solve runs in its own process, so the wall time (and the process's CPU time, which a loaded
machine does not inflate) includes Python start-up, imports, building
(and, on a cache miss, compiling) the NLP, and the peak RSS is that solve's alone. The compiled
interval functions are cached per model structure, whatever the grid (see ``ocp.solver.compiled``);
``--command`` times the whole ``mphub lap`` command instead (its checks and every file it writes,
the plots included: what a user waits for; the other rows time ``ocp.solve_lap`` after Python's
start-up); ``--fresh-cache`` gives every solve an empty cache folder of its own (a first run on a fresh
machine: the compile is in the wall time); ``--cold`` times each solve twice, from an empty cache
and then warm (the cache the first filled), and prints both; ``--repeat K`` runs every solve K
times and prints the medians (a shared machine is noisy); ``--ipopt KEY=VALUE`` solves every row
a second time with that IPOPT option and prints the iterations, the lap's change and the ratio of
the CPU times. Tracks are the shipped circuits by
name (their manifests carry the loading options) or CSV files. Reference (TUM's own optimiser on
berlin_2018, 3 m, same machine type): 85.86 s lap, 537 iterations, 180 s in IPOPT, 249 s wall,
1.73 GB.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def _single(track: str, car: str, step: float, repair: bool) -> None:
    import resource
    import time
    t0 = time.perf_counter()
    import ocp
    from mphub_sym.params import car_by_name
    # None keeps a shipped circuit's manifest options; --repair forces them on (CSV files)
    tr = ocp.load_track(track, allow_crossings=repair or None, clip_inner_width=repair or None)
    options = json.loads(os.environ.get("MPHUB_BENCH_IPOPT", "{}"))
    res = ocp.solve_lap(tr, car_by_name(car), step_m=step, car_name=car, ipopt_options=options or None)
    wall = time.perf_counter() - t0
    usage = resource.getrusage(resource.RUSAGE_SELF)
    rss = usage.ru_maxrss / 1024 ** 2  # kB -> GB
    cpu = usage.ru_utime + usage.ru_stime
    print(json.dumps({"track": res.track.name, "car": car, "step_m": step,
                      "n_intervals": res.n_intervals,
                      "lap_time_s": res.lap_time_s, "status": res.status, "iterations": res.iterations,
                      "solve_s": res.solve_s, "build_s": res.build_s, "wall_s": wall, "cpu_s": cpu, "peak_rss_gb": rss,
                      "s_per_iteration": res.solve_s / max(res.iterations, 1)}))


def _command(track: str, car: str, step: float, env: dict) -> dict:
    """``mphub lap`` itself, the whole process (start-up, imports, track, build, solve, the checks
    and every file it writes, the plots included), into a temporary folder; its figures from its
    ``summary.json``, the wall time from its start to its exit, its CPU time and peak RSS from
    ``wait4`` (that one process)."""
    import time
    folder = tempfile.mkdtemp(prefix="mphub-bench-lap-")
    try:
        cmd = [sys.executable, "-m", "mphub_sym.cli", "lap", "--track", track, "--car", car, "--step", str(step),
               "--quiet", "--out", str(Path(folder) / "out")]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        err = proc.stderr.read().decode(errors="replace")
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        summary = Path(folder) / "out" / "summary.json"
        if os.waitstatus_to_exitcode(status) != 0 or not summary.exists():
            return {"track": Path(track).stem, "car": car, "step_m": step, "status": "crashed", "error": err[-500:]}
        s = json.loads(summary.read_text())
        return {"track": s["track"], "car": car, "step_m": step, "n_intervals": s["n_intervals"],
                "lap_time_s": s["lap_time_s"], "status": s["status"], "iterations": s["iterations"],
                "solve_s": s["solve_s"], "build_s": s["build_s"], "wall_s": wall,
                "cpu_s": usage.ru_utime + usage.ru_stime, "peak_rss_gb": usage.ru_maxrss / 1024 ** 2,
                "s_per_iteration": s["solve_s"] / max(s["iterations"], 1)}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _solve(track: str, car: str, step: float, repair: bool, env: dict) -> dict:
    if env.get("MPHUB_BENCH_COMMAND") == "1":
        return _command(track, car, step, env)
    out = subprocess.run([sys.executable, __file__, "--single", track, car, str(step), str(int(repair))],
                         capture_output=True, text=True, env=env, check=False)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        return {"track": Path(track).stem, "car": car, "step_m": step, "status": "crashed",
                "error": out.stderr[-500:]}
    return json.loads(lines[-1])


def _fresh_cache_solves(track: str, car: str, step: float, repair: bool, env: dict, warm: bool) -> list[dict]:
    """A solve in an empty cache folder of its own (removed after), then (``warm``) one more in
    the cache it filled."""
    folder = tempfile.mkdtemp(prefix="mphub-bench-cache-")
    try:
        env = {**env, "MPHUB_CACHE_DIR": folder}
        rows = [_solve(track, car, step, repair, env)]
        if warm and rows[0]["status"] != "crashed":
            rows.append(_solve(track, car, step, repair, env))
        return rows
    finally:
        shutil.rmtree(folder, ignore_errors=True)


_TIMINGS = ("solve_s", "build_s", "wall_s", "cpu_s", "peak_rss_gb", "s_per_iteration")


def run(track: str, car: str, step: float, repair: bool, env: dict, repeat: int = 1,
        fresh_cache: bool = False, cold: bool = False) -> dict:
    """One solve in a fresh process (``repeat`` times: the medians of the timings); with
    ``fresh_cache`` or ``cold`` each in an empty cache, with ``cold`` also the warm solve after it
    (its medians as ``warm_<timing>``)."""
    rows, warm = [], []
    for _ in range(max(1, repeat)):
        if fresh_cache or cold:
            got = _fresh_cache_solves(track, car, step, repair, env, warm=cold)
            rows.append(got[0])
            warm += got[1:]
        else:
            rows.append(_solve(track, car, step, repair, env))
        if rows[-1]["status"] == "crashed":
            return rows[-1]
    row = dict(rows[0])
    for key in _TIMINGS:
        row[key] = statistics.median(r[key] for r in rows)
        if warm:
            row[f"warm_{key}"] = statistics.median(r[key] for r in warm)
    row["repeats"] = len(rows)
    row["solve_s_all"] = [r["solve_s"] for r in rows]
    row["wall_s_all"] = [r["wall_s"] for r in rows]
    if warm:
        row["warm_wall_s_all"] = [r["wall_s"] for r in warm]
        row["warm_lap_time_s"] = warm[0]["lap_time_s"]
    return row


def _ipopt(pairs: list[str]) -> dict:
    """``KEY=VALUE`` pairs as ``ipopt.KEY`` options (numbers as numbers)."""
    out = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        try:
            out[f"ipopt.{key}"] = float(value) if "." in value or "e" in value.lower() else int(value)
        except ValueError:
            out[f"ipopt.{key}"] = value
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--single", nargs=4, metavar=("TRACK", "CAR", "STEP", "REPAIR"), help=argparse.SUPPRESS)
    ap.add_argument("--track", default="berlin_2018", help="a shipped circuit (mphub tracks), 'default' or a CSV")
    ap.add_argument("--car", default="tum-racecar",
                    help="seed, tum-racecar or a .toml file (e.g. base = \"tum-racecar\" with "
                         "ellipse_load_sensitivity = 1 for the model's own friction-ellipse radius)")
    ap.add_argument("--step", type=float, nargs="+", default=[3.0])
    ap.add_argument("--refine", action="store_true", help="steps 5, 3 and 2 m")
    ap.add_argument("--all", action="store_true", help="every shipped circuit")
    ap.add_argument("--repair", action="store_true",
                    help="load CSV tracks with allow_crossings and clip_inner_width (shipped circuits "
                         "carry their own options in their manifests)")
    ap.add_argument("--only", nargs="+", default=None, help="with --all: only these track names")
    ap.add_argument("--fresh-cache", action="store_true",
                    help="time first runs: every solve in an empty compile cache of its own")
    ap.add_argument("--cold", action="store_true",
                    help="every solve from an empty compile cache and then warm (both printed)")
    ap.add_argument("--command", action="store_true",
                    help="time the whole mphub lap command (its checks and files, plots included), "
                         "not only the solve")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    ap.add_argument("--repeat", type=int, default=1, help="solves per row (medians of the timings)")
    ap.add_argument("--ipopt", nargs="+", default=None, metavar="KEY=VALUE",
                    help="also solve every row with these IPOPT options and compare")
    args = ap.parse_args()
    if args.single:
        _single(args.single[0], args.single[1], float(args.single[2]), args.single[3] == "1")
        return 0
    env = dict(os.environ)
    if args.command:
        if args.repair or args.ipopt:
            ap.error("--command times mphub lap as a user runs it: without --repair and --ipopt")
        env["MPHUB_BENCH_COMMAND"] = "1"
    if args.all:
        from ocp.formats.circuits import circuits
        tracks = list(circuits())
    else:
        tracks = [args.track]
    if args.only:
        tracks = [t for t in tracks if Path(t).stem in args.only]
    repair = args.repair
    steps = [5.0, 3.0, 2.0] if args.refine else args.step
    rows = []
    print(f"car {args.car}, track repair: {repair}")
    print(f"{'track':22s} {'step':>5s} {'N':>5s} {'lap s':>9s} {'iter':>5s} {'IPOPT s':>8s} {'build s':>8s} "
          f"{'wall s':>7s} {'CPU s':>7s} {'RSS GB':>7s}  status", flush=True)
    for tr in tracks:
        for st in steps:
            r = run(tr, args.car, st, repair, env, args.repeat, args.fresh_cache, args.cold)
            rows.append(r)
            if r["status"] == "crashed":
                print(f"{r['track']:22s} {st:5.1f}  crashed: {r['error'][-200:]}", flush=True)
                continue
            print(f"{r['track']:22s} {st:5.1f} {r['n_intervals']:5d} {r['lap_time_s']:9.3f} {r['iterations']:5d} "
                  f"{r['solve_s']:8.1f} {r['build_s']:8.1f} {r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['peak_rss_gb']:7.2f}  "
                  f"{r['status']}",
                  flush=True)
            if args.ipopt:
                other = run(tr, args.car, st, repair, {**env, "MPHUB_BENCH_IPOPT": json.dumps(_ipopt(args.ipopt))},
                            args.repeat, args.fresh_cache, args.cold)
                r["with_options"] = other
                if other["status"] == "crashed":
                    print(f"{'  with ' + ' '.join(args.ipopt):22s} crashed: {other['error'][-200:]}", flush=True)
                else:
                    print(f"{'  with options':22s} {st:5.1f} {other['n_intervals']:5d} {other['lap_time_s']:9.3f} "
                          f"{other['iterations']:5d} {other['solve_s']:8.1f} {other['build_s']:8.1f} "
                          f"{other['wall_s']:7.1f} {other['cpu_s']:7.1f} {other['peak_rss_gb']:7.2f}  {other['status']}"
                          f"  (lap {other['lap_time_s'] - r['lap_time_s']:+.1e} s, CPU x {other['cpu_s'] / r['cpu_s']:.2f})",
                          flush=True)
            if "warm_wall_s" in r:
                print(f"{'  warm':22s} {st:5.1f} {r['n_intervals']:5d} {r['warm_lap_time_s']:9.3f} {'':5s} "
                      f"{r['warm_solve_s']:8.1f} {r['warm_build_s']:8.1f} {r['warm_wall_s']:7.1f} "
                      f"{r['warm_cpu_s']:7.1f} {r['warm_peak_rss_gb']:7.2f}", flush=True)
    ok = sum(r["status"] == "Solve_Succeeded" for r in rows)
    print(f"{ok}/{len(rows)} solved to IPOPT's optimal status")
    if args.json:
        from mphub_sym.atomic import atomic_write_text
        atomic_write_text(args.json, json.dumps(rows, indent=2))
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
