"""``mphub handling``: trim, grip limit, handling diagram (ISO 4138), linear car against speed and
step steer (ISO 7401) of one car, written as one result folder.

Every input is checked before any work: the option values at parse time, then the output folder,
the car, the speeds against the car's speed range, the requested turn against the car's grip
limit at that speed (a turn beyond it is a bad input, exit 2, with the limit named) and the
trim's steering angle against the car's steering limit ``delta_max`` (beyond it: exit 2, the angle
and the limit named). The results (``handling.json``, ``summary.json``, CSVs, plots) are written
into a staging folder and published as one set: the previous result's files are replaced, every
other file in the folder is kept. Exit status 0 done, 2 bad input, 3 internal error (e.g. a trim not found within the
limit), 130 interrupted.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from .rules import EXIT_OK, Interrupts, UsageError, integer, output_folder, real, say, warn

__all__ = ["add_arguments", "run", "handling_inputs", "HandlingInputs"]


def _shares(text: str) -> tuple:
    """An ``argparse`` type: comma-separated front shares of lateral load transfer in [0, 1]."""
    parse = real("--shares", 0, 1)
    items = [s for s in str(text).split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers between 0 and 1, got {text!r}")
    values = []
    for s in items:
        try:
            values.append(parse(s.strip()))
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{s.strip()!r} {exc}") from None
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"lists a share twice: {text}")
    if len(values) > 10:
        raise argparse.ArgumentTypeError(f"at most 10 shares, got {len(values)}")
    return tuple(sorted(values))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub handling``."""
    parser.add_argument("--car", default="seed", help="car: seed, tum-racecar or a .toml file (mphub car --show seed)")
    parser.add_argument("--model", choices=("double-track", "bicycle"), default="double-track",
                        help="car model (default double-track; the bicycle is the single-track reference)")
    parser.add_argument("--out", default="handling_out", help="output folder (default handling_out)")
    parser.add_argument("--speed", type=real("--speed", 1, 200, unit="m/s"), default=20.0,
                        help="speed of the trim and the step steer in m/s (default 20)")
    turn = parser.add_mutually_exclusive_group()
    turn.add_argument("--ay", type=real("--ay", 0, 50, lo_open=True, unit="m/s^2"), default=None,
                      help="lateral acceleration of the trim and the step steer's steady state in m/s^2 (default 4)")
    turn.add_argument("--turn-radius", type=real("--turn-radius", 1, 1e5, unit="m"), default=None,
                      help="radius of the trim (instead of --ay), m")
    parser.add_argument("--radius", type=real("--radius", 5, 10000, unit="m",
                                              why="the handling diagram's circle"), default=40.0,
                        help="radius of the constant-radius handling diagram in m (default 40, ISO 4138)")
    parser.add_argument("--shares", type=_shares, default=None,
                        help="front shares of lateral load transfer tllt_f of the handling diagrams, e.g. "
                             "0.3,0.5,0.7 (default: the car's own and 0.2 either side)")
    parser.add_argument("--points", type=integer("--points", 5, 2000), default=50,
                        help="points of each handling curve (default 50)")
    parser.add_argument("--v-min", type=real("--v-min", 1, 200, unit="m/s"), default=5.0,
                        help="lowest speed of the root locus in m/s (default 5)")
    parser.add_argument("--v-max", type=real("--v-max", 1, 200, unit="m/s"), default=60.0,
                        help="highest speed of the root locus in m/s (default 60)")
    parser.add_argument("--n-speeds", type=integer("--n-speeds", 2, 2000), default=50,
                        help="speeds of the root locus (default 50)")
    parser.add_argument("--ramp", type=real("--ramp", 0.004, 2, unit="s"), default=0.1,
                        help="duration of the step steer's ramp in s (default 0.1)")
    parser.add_argument("--duration", type=real("--duration", 2, 600, unit="s"), default=60.0,
                        help="length of the step-steer rollout in s (default 60: the speed settles slowly)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--no-compile", action="store_true",
                        help="roll the step steer out in CasADi's virtual machine instead of compiled C")


@dataclass
class HandlingInputs:
    """Everything ``mphub handling`` needs, checked."""

    out: object
    car: object
    car_label: str
    car_source: str | None
    ay: float
    speeds: object


def _check_speed_range(args, car) -> None:
    from mphub_sym.handling import MIN_SPEED
    for option, v in (("--speed", args.speed), ("--v-min", args.v_min), ("--v-max", args.v_max)):
        if v < MIN_SPEED or v > car.v_max:
            raise UsageError(f"{option} {v:g} m/s is outside the car's speed range {MIN_SPEED:g} to "
                             f"{car.v_max:g} m/s (its v_max)")
    if args.v_min >= args.v_max:
        raise UsageError(f"--v-min {args.v_min:g} m/s must be below --v-max {args.v_max:g} m/s")
    if args.duration < args.ramp + 1.0:
        raise UsageError(f"--duration {args.duration:g} s must be at least the ramp ({args.ramp:g} s) plus 1 s")


def _check_turn(args, car, ay: float) -> None:
    """The requested turn must be within the grip limit at --speed (named otherwise), and the
    straights of the root locus must be within the car's power."""
    from mphub_sym import handling
    where = "--ay" if args.turn_radius is None else "--turn-radius"
    half = 0.5 * max(car.track_f, car.track_r)
    if args.turn_radius is not None and args.turn_radius <= half:
        raise UsageError(f"--turn-radius {args.turn_radius:g} m must exceed half the car's track ({half:g} m)")
    try:
        limit = handling.grip_limit(car, args.speed, model=args.model)
    except handling.BeyondGripLimit as exc:
        raise UsageError(f"--speed: {exc}") from None
    if ay > limit.ay_max:
        given = f"{ay:.4g} m/s^2" if where == "--ay" else f"{args.turn_radius:g} m (ay = {ay:.4g} m/s^2)"
        raise UsageError(f"{where} {given} at --speed {args.speed:g} m/s is beyond the grip limit: the largest "
                         f"lateral acceleration of a steady turn at {args.speed:g} m/s is {limit.ay_max:.4g} m/s^2 "
                         f"(radius {limit.radius:.4g} m; limited by the {limit.binding})")
    try:
        handling.trim(car, args.v_max, ay=0.0, model=args.model)
    except handling.BeyondGripLimit as exc:
        raise UsageError(f"--v-max: {exc}") from None
    _check_steer(args, car, ay, where)


