"""``mphub sweep``: a setup sweep (many laps) on Dask distributed, resumable.

The sweep comes from a TOML file (``mphub sweep study.toml``) or from options (``--track``,
``--car``, ``--step``, ``--vary NAME=LO:HI:N`` / ``NAME=V1,V2``, ``--samples N``); every point is
checked before anything is submitted. The points run on a LocalCluster started for the run (one
worker process per core) or on an existing cluster (``--scheduler tcp://HOST:PORT``). Each point's
folder in ``--out`` is written as a whole when it is solved and is the checkpoint: a re-run skips
finished points. The C compiler (``cc`` or ``$CC``) is checked before any point; ``--no-compile``
solves in CasADi's virtual machine instead. Ctrl-C and SIGTERM stop the run the same way: the
running points are cancelled, the cluster is closed (its workers killed if they do not stop within
seconds), the tables are written with the state ``interrupted``. Exit status 0 every point
converged, 1 some did not or the scheduler was lost (re-run to continue), 2 bad input (also an
address that is not a Dask scheduler, or no C compiler), 130 interrupted by Ctrl-C, 143 by SIGTERM
(re-run to continue).
"""
from __future__ import annotations

import argparse
import re
import signal
import time

from .rules import (EXIT_NOT_CONVERGED, EXIT_OK, Interrupts,
                    UsageError, input_file, integer, output_folder, real, say, warn)

__all__ = ["add_arguments", "run", "spec_of_args"]

