"""Running a sweep on Dask distributed: submission in warm-start order, results written as they
come, resumption, faults, progress.

The client submits a point as soon as its warm-start parent has finished (the roots, one per
track, at once), with the parent's racing line and NLP point as the warm start: from memory when
the parent was solved in this run, from the parent's folder when it was solved in an earlier one.
When a parent did not converge, the nearest converged ancestor's warm start is used (or none).
Each result is written to its point's folder by the client as soon as it arrives (the folder is
the checkpoint); ``sweep.csv`` and ``summary.json`` are rewritten as a whole at the end, also
after an interrupt or a lost scheduler.

Faults: a solve that fails or does not converge is a result with its status; a worker process that
dies has its task run again on another worker by the scheduler (Dask's ``allowed-failures``, 3 by
default; a point that kills more workers is recorded as ``worker lost`` and retried by the next
run); a lost scheduler cancels the futures, which ends the run with :class:`SchedulerLostError`
after the table of the finished points is written.
"""
from __future__ import annotations

import logging
import time
import uuid
from concurrent.futures import CancelledError
from dataclasses import dataclass
from pathlib import Path

from . import sweep_store as store
from .sweep_worker import PointTask, WarmStart, solve_point

__all__ = ["SchedulerLostError", "SweepOutcome", "run_sweep", "local_cluster", "WAIT_S"]

WAIT_S = 1.0
"""How often (s) the client looks at the stop request and the scheduler while points run."""


class SchedulerLostError(RuntimeError):
    """The connection to the Dask scheduler was lost; finished points are on disk."""


@dataclass
class SweepOutcome:
    """What a run did: the ``table`` (DataFrame, also ``sweep.csv``), the output folder, how many
    points were ``solved`` in this run and ``skipped`` (finished before), how many finished points
    did not converge (``failed``), how many are ``pending``, the run's ``state`` (``finished``,
    ``interrupted``, ``scheduler lost``) and the ``dashboard`` address of a cluster it started."""

    table: object
    out: Path
    solved: int
    skipped: int
    failed: int
    pending: int
    state: str
    dashboard: str | None = None


def local_cluster(workers: int | None = None, dashboard_address: str = "127.0.0.1:8787"):
    """A Dask LocalCluster of ``workers`` processes (default: one per core), one thread each."""
    import os

    from distributed import LocalCluster
    n = workers or os.cpu_count() or 1
    return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=dashboard_address,
                        silence_logs=logging.ERROR)


class _Run:
    """The state of one run (the client side)."""

    def __init__(self, plan, out: Path, client, progress, retry_failed: bool) -> None:
        self.plan, self.out, self.client, self.progress = plan, out, client, progress
        self.points = plan.points
        self.children = {p.index: [] for p in self.points}
        for p in self.points:
            if p.parent is not None:
                self.children[p.parent].append(p.index)
        self.rows: dict[int, dict] = {}
        self.settled: set[int] = set()      # finished (before or now), or given up in this run
        self.converged: set[int] = set()
        self.futures: dict = {}             # future -> point index
        self.submitted: set[int] = set()
        self.skipped = self.solved = self.failed_now = 0
        self.t_start = None
        self._scan(retry_failed)

    # --- what is on disk ----------------------------------------------------------------------
    def _scan(self, retry_failed: bool) -> None:
        for p in self.points:
            summary = store.finished_point(self.out, p)
            if summary is None or (retry_failed and not summary.get("converged")):
                continue
            self.rows[p.index] = store.summary_row(p, summary)
            self.settled.add(p.index)
            self.skipped += 1
            if summary.get("converged"):
                self.converged.add(p.index)

    def warm_for(self, i: int, fresh: WarmStart | None = None) -> WarmStart | None:
        """The warm start of point ``i``: ``fresh`` (its parent's, just solved) or that of its
        nearest converged ancestor, read from that ancestor's folder."""
        if fresh is not None:
            return fresh
        p = self.points[i].parent
        while p is not None:
            if p in self.converged:
                warm = store.load_warm_start(self.out, self.points[p])
                if warm is not None:
                    return warm
            p = self.points[p].parent
        return None

    # --- submission ---------------------------------------------------------------------------
    def runnable(self) -> list[int]:
        return [p.index for p in self.points if p.index not in self.settled and p.index not in self.submitted
                and (p.parent is None or p.parent in self.settled)]

    def submit(self, i: int, fresh: WarmStart | None = None) -> None:
        p = self.points[i]
        task = PointTask.of(self.plan, p, self.warm_for(i, fresh))
        fut = self.client.submit(solve_point, task, key=f"mphub-sweep-{i}-{p.key[:8]}-{uuid.uuid4().hex[:8]}",
                                 priority=-p.depth, pure=False)
        self.futures[fut] = i
        self.submitted.add(i)

    def submit_children(self, i: int, fresh: WarmStart | None) -> None:
        for c in self.children[i]:
            if c not in self.settled and c not in self.submitted:
                self.submit(c, fresh)

    # --- results ------------------------------------------------------------------------------
    def on_result(self, i: int, res: dict) -> None:
        p = self.points[i]
        if res["stopped"]:          # asked to stop: not a result, the next run solves it
            return
        store.write_point(self.out, p, res)
        self.rows[i] = store.result_row(p, res)
        self.settled.add(i)
        self.solved += 1
        fresh = None
        if res["success"]:
            self.converged.add(i)
            fresh = WarmStart.from_result(res, p.folder)
        else:
            self.failed_now += 1
        self.submit_children(i, fresh)
        self.report(i)

    def on_task_error(self, i: int, exc: BaseException) -> None:
        from distributed import KilledWorker
        status = "worker lost" if isinstance(exc, KilledWorker) else f"task error: {type(exc).__name__}: {exc}"
        self.rows[i] = store.result_row(self.points[i], {}, status=status)
        self.settled.add(i)
        self.failed_now += 1
        self.submit_children(i, None)
        self.report(i)

    # --- progress -----------------------------------------------------------------------------
    def running(self) -> int:
        try:
            keys = {f.key for f in self.futures}
            busy = sum(1 for ks in self.client.processing().values() for k in ks if k in keys)
            return min(busy, sum(self.client.nthreads().values()))   # processing includes queued on a worker
        except Exception:   # the scheduler is going away: the loop finds out
            return 0

    def report(self, i: int) -> None:
        if self.progress is None:
            return
        total = len(self.points)
        remaining = total - len(self.settled)
        elapsed = time.perf_counter() - self.t_start
        eta = elapsed / self.solved * remaining if self.solved else None
        failed = sum(1 for r in self.rows.values() if not r["converged"])
        self.progress({"event": "point", "row": self.rows[i], "done": len(self.settled), "total": total,
                       "running": self.running(), "failed": failed, "eta_s": eta})

    # --- the loop -----------------------------------------------------------------------------
    def loop(self, should_stop) -> str:
        from distributed import wait
        self.t_start = time.perf_counter()
        for i in self.runnable():
            self.submit(i)
        while self.futures:
            if should_stop is not None and should_stop():
                return "interrupted"
            try:
                done, _ = wait(list(self.futures), timeout=WAIT_S, return_when="FIRST_COMPLETED")
            except CancelledError:
                return "scheduler lost"
            except TimeoutError:
                done = set()
            for fut in done:
                i = self.futures.pop(fut)
                if fut.status == "finished":
                    self.on_result(i, fut.result())
                elif fut.status == "cancelled":
                    return "scheduler lost"
                else:
                    self.on_task_error(i, fut.exception())
                fut.release()
            if self.client.status not in ("running", "connecting"):
                return "scheduler lost"
        return "finished"

    def cancel(self) -> None:
        futures = list(self.futures)
        self.futures.clear()
        try:
            self.client.cancel(futures, force=True)
        except Exception:   # no scheduler to tell
            pass