def _check_steer(args, car, ay: float, where: str) -> None:
    """The trim must steer within the car's steering limit ``delta_max`` (a car that cannot steer
    that far cannot hold the turn)."""
    from mphub_sym import handling
    try:
        delta = handling.trim(car, args.speed, ay=ay, model=args.model).delta
    except handling.TrimError:
        return   # reported by the analysis itself
    if abs(delta) > car.delta_max:
        raise UsageError(f"{where}: the trim at --speed {args.speed:g} m/s and {ay:.4g} m/s^2 steers "
                         f"{abs(delta):.4g} rad, {abs(delta) / car.delta_max:.3g} times the car's steering limit "
                         f"delta_max = {car.delta_max:g} rad: lower the turn, or raise delta_max in the car file")


def handling_inputs(args) -> HandlingInputs:
    """Check every input of ``mphub handling`` before any work; :class:`UsageError` on the first."""
    from .lap import load_car_arg
    from mphub_sym.handling.report import HANDLING_FILES, SUMMARY_SCHEMA
    out = output_folder(args.out, kinds=(SUMMARY_SCHEMA,), names=HANDLING_FILES)
    car, label, source = load_car_arg(args.car)
    _check_speed_range(args, car)
    ay = 4.0 if args.ay is None and args.turn_radius is None else (
        args.ay if args.ay is not None else args.speed ** 2 / args.turn_radius)
    _check_turn(args, car, ay)
    speeds = np.linspace(args.v_min, args.v_max, args.n_speeds)
    return HandlingInputs(out, car, label, source, float(ay), speeds)


def _rollout(args, car):
    """``(rollout, engine)``: the compiled C rollout of the model's step, or the virtual machine's
    (with a note) when ``--no-compile`` is given or no compiler works."""
    from mphub_sym.handling import STEP_FUNCTIONS, vm_rollout
    if not args.no_compile:
        from codegen.c import CodegenError, Stepper
        try:
            stepper = Stepper(STEP_FUNCTIONS[args.model], car.vector())
            return stepper.rollout, "compiled C"
        except CodegenError as exc:
            first = (str(exc).splitlines() or [""])[0]
            warn(f"mphub handling: cannot compile the step ({first}); rolling out in CasADi's virtual machine")
    return vm_rollout(args.model, car), "SX virtual machine"


def _warn_diagram_steer(report, car) -> None:
    """Say so when a handling diagram's curve steers beyond ``delta_max`` (the diagram follows the
    tyres to the grip limit; a car with a smaller steering limit stops short of its end)."""
    from mphub_sym.handling.diagram import share_text
    for d in report.diagrams:
        beyond = np.abs(d.delta) > car.delta_max
        if beyond.any():
            warn(f"mphub handling: the handling diagram for tllt_f = {share_text(d.tllt_f)} steers beyond the car's "
                 f"delta_max = {car.delta_max:g} rad above ay = {d.ay[beyond].min():.3g} m/s^2 (up to "
                 f"{np.abs(d.delta).max():.3g} rad): the car cannot reach those points")


def run(args) -> int:
    """Analyse, write the folder as a whole, print the summary table."""
    t0 = time.perf_counter()
    inp = handling_inputs(args)
    from mphub_sym import handling
    from mphub_sym.atomic import StagingFolder
    from mphub_sym.handling.report import HANDLING_FILES, SUMMARY_SCHEMA

    say(f"mphub handling: car {inp.car_label}, model {args.model}, trim and step steer at {args.speed:g} m/s "
        f"and {inp.ay:.4g} m/s^2, handling diagram on {args.radius:g} m, root locus {args.v_min:g}-{args.v_max:g} m/s")
    rollout, engine = _rollout(args, inp.car)
    with Interrupts("handling", "stopping after the current analysis; nothing is written") as stop:
        report = handling.analyse(inp.car, speed=args.speed, ay=inp.ay, radius=args.radius, shares=args.shares,
                                  n_points=args.points, speeds=inp.speeds, ramp=args.ramp, duration=args.duration,
                                  model=args.model, rollout=rollout, engine=engine, car_name=inp.car_label,
                                  car_source=inp.car_source, should_stop=stop)
        with StagingFolder(inp.out, kind=SUMMARY_SCHEMA, names=HANDLING_FILES) as staging:
            written = handling.write_report(report, staging.path, plots=not args.no_plots)
            if stop():
                raise KeyboardInterrupt
            staging.commit()
    say(handling.summary_table(report))
    say(f"wrote {', '.join(sorted(p.name for p in written))} to {inp.out}"
        + (" (no plots: --no-plots)" if args.no_plots else "") + f" ({time.perf_counter() - t0:.1f} s)")
    _warn_diagram_steer(report, inp.car)
    if not np.isfinite(report.step.final_error) or abs(report.step.final_error) > 1e-3:
        warn(f"mphub handling: the step steer's final yaw rate differs from the trim's by "
             f"{report.step.final_error:.2g} after {report.step.duration:g} s (a longer --duration settles it)")
    return EXIT_OK
