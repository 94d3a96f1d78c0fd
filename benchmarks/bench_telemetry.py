"""The telemetry export of a solved lap: ``telemetry.csv`` and ``telemetry.mf4`` at a sample rate.

    python3 benchmarks/bench_telemetry.py                      # berlin_2018, tum-racecar (86 s lap), 100 Hz
    python3 benchmarks/bench_telemetry.py --rate 1000 --repeats 5

Solves one lap (its time is not the benchmark's), then times ``ocp.output.telemetry.write_telemetry``
(interpolation onto the time grid, the CSV and the MDF 4 file) ``--repeats`` times into a
temporary folder and prints the median; asammdf's first import, a once-a-process cost, is timed
apart. Timings on a shared machine are noisy.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="berlin_2018", help="a shipped circuit or 'default' (default berlin_2018)")
    ap.add_argument("--car", default="tum-racecar")
    ap.add_argument("--step", type=float, default=6.0, help="collocation step of the lap (m, default 6)")
    ap.add_argument("--rate", type=float, default=None, help="sample rate (Hz, default mphub lap's)")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()

    t0 = time.perf_counter()
    import asammdf  # noqa: F401  (its import is timed apart)
    import_s = time.perf_counter() - t0
    import ocp
    from mphub_sym.params import car_by_name
    from ocp.output.telemetry import DEFAULT_RATE_HZ, write_telemetry

    rate = args.rate or DEFAULT_RATE_HZ
    lap = ocp.solve_lap(ocp.load_track(args.track), car_by_name(args.car), step_m=args.step, car_name=args.car)
    line = lap.racing_line
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(max(1, args.repeats)):
            t1 = time.perf_counter()
            paths = write_telemetry(line, rate, lap.track.length, tmp)
            times.append(time.perf_counter() - t1)
        sizes = {name: p.stat().st_size for name, p in paths.items()}
    n = len(line.channels())
    print(f"{lap.track.name}, {args.car}: lap {lap.lap_time_s:.3f} s, {line.s_m.size} nodes, {n} channels, "
          f"{rate:g} Hz ({int(lap.lap_time_s * rate)} samples)")
    print(f"telemetry export: median {statistics.median(times):.3f} s of {len(times)} "
          f"(min {min(times):.3f}, max {max(times):.3f}); import asammdf {import_s:.2f} s once a process; "
          + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sizes.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
