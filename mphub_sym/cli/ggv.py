"""``mphub ggv --car C [--speeds LO:HI:N] --out DIR``: the car's g-g-V envelope.

At each speed, the largest and smallest longitudinal acceleration the car holds in a quasi-steady
state for each lateral acceleration, found by optimisation on the lap-time problem's model
(:mod:`ocp.solver.ggv`). Writes ``ggv.json`` (schema ``mphub.ggv/1``), ``ggv.csv`` and
``ggv.png`` into ``--out`` as one set; prints each speed's cornering limit and longitudinal range.

Every input is checked before any work: the options at parse time, then the output folder, the
car (a tyre curve with a peak) and the speeds against the car's ``[v_min, v_max]``. Exit status 0
done, 2 bad input (nothing written), 130 interrupted.
"""
from __future__ import annotations

import argparse
import time

from .rules import EXIT_OK, UsageError, integer, output_folder, real, say

__all__ = ["add_arguments", "run", "speed_range"]


def speed_range(text: str) -> tuple[float, float, int]:
    """An ``argparse`` type: ``LO:HI:N``, ``N`` speeds (m/s) from ``LO`` to ``HI`` (``LO:LO:1`` one)."""
    from ocp.solver.ggv import MAX_SPEEDS
    parts = str(text).split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"must be LO:HI:N (N speeds in m/s from LO to HI), got {text!r}")
    lo, hi = (real("speed", 0, None, lo_open=True, unit="m/s")(x) for x in parts[:2])
    n = integer("the number of speeds", 1, MAX_SPEEDS)(parts[2])
    if lo > hi:
        raise argparse.ArgumentTypeError(f"LO {lo:g} m/s is above HI {hi:g} m/s, got {text!r}")
    if (n == 1) != (lo == hi):
        raise argparse.ArgumentTypeError(f"one speed is LO:LO:1, more need LO below HI, got {text!r}")
    return lo, hi, n


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub ggv`` (the counts' limits are the library's, ``ocp.solver.ggv``)."""
    from ocp.solver.ggv import MAX_LATERAL
    parser.add_argument("--car", default="seed", help="car: seed, tum-racecar or a .toml file (mphub car --show seed)")
    parser.add_argument("--speeds", type=speed_range, default=None, metavar="LO:HI:N",
                        help="N speeds in m/s from LO to HI, within the car's v_min and v_max "
                             "(default: 7 up to v_max, the lowest v_max / 7)")
    parser.add_argument("--points", type=integer("--points", 3, MAX_LATERAL), default=40,
                        help="lateral points per speed, from the right-hand to the left-hand cornering limit (default 40)")
    parser.add_argument("--out", default="ggv_out", help="output folder (default ggv_out)")
    parser.add_argument("--no-plots", action="store_true", help="skip ggv.png")


def _speeds(args, car):
    import numpy as np

    from ocp.solver.ggv import GGVError, check_speeds, default_speeds
    if args.speeds is None:
        return default_speeds(car)
    lo, hi, n = args.speeds
    try:
        return check_speeds(car, np.linspace(lo, hi, n))
    except GGVError as exc:
        raise UsageError(f"--speeds: {exc}") from None


def run(args) -> int:
    """Check every input, compute the envelope, write the files, print the summary."""
    from mphub_sym.atomic import StagingFolder
    from ocp.output.ggv_files import write_ggv
    from ocp.solver.ggv import GGV_FILES, SCHEMA, GGVError, check_car, ggv_envelope

    from .lap import load_car_arg
    out = output_folder(args.out, kinds=(SCHEMA,), names=GGV_FILES)
    car, label, _ = load_car_arg(args.car)
    try:
        check_car(car)
    except GGVError as exc:
        raise UsageError(f"--car: {exc}") from None
    speeds = _speeds(args, car)
    t0 = time.perf_counter()
    try:
        ggv = ggv_envelope(car, speeds, n_lateral=args.points, car_name=label)
    except GGVError as exc:
        raise UsageError(f"--car {args.car}: {exc}") from None
    solve_s = time.perf_counter() - t0
    with StagingFolder(out, kind=SCHEMA, names=GGV_FILES) as staging:
        written = write_ggv(ggv, staging.path, plots=not args.no_plots)
        staging.commit()
    g = car.g
    say(f"mphub ggv: car {label}, {len(speeds)} speeds x {args.points} lateral points in {solve_s:.2f} s")
    for e in ggv.envelopes:
        say(f"  {e.v_mps:7.2f} m/s: cornering limit {e.ay_mps2.max() / g:5.2f} g, "
            f"ax {e.ax_min_mps2.min() / g:+6.2f} to {e.ax_max_mps2.max() / g:+6.2f} g")
    say(f"wrote {', '.join(sorted(written))} to {out}" + (" (no plot: --no-plots)" if args.no_plots else ""))
    return EXIT_OK