_SCHEDULER = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[^:/\s]+):(\d+)$")
_SPEC_OPTIONS = ("track", "car", "step", "vary", "samples", "seed", "max_iter")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mphub sweep``."""
    from ocp.solver.lap import STEP_RANGE_M
    from ocp.studies.sweep.spec import MAX_POINTS
    parser.add_argument("spec", nargs="?", default=None, metavar="SWEEP.toml",
                        help="sweep file (car, tracks, step_m, [vary], sampling, samples, seed); "
                             "or give the sweep with the options below")
    parser.add_argument("--track", action="append", default=None, metavar="NAME|PATH",
                        help="a circuit (mphub tracks), 'default' or a track CSV; repeat for several")
    parser.add_argument("--car", default=None, help="base car: seed (default), tum-racecar or a .toml file")
    lo, hi = STEP_RANGE_M
    parser.add_argument("--step", type=real("--step", lo, hi, unit="m",
                                            why="longer intervals cut corners, shorter ones only cost time"),
                        default=None,
                        help=f"collocation step in m, {lo:g} to {hi:g} (default 3)")
    parser.add_argument("--vary", action="append", default=None, metavar="NAME=LO:HI:N|NAME=V1,V2",
                        help="a car field to vary: N values from LO to HI, or a list; repeat for several "
                             f"(a grid of every combination, at most {MAX_POINTS:,} points on all tracks)")
    parser.add_argument("--samples", type=integer("--samples", 1, MAX_POINTS), default=None,
                        help=f"Latin-hypercube sampling: this many points, at most {MAX_POINTS:,} "
                             f"(ranges are then LO:HI)")
    parser.add_argument("--seed", type=integer("--seed", 0, 2 ** 32 - 1), default=None,
                        help="random seed of the Latin-hypercube sampling (default 0)")
    parser.add_argument("--max-iter", type=integer("--max-iter", 0, 100_000), default=None,
                        help="IPOPT iteration limit of each point (default 3000)")
    parser.add_argument("--out", default="sweep_out", help="output folder (default sweep_out); re-running "
                        "continues the sweep in it")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on an existing Dask cluster (dask scheduler / dask worker) instead of a "
                             "LocalCluster")
    parser.add_argument("--workers", type=integer("--workers", 1, 1024), default=None,
                        help="worker processes of the LocalCluster (default: one per core)")
    parser.add_argument("--dashboard", default=None, metavar="HOST:PORT",
                        help="address of the LocalCluster's dashboard: HOST:PORT of this machine, or :PORT "
                             "(every interface); port 0 to 65535, 0 any free port (default 127.0.0.1:8787)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="solve again the finished points that did not converge")
    parser.add_argument("--no-compile", action="store_true",
                        help="evaluate each point's NLP in CasADi's virtual machine instead of compiled C")
    parser.add_argument("--no-plots", action="store_true", help="skip the plots")
    parser.add_argument("--quiet", action="store_true", help="no line per point")


def spec_of_args(args):
    """The :class:`~ocp.studies.sweep.spec.SweepSpec` of the sweep file or of the options."""
    from ocp.studies.sweep.spec import SweepSpec, read_spec_file, vary_from_text
    given = [f"--{o.replace('_', '-')}" for o in _SPEC_OPTIONS if getattr(args, o) is not None]
    if args.spec is not None:
        if given:
            raise UsageError(f"{', '.join(given)} given with the sweep file {args.spec}: give the sweep either "
                             f"in the file or with options, not both")
        input_file(args.spec, "SWEEP.toml")
        return read_spec_file(args.spec)
    if not args.track:
        raise UsageError("no sweep: give a sweep file, or at least --track (and --vary NAME=LO:HI:N)")
    vary = {}
    for text in args.vary or ():
        name, value = vary_from_text(text)
        if name in vary:
            raise UsageError(f"--vary {name} is given twice")
        vary[name] = value
    kw = {k: v for k, v in (("car", args.car), ("step_m", args.step), ("samples", args.samples),
                            ("seed", args.seed), ("max_iter", args.max_iter)) if v is not None}
    return SweepSpec(tracks=tuple(args.track), vary=vary, sampling="lhs" if args.samples is not None else "grid",
                     **kw)


def _connect(address: str):
    m = _SCHEDULER.match(address.strip())
    if not m or not (0 < int(m.group(3)) < 65536):
        raise UsageError(f"--scheduler {address!r}: give the scheduler's address as tcp://HOST:PORT")
    from ocp.studies.sweep.run import NotASchedulerError, connect
    try:
        return connect(address.strip())
    except NotASchedulerError as exc:
        raise UsageError(f"--scheduler: {exc}") from None


_NO_COMPILE_HINT = " (or solve without compiling: --no-compile)"


def _check_workers_compiler(client) -> None:
    """The C compiler runs on every worker of ``client``'s cluster, or :class:`UsageError` with
    the ``--no-compile`` hint (a LocalCluster's is checked by ``run_sweep``)."""
    for worker, problem in sorted(client.run(_compiler_problem).items()):
        if problem:
            raise UsageError(f"worker {worker}: {problem}{_NO_COMPILE_HINT}")


def _compiler_problem() -> str | None:
    """What is wrong with the C compiler where this runs (a Dask worker), or None."""
    from mphub_sym.c_build import CodegenError, check_compiler
    try:
        check_compiler()
    except CodegenError as exc:
        return str(exc).splitlines()[0]
    return None


def _fmt_s(seconds) -> str:
    if seconds is None:
        return "-"
    seconds = int(round(seconds))
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


def _printer(quiet: bool, names):
    def progress(ev: dict) -> None:
        if ev["event"] == "start":
            workers = f"{ev['workers']} worker{'' if ev['workers'] == 1 else 's'}"
            where = (f"a LocalCluster of {workers}, dashboard {ev['dashboard']}" + _dashboard_note()
                     if ev["dashboard"] else f"the cluster at {ev['scheduler']} ({workers})")
            say(f"mphub sweep: {ev['total']} points, {ev['skipped']} finished before, {ev['to_solve']} to solve"
                + (f" on {where}" if ev["to_solve"] else ""))
            if ev["to_solve"] and not ev["dashboard"] and ev["workers"] == 0:
                warn("mphub sweep: the scheduler has no workers yet; the points wait for them (start some with "
                     "dask worker)")
        elif ev["event"] == "worker lost":
            had = ", ".join(f"point {p.index} ({_point_label(p.track, p.values, names)})" for p in ev["points"])
            warn(f"mphub sweep: lost worker {ev['worker']} after {_fmt_s(ev['t_s'])}"
                 + (f" while it had {had}: run again on another worker" if had else " (it had no point)"))
        elif ev["event"] == "point" and not quiet:
            r = ev["row"]
            lap = f"lap {r['lap_time_s']:.3f} s" if r["lap_time_s"] == r["lap_time_s"] else "no lap"
            it = f"{r['iterations']} it ({r['warm_start']})" if r["warm_start"] else ""
            again = (f" (run again: lost on {', '.join(ev['rerun_after'])})" if ev.get("rerun_after") else "")
            say(f"[{ev['done']:>{len(str(ev['total']))}}/{ev['total']}] {_point_label(r['track'], r, names)}: {lap}  "
                f"{r['status']}  {it}  on {r['worker'] or '-'}{again}  | running {ev['running']}, failed {ev['failed']}, "
                f"ETA {_fmt_s(ev['eta_s'])}")
    return progress


def _point_label(track: str, values, names) -> str:
    """``track name=value ...`` of a point (``values`` by parameter name)."""
    return " ".join([track] + [f"{n}={values[n]:g}" for n in names])


def _dashboard_note() -> str:
    import importlib.util
    return "" if importlib.util.find_spec("bokeh") else " (its live pages need bokeh>=3.1: pip install bokeh)"


def _report(outcome, t0: float, wrote_plots: bool) -> None:
    from ocp.studies.sweep.store import median_iterations
    med = median_iterations(outcome.table)
    fmt = lambda v: "-" if v is None else f"{v:g}"
    ratio = f" ({med['warm'] / med['cold']:.0%} of cold)" if med["cold"] and med["warm"] is not None else ""
    say(f"solved {outcome.solved}, skipped {outcome.skipped} finished before, not converged {outcome.failed}, "
        f"pending {outcome.pending}; median iterations cold {fmt(med['cold'])}, warm {fmt(med['warm'])}{ratio}; "
        f"wall {time.perf_counter() - t0:.1f} s")
    lost = outcome.workers.get("lost", [])
    if lost:
        rerun = outcome.workers["rerun_points"]
        where = "; ".join(f"point {r['index']} ran again on {r['ran_on'] or '- (not finished)'}" for r in rerun)
        say(f"workers: {outcome.workers['at_start']} at the start, {len(outcome.workers['seen'])} in all, "
            f"{len(lost)} lost ({', '.join(e['worker'] for e in lost)})" + (f"; {where}" if where else ""))
    plots = ", plots/" if wrote_plots and outcome.state == "finished" else ""
    say(f"wrote sweep.csv, sweep.json, summary.json, points/{plots} to {outcome.out}")


def run(args) -> int:
    """Check everything, run the sweep, report; see the module docstring for the exit status."""
    t0 = time.perf_counter()
    if args.scheduler is not None and (args.workers is not None or args.dashboard is not None):
        raise UsageError("--workers and --dashboard are for the LocalCluster; with --scheduler the cluster has its own")
    if args.dashboard is not None:
        from ocp.studies.sweep.run import check_dashboard_address
        try:
            check_dashboard_address(args.dashboard, "--dashboard")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    from ocp.studies.sweep.spec import SweepSpecError, plan as make_plan
    try:
        plan = make_plan(spec_of_args(args))
    except SweepSpecError as exc:
        raise UsageError(str(exc)) from None
    out = output_folder(args.out)
    from mphub_sym.atomic import ResultFolderError
    from ocp.studies.sweep.store import check_sweep_folder
    try:
        check_sweep_folder(out)
    except ResultFolderError as exc:
        raise UsageError(str(exc)) from None
    client = _connect(args.scheduler) if args.scheduler is not None else None
    try:
        if client is not None and not args.no_compile:
            _check_workers_compiler(client)
        return _run_sweep(args, plan, out, client, t0)
    finally:
        if client is not None:
            _quiet_close(client)


def _run_sweep(args, plan, out, client, t0: float) -> int:
    from mphub_sym.atomic import ResultFolderError
    from mphub_sym.c_build import CompilerNotFoundError
    from ocp.studies.sweep.run import SchedulerLostError, run_sweep
    stop = Interrupts("sweep", "cancelling the running points; the finished ones stay in the folder",
                      signals=(signal.SIGINT, signal.SIGTERM))
    try:
        with stop:
            outcome = run_sweep(plan, out, client, workers=args.workers,
                                dashboard_address="127.0.0.1:8787" if args.dashboard is None else args.dashboard,
                                retry_failed=args.retry_failed, progress=_printer(args.quiet, plan.names),
                                should_stop=stop, plots=not args.no_plots, compile=not args.no_compile)
    except CompilerNotFoundError as exc:   # checked before anything is written
        raise UsageError(str(exc).splitlines()[0] + _NO_COMPILE_HINT) from None
    except ResultFolderError as exc:   # a point's folder, checked before anything is written
        raise UsageError(str(exc)) from None
    except SchedulerLostError as exc:   # not finished, like a point that did not converge: a re-run goes on
        warn(f"mphub sweep: {exc}")
        return EXIT_NOT_CONVERGED
    except KeyboardInterrupt:
        warn(f"\nmphub sweep: aborted; the finished points are in {out} and a re-run continues")
        return stop.exit_status
    _report(outcome, t0, wrote_plots=not args.no_plots)
    if outcome.state == "interrupted":
        warn(f"mphub sweep: interrupted; {outcome.pending} points are not solved yet: re-run the same sweep to continue")
        return stop.exit_status
    return EXIT_NOT_CONVERGED if outcome.failed else EXIT_OK


def _quiet_close(client) -> None:
    import logging
    logging.getLogger("distributed.client").setLevel(logging.CRITICAL)   # a lost scheduler: said already
    try:
        client.close(timeout=5)
    except Exception:   # the scheduler is gone
        pass