def run_sweep(plan, out, client=None, *, workers: int | None = None, dashboard_address: str = "127.0.0.1:8787",
              retry_failed: bool = False, progress=None, should_stop=None, plots: bool = True) -> SweepOutcome:
    """Run the points of ``plan`` that ``out`` does not hold yet and write the sweep's files.

    Parameters
    ----------
    plan : a checked :class:`~ocp.sweep_spec.SweepPlan`. out : the output folder.
    client : a ``distributed.Client``; None starts a LocalCluster of ``workers`` processes (one
        per core by default, one thread each, dashboard at ``dashboard_address``) and closes it at
        the end.
    retry_failed : solve again the finished points that did not converge.
    progress : callable receiving ``{"event": "start" | "point" | "end", ...}`` dicts.
    should_stop : callable checked every :data:`WAIT_S` s; when true the run stops: queued and
        running points are cancelled (their folders are not written), the table is written.

    Returns a :class:`SweepOutcome`; raises :class:`SchedulerLostError` when the scheduler is lost
    (after writing the table and summary: re-running continues) and re-raises a
    ``KeyboardInterrupt`` after doing the same.
    """
    out = store.check_sweep_folder(out)
    run = _Run(plan, out, None, progress, retry_failed)
    out.mkdir(parents=True, exist_ok=True)
    _write_tables(run, "running")
    store.write_manifest(out, plan)
    cluster, dashboard = None, None
    state = "finished"
    try:
        if client is None and len(run.settled) < len(plan.points):
            from distributed import Client
            cluster = local_cluster(workers, dashboard_address)
            client = Client(cluster)
            dashboard = cluster.dashboard_link
        run.client = client
        if progress is not None:
            progress({"event": "start", "total": len(plan.points), "skipped": run.skipped,
                      "to_solve": len(plan.points) - run.skipped, "dashboard": dashboard,
                      "scheduler": getattr(getattr(client, "scheduler", None), "address", None),
                      "workers": len(client.scheduler_info()["workers"]) if client is not None else 0})
        if client is not None:
            state = run.loop(should_stop)
    except KeyboardInterrupt:
        state = "interrupted"
        raise
    finally:
        if run.futures:
            run.cancel()
        if cluster is not None:
            _close(client, cluster)
        df = _write_tables(run, state)
    if plots and state == "finished":
        from .sweep_plots import write_plots
        write_plots(out, plan, df)
    outcome = SweepOutcome(table=df, out=out, solved=run.solved, skipped=run.skipped,
                           failed=int((~df["converged"] & (df["status"] != "pending")).sum()),
                           pending=int((df["status"] == "pending").sum()), state=state, dashboard=dashboard)
    if progress is not None:
        progress({"event": "end", "outcome": outcome})
    if state == "scheduler lost":
        raise SchedulerLostError(f"lost the connection to the Dask scheduler after {run.solved} points of this run; "
                                 f"{outcome.pending} points are not solved yet: re-run the same sweep into {out} "
                                 f"to continue")
    return outcome


def _close(client, cluster) -> None:
    for thing in (client, cluster):
        try:
            thing.close()
        except Exception:   # closing after a fault: nothing more to save
            pass


def _write_tables(run: _Run, state: str):
    df = store.table(run.plan, run.rows)
    # the summary first: it marks the folder as a sweep's (check_result_folder) from the first moment
    store.write_summary(run.out, run.plan, df, state, {"solved_this_run": run.solved, "skipped_this_run": run.skipped})
    store.write_table(run.out, df)
    return df

