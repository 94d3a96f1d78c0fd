"""Solve a minimum-time lap of the default circuit with the seed car and draw it.

    python3 examples/lap.py --out lap_example [--step 8] [--track PATH] [--car tum-racecar]

A coarse step keeps it quick (the NLP is evaluated in CasADi's virtual machine, no compiler
needed); ``mphub lap`` is the full job at 3 m.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import ocp
from mphub_sym.params import car_by_name


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="lap_example", help="output folder")
    ap.add_argument("--step", type=float, default=8.0, help="collocation step in m")
    ap.add_argument("--track", default="default", help="track CSV or 'default'")
    ap.add_argument("--car", default="seed", help="seed, tum-racecar or a .toml file")
    args = ap.parse_args()
    track = ocp.load_track(args.track)
    result = ocp.solve_lap(track, car_by_name(args.car), step_m=args.step, car_name=args.car)
    paths = ocp.write_outputs(result, Path(args.out))
    print(f"{track.name}: lap {result.lap_time_s:.3f} s ({result.status}, {result.iterations} iterations, "
          f"{result.solve_s:.1f} s in IPOPT); wrote {', '.join(sorted(paths))} to {args.out}")
    return 0 if result.success else 1


if __name__ == "__main__":
    raise SystemExit(main())
