"""``mphub ggv``: the g-g-V envelope of 7 speeds x 40 lateral points (the issue's target: 5 s).

    python3 benchmarks/bench_ggv.py                        # tum-racecar, 5 runs
    python3 benchmarks/bench_ggv.py --car seed --repeats 9
    python3 benchmarks/bench_ggv.py --laps berlin_2018 Monza --step 3   # laps against their envelope

Runs the whole command (a new Python process: imports, building the solver, the solves, writing
ggv.json, ggv.csv and ggv.png) ``--repeats`` times into a temporary folder and prints the median
wall time and the median CPU time of the process; then, in this process, the median of
``ocp.ggv_envelope`` alone (the solver built once beforehand). On a shared machine the wall time
follows the load; the CPU time much less. ``--laps`` instead solves each named circuit's lap and
prints the share of its nodes more than 2 % of g outside the envelope (at ``--speeds`` speeds over
the lap's range) and their yaw accelerations: docs/ggv.md's table.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def time_command(car: str, out: str) -> tuple[float, float]:
    """Wall and CPU time (s) of one ``mphub ggv`` process."""
    env = dict(os.environ, MPLBACKEND="Agg")
    cpu0, t0 = _cpu_children(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "mphub_sym.cli", "ggv", "--car", car, "--out", out], check=True,
                   env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _cpu_children() - cpu0


def lap_against_envelope(track: str, car_name: str, step: float, n_speeds: int) -> str:
    """One line: the lap's nodes, the share more than 2 % of g outside, the largest distance, and the
    yaw accelerations of the nodes outside."""
    import numpy as np

    import ocp
    from mphub_sym.params import car_by_name
    from ocp.solver.ggv import distance_outside, lap_transients, path_accelerations
    car = car_by_name(car_name)
    lap = ocp.solve_lap(track, car, step_m=step)
    v, ax, ay = path_accelerations(lap.racing_line)
    d = distance_outside(ocp.ggv_envelope(car, np.linspace(v.min(), v.max(), n_speeds)), v, ax, ay) / car.g
    r_dot = np.abs(lap_transients(lap.racing_line, car)[0][d > 0.02])
    spread = f"{r_dot.min():.2f} to {r_dot.max():.2f} rad/s^2" if r_dot.size else "none"
    return (f"{track} at {step:g} m ({lap.status}): {d.size} nodes, {100 * np.mean(d > 0.02):.1f} % more than "
            f"2 % g outside, largest {100 * d.max():.1f} % g; yaw acceleration of those outside: {spread}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--car", default="tum-racecar")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--laps", nargs="+", metavar="TRACK", help="solve these laps and measure them against the envelope")
    ap.add_argument("--step", type=float, default=3.0, help="the laps' step (m)")
    ap.add_argument("--speeds", type=int, default=25, help="envelope speeds over each lap's range")
    args = ap.parse_args()
    if args.laps:
        for track in args.laps:
            print(lap_against_envelope(track, args.car, args.step, args.speeds), flush=True)
        return 0
    runs = max(1, args.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu = zip(*(time_command(args.car, os.path.join(tmp, "ggv")) for _ in range(runs)))
    import ocp
    from mphub_sym.params import car_by_name
    car = car_by_name(args.car)
    ocp.ggv_envelope(car, [car.v_max / 2], n_lateral=5)   # builds the solver
    solves, solve_cpu = [], []
    for _ in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        ocp.ggv_envelope(car)
        solves.append(time.perf_counter() - t0)
        solve_cpu.append(time.process_time() - c0)
    load = os.getloadavg()[0]
    print(f"mphub ggv --car {args.car} (7 speeds x 40 lateral points), {runs} runs, load average {load:.1f} "
          f"on {os.cpu_count()} cores")
    print(f"  whole command: median {statistics.median(wall):.2f} s wall (min {min(wall):.2f}), "
          f"{statistics.median(cpu):.2f} s CPU")
    print(f"  ocp.ggv_envelope alone: median {statistics.median(solves):.2f} s wall (min {min(solves):.2f}), "
          f"{statistics.median(solve_cpu):.2f} s CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
