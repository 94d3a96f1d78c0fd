"""Running a sweep on Dask distributed: submission in warm-start order, results written as they
come, resumption, faults, progress.

The client submits a point as soon as its warm-start parent has finished (the roots, one per
track, at once; a worker that would idle solves a waiting point without it), with the parent's
racing line and NLP point as the warm start: from memory when the parent was solved in this run,
from the parent's folder when it was solved in an earlier one.
When a parent did not converge, the nearest converged ancestor's warm start is used (or none).
Each result is written to its point's folder by the client as soon as it arrives (the folder is
the checkpoint); ``sweep.csv`` and ``summary.json`` are rewritten as a whole at the end, also
after an interrupt or a lost scheduler.

Faults: a solve that fails or does not converge is a result with its status; a worker process that
dies has its task run again on another worker by the scheduler (Dask's ``allowed-failures``, 3 by
default; a point that kills more workers is recorded as ``worker lost`` and retried by the next
run). The run watches the scheduler's ``all`` event topic (:class:`_ClusterWatch`): a worker that
leaves unexpectedly is reported with the points it had (a ``worker lost`` progress event), each
such point's result says that it ran again and where, and ``summary.json`` lists the workers
seen, the workers lost and the points run again; a lost scheduler cancels the futures, which ends the run with :class:`SchedulerLostError`
after the table of the finished points is written.
"""
from __future__ import annotations

import contextlib
import logging
import queue
import re
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from shlex import quote as shlex_quote

from . import store
from .worker import PointTask, WarmStart, solve_point

__all__ = ["SchedulerLostError", "NotASchedulerError", "SweepOutcome", "run_sweep", "local_cluster",
           "local_workers", "connect", "check_dashboard_address", "WAIT_S", "CONNECT_S", "CLOSE_S"]

WAIT_S = 0.05
"""How often (s) the client looks at its futures, the stop request and the scheduler."""
CONNECT_S = 10.0
"""How long (s) :func:`connect` waits for a scheduler to say who it is."""
CLOSE_S = 3.0
"""How long (s) the client and the LocalCluster each get to close; then the workers are killed."""
STOP_POLL_S = 0.2
"""How often (s) a LocalCluster's stop watch looks at the stop request."""


class NotASchedulerError(ConnectionError):
    """The address does not answer as a Dask scheduler (closed, silent, or another protocol)."""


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
    workers: dict = field(default_factory=dict)
    """The cluster's workers during the run (:meth:`_Run.worker_report`): ``at_start``, ``seen``
    (their addresses), ``lost`` (each with the points it had) and ``rerun_points``."""


_DASHBOARD = re.compile(r"^([^:\s]*):([^:]*)$")


def check_dashboard_address(address: str | None, what: str = "dashboard_address") -> str | None:
    """The address of a LocalCluster's dashboard, checked before the cluster starts; returns it
    stripped (None: no dashboard).

    Accepted: ``HOST:PORT`` (a name or IPv4 address of this machine) or ``:PORT`` (every
    interface), the port 0 (any free port) to 65535. The host is checked by binding a socket to
    each of its addresses on a free port, as the dashboard's server (Tornado's ``bind_sockets``)
    will, then closing it; a port already in use is left to Dask, which serves on another and
    says so. ``ValueError`` naming ``what``: another form, a port out of range, a host this
    machine cannot serve on (an unknown name, another machine's address)."""
    if address is None:
        return None
    text = str(address).strip()
    m = _DASHBOARD.match(text)
    if not m:
        raise ValueError(f"{what} {address!r}: write HOST:PORT (e.g. 127.0.0.1:8787) or :PORT (every interface); "
                         f"port 0 takes any free port")
    host, port = m.groups()
    if not re.fullmatch(r"[0-9]+", port) or int(port) > 65535:
        raise ValueError(f"{what} {address!r}: the port must be a whole number 0 to 65535, got {port!r}")
    try:
        _bind_each(host or "0.0.0.0")
    except OSError as exc:   # an unknown name (gaierror), an address of another machine
        raise ValueError(f"{what} {address!r}: {host} is not an address of this machine "
                         f"({exc.strerror or exc})") from None
    return text


def _bind_each(host: str) -> None:
    """Bind a TCP socket to each address of ``host`` on a free port and close it, as Tornado's
    ``bind_sockets`` opens the dashboard's (which leaves the socket open when a bind fails); like
    it, an IPv6 ``::1`` that ``localhost`` names on a machine without IPv6 is skipped."""
    import errno
    import socket
    for family, kind, proto, _, sockaddr in set(socket.getaddrinfo(host, 0, socket.AF_UNSPEC, socket.SOCK_STREAM,
                                                                   0, socket.AI_PASSIVE)):
        with socket.socket(family, kind, proto) as sock:
            if family == socket.AF_INET6 and hasattr(socket, "IPPROTO_IPV6"):
                sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
            try:
                sock.bind(sockaddr)
            except OSError as exc:
                if not (exc.errno == errno.EADDRNOTAVAIL and host == "localhost" and sockaddr[0] == "::1"):
                    raise


def local_cluster(workers: int | None = None, dashboard_address: str = "127.0.0.1:8787"):
    """A Dask LocalCluster of ``workers`` processes (default: one per core), one thread each,
    and a client of it: ``(cluster, client)``.

    Both are returned at once and the workers start in the background (points wait for them):
    the client connects before any worker starts, since many workers starting on few cores keep
    the client's event loop busy for tens of seconds. Use it inside :func:`workers_ignore_sigint`."""
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=0, threads_per_worker=1, processes=True,
                           dashboard_address=dashboard_address, silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close(timeout=CLOSE_S)
        raise
    cluster.scale(local_workers(workers))
    return cluster, client


ONE_MALLOC_ARENA = 'MALLOC_ARENA_MAX="${MALLOC_ARENA_MAX:-1}"; export MALLOC_ARENA_MAX'
"""The worker's shell line that keeps glibc's allocator to its main arena (unless the environment
says otherwise). A Dask worker solves in a thread of its own, whose allocations glibc serves from
a per-thread arena: there MUMPS's work arrays, larger than such an arena's 64 MB heaps, are mapped
and unmapped at every factorisation, which ``keep_freed_memory`` cannot prevent, and a Berlin lap
took 1.2 times as long as in the main thread (docs/sweep.md)."""


@contextlib.contextmanager
def workers_ignore_sigint():
    """Worker processes that multiprocessing spawns inside never see SIGINT; yields a mark that
    :func:`spawned_workers` finds them by.

    Ctrl-C in a terminal reaches every process of the group; the client handles it (cancels the
    points, closes the cluster), so a worker should neither print a ``KeyboardInterrupt``
    traceback nor die before it is told to stop, also while it is still starting. A signal
    ignored at ``exec`` stays ignored (and Python then installs no handler), so the workers are
    spawned through a shell script, ``trap '' INT; exec python "$@"``, set as multiprocessing's
    executable for the duration (and removed after). The script also puts the mark in the
    process's environment (``MPHUB_SWEEP_WORKER``) and keeps the allocator to one arena
    (:data:`ONE_MALLOC_ARENA`)."""
    import multiprocessing
    import os
    import shutil
    import sys
    import tempfile
    from multiprocessing import spawn
    sh = shutil.which("sh")
    previous = spawn.get_executable()
    if sh is None or os.name != "posix":
        yield None
        return
    folder = tempfile.mkdtemp(prefix="mphub-sweep-")
    mark = os.path.basename(folder)
    wrapper = os.path.join(folder, "python-ignoring-sigint")
    from mphub_sym.atomic import atomic_write_text
    atomic_write_text(wrapper, f"#!{sh}\ntrap '' INT\nMPHUB_SWEEP_WORKER={mark}\nexport MPHUB_SWEEP_WORKER\n"
                               f"{ONE_MALLOC_ARENA}\n"
                               f"exec {shlex_quote(os.fsdecode(previous or sys.executable))} \"$@\"\n")
    os.chmod(wrapper, 0o700)
    multiprocessing.set_executable(wrapper)
    try:
        yield mark
    finally:
        multiprocessing.set_executable(previous)
        shutil.rmtree(folder, ignore_errors=True)


def spawned_workers(mark: str | None) -> list:
    """The worker processes spawned inside :func:`workers_ignore_sigint` with ``mark``, not
    multiprocessing's resource tracker (``psutil.Process``, which knows its start time: a process
    id reused later is not touched)."""
    import psutil
    if mark is None:
        return []
    procs = []
    for proc in psutil.Process().children(recursive=True):
        try:
            if proc.environ().get("MPHUB_SWEEP_WORKER") == mark and "--multiprocessing-fork" in proc.cmdline():
                procs.append(proc)
        except psutil.Error:   # gone, or not ours to read
            pass
    return procs


def local_workers(workers: int | None = None) -> int:
    """The number of worker processes of a LocalCluster: ``workers``, else one per core."""
    import os
    return workers or os.cpu_count() or 1


def connect(address: str, timeout: float = CONNECT_S):
    """A ``distributed.Client`` of the Dask scheduler at ``address`` (``tcp://HOST:PORT``).

    The other end is first asked who it is (Dask's handshake, then its ``identity`` message), each
    step bounded by ``timeout`` s (with 50 % slack for the connection's own retries): a closed
    port, a server that says nothing, one that hangs up or answers in another protocol (an HTTP
    server) raise :class:`NotASchedulerError` within ``2.5 * timeout`` s."""
    import asyncio

    from distributed import Client
    identity = asyncio.run(_identity(address, timeout))
    if not isinstance(identity, dict) or identity.get("type") != "Scheduler":
        kind = identity.get("type") if isinstance(identity, dict) else type(identity).__name__
        raise NotASchedulerError(f"{address} is not a Dask scheduler (it says it is a {kind!r})")
    return Client(address, timeout=timeout)


async def _identity(address: str, timeout: float):
    """What the other end at ``address`` answers to Dask's ``identity`` message."""
    import asyncio

    from distributed.comm import CommClosedError, connect as comm_connect
    comm, t0 = None, time.monotonic()
    try:
        comm = await asyncio.wait_for(comm_connect(address, timeout=timeout), 1.5 * timeout)
        await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout)
        return await asyncio.wait_for(comm.read(), timeout)
    except asyncio.TimeoutError:
        raise NotASchedulerError(f"no answer from {address} in {time.monotonic() - t0:.0f} s: "
                                 f"is it a Dask scheduler?") from None
    except CommClosedError:
        raise NotASchedulerError(f"{address} closed the connection without answering: is it a Dask scheduler?") from None
    except OSError as exc:   # refused until the timeout, unreachable, unknown host
        raise NotASchedulerError(f"cannot connect to {address}: {_first_line(exc)}: is a Dask scheduler "
                                 f"running there?") from None
    except Exception as exc:   # bytes that are not Dask's protocol
        raise NotASchedulerError(f"{address} does not speak Dask's protocol ({type(exc).__name__}: "
                                 f"{_first_line(exc)}): is it a Dask scheduler?") from None
    finally:
        if comm is not None:
            comm.abort()


def _first_line(exc: BaseException) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


class _ClusterWatch:
    """The scheduler's ``all`` event topic for the length of a run: ``add-worker`` and
    ``remove-worker`` (with the tasks the worker was processing, and whether its leaving was
    ``expected``: retired or closed, not lost). The client's event loop delivers the events; the
    run's loop takes them with :meth:`events`. A client takes one handler a topic: a handler of the
    caller's own for that topic goes on receiving every event while the run lasts and is the
    topic's handler again after it."""

    TOPIC = "all"

    def __init__(self, client) -> None:
        self.client = client
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        # distributed has no public getter for a topic's handler
        self._callers = getattr(client, "_event_handlers", {}).get(self.TOPIC)
        client.subscribe_topic(self.TOPIC, self._deliver)

    def _deliver(self, event) -> None:
        self._queue.put(event)
        if self._callers is not None:
            self._callers(event)

    def events(self) -> list[dict]:
        """The event messages delivered since the last call, oldest first."""
        out = []
        while True:
            try:
                _, msg = self._queue.get_nowait()
            except queue.Empty:
                return out
            if isinstance(msg, dict):
                out.append(msg)

    def close(self) -> None:
        try:
            if self._callers is not None:
                self.client.subscribe_topic(self.TOPIC, self._callers)
            else:
                self.client.unsubscribe_topic(self.TOPIC)
                # distributed's unsubscribe leaves the handler in place: a later run would take it
                # for the caller's
                getattr(self.client, "_event_handlers", {}).pop(self.TOPIC, None)
        except Exception:   # no scheduler to tell, or the client closed
            pass


class _Run:
    """The state of one run (the client side)."""

    def __init__(self, plan, out: Path, client, progress, retry_failed: bool, compile: bool = True) -> None:
        self.plan, self.out, self.client, self.progress, self.compile = plan, out, client, progress, compile
        self.points = plan.points
        self.children = {p.index: [] for p in self.points}
        for p in self.points:
            if p.parent is not None:
                self.children[p.parent].append(p.index)
        self.fill_order = self._fill_order()
        self.rows: dict[int, dict] = {}
        self.settled: set[int] = set()      # finished (before or now), or given up in this run
        self.converged: set[int] = set()
        self.futures: dict = {}             # future -> point index
        self.point_of_key: dict[str, int] = {}
        self.submitted: set[int] = set()
        self.workers_at_start = 0
        self.workers_seen: dict[str, None] = {}     # addresses, in the order they were seen
        self.lost: list[dict] = []                  # {"worker", "t_s", "points"}
        self.rerun: dict[int, list[str]] = {}       # point index -> the lost workers it was on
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
        task = PointTask.of(self.plan, p, self.warm_for(i, fresh), compile=self.compile)
        fut = self.client.submit(solve_point, task, key=f"mphub-sweep-{i}-{p.key[:8]}-{uuid.uuid4().hex[:8]}",
                                 priority=-p.depth, pure=False)
        self.futures[fut] = i
        self.point_of_key[str(fut.key)] = i
        self.submitted.add(i)

    def submit_children(self, i: int, fresh: WarmStart | None) -> None:
        for c in self.children[i]:
            if c not in self.settled and c not in self.submitted:
                self.submit(c, fresh)

    def _fill_order(self) -> list[int]:
        """The points by the size of their warm-start subtree (largest first), then the shallower,
        then the first: the order in which :meth:`fill_idle_workers` takes waiting points."""
        size = {}
        for p in sorted(self.points, key=lambda q: -q.depth):    # children before their parents
            size[p.index] = 1 + sum(size[c] for c in self.children[p.index])
        return sorted(size, key=lambda i: (-size[i], self.points[i].depth, i))

    def fill_idle_workers(self) -> None:
        """Start waiting points without their parent's warm start while workers would idle.

        A sweep's points wait for their warm-start parent; at the start that is the root alone,
        so all but one worker would wait for a cold solve to end. Until the run's first result, a
        worker with nothing to run solves instead the waiting point with the largest subtree (then
        the shallower, then the first), from its nearest converged ancestor's warm start if it has
        one, else cold: it ends when the parent would have, and its children warm-start from it.
        Later a worker waits: a parent then has part of its solve behind it, and its warm start
        beats a cold solve."""
        if len(self.settled) > self.skipped:    # a result of this run is in
            return
        waiting = [i for i in self.fill_order if i not in self.settled and i not in self.submitted]
        if not waiting or self.runnable():
            return
        try:
            idle = sum(self.client.nthreads().values()) - len(self.futures)
        except Exception:   # the scheduler is going away: the loop finds out
            return
        for i in waiting[:max(idle, 0)]:
            self.submit(i)

    # --- results ------------------------------------------------------------------------------
    def on_result(self, i: int, res: dict) -> None:
        p = self.points[i]
        if res["stopped"]:          # asked to stop: not a result, the next run solves it
            return
        store.write_point(self.out, p, res)
        self.rows[i] = store.result_row(p, res)
        self.workers_seen.setdefault(res["worker"])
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

    # --- the cluster's workers ------------------------------------------------------------------
    def on_cluster_event(self, msg: dict) -> None:
        """Note a worker that joins; report one that is lost (removed, not expected) with the
        points of this run it had, which the scheduler runs again elsewhere."""
        worker = msg.get("worker")
        if worker is None:
            return
        if msg.get("action") == "add-worker":
            self.workers_seen.setdefault(worker)
            self.fill_idle_workers()
        elif msg.get("action") == "remove-worker" and not msg.get("expected"):
            self.workers_seen.setdefault(worker)
            running = set(self.futures.values())
            had = {self.point_of_key.get(str(k)) for k in msg.get("processing-tasks", ())}
            points = sorted(i for i in had if i in running)
            elapsed = time.perf_counter() - self.t_start if self.t_start is not None else 0.0
            self.lost.append({"worker": worker, "t_s": round(elapsed, 3), "points": points})
            for i in points:
                self.rerun.setdefault(i, []).append(worker)
            if self.progress is not None:
                self.progress({"event": "worker lost", "worker": worker, "points": [self.points[i] for i in points],
                               "t_s": elapsed})

    def worker_report(self) -> dict:
        """The workers of this run for ``summary.json``: ``at_start`` (as the start said),
        ``seen`` (every address that joined, ran a point or was lost), ``lost`` (each worker with
        the folders of the points it had), ``rerun_points`` (each point run again: its folder,
        the lost workers it was on and the worker whose result it has, empty if none yet)."""
        folder = lambda i: self.points[i].folder
        return {"at_start": self.workers_at_start, "seen": list(self.workers_seen),
                "lost": [{"worker": e["worker"], "t_s": e["t_s"], "points": [folder(i) for i in e["points"]]}
                         for e in self.lost],
                "rerun_points": [{"index": i, "folder": folder(i), "lost_on": list(on),
                                  "ran_on": self.rows[i]["worker"] if i in self.rows else ""}
                                 for i, on in sorted(self.rerun.items())]}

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
                       "running": self.running(), "failed": failed, "eta_s": eta,
                       "rerun_after": list(self.rerun.get(i, ()))})

    # --- the loop -----------------------------------------------------------------------------
    def loop(self, should_stop) -> str:
        """Submit, collect, resubmit until every point is settled; returns the run's state.

        The futures are polled (``Future.done`` reads the client's own state), never waited on
        through the client's event loop: with many workers starting on few cores that loop can be
        busy for tens of seconds, and a stop request must not wait for it."""
        self.t_start = time.perf_counter()
        watch = _ClusterWatch(self.client)
        try:
            return self._collect(should_stop, watch)
        finally:
            watch.close()

    def _collect(self, should_stop, watch: _ClusterWatch) -> str:
        for i in self.runnable():
            self.submit(i)
        self.fill_idle_workers()
        while self.futures:
            if should_stop is not None and should_stop():
                return "interrupted"
            done = [fut for fut in self.futures if fut.done()]
            # then the events: all that the scheduler sent before those results are in by now
            for msg in watch.events():
                self.on_cluster_event(msg)
            if not done:
                time.sleep(WAIT_S)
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
              retry_failed: bool = False, progress=None, should_stop=None, plots: bool = True,
              compile: bool = True) -> SweepOutcome:
    """Run the points of ``plan`` that ``out`` does not hold yet and write the sweep's files.

    Parameters
    ----------
    plan : a checked :class:`~ocp.studies.sweep.spec.SweepPlan`. out : the output folder.
    client : a ``distributed.Client``; None starts a LocalCluster of ``workers`` processes (one
        per core by default, one thread each, dashboard at ``dashboard_address``, checked first:
        :func:`check_dashboard_address` raises ``ValueError``) and closes it at the end.
    retry_failed : solve again the finished points that did not converge.
    progress : callable receiving ``{"event": "start" | "point" | "worker lost" | "end", ...}``
        dicts: ``start`` with the counts and the ``workers`` at the start; ``point`` with its
        ``row``, the counts, the ETA and ``rerun_after`` (the lost workers the point was on, empty
        unless it ran again); ``worker lost`` with the ``worker``, the ``points``
        (:class:`~ocp.studies.sweep.spec.SweepPoint`) it had and the time ``t_s`` into the
        run; ``end`` with the :class:`SweepOutcome`.
    should_stop : callable checked every :data:`WAIT_S` s; when true the run stops: queued and
        running points are cancelled (their folders are not written), the table is written.
    compile : solve each point's NLP in compiled C (cached); else in CasADi's virtual machine. For
        a LocalCluster the C compiler is checked before anything is written
        (``mphub_sym.c_build.CompilerNotFoundError``); on a given ``client`` a point without one is
        recorded as an error.

    A LocalCluster started here is closed on every way out, bounded in time (:data:`CLOSE_S`;
    its workers are then killed).

    The folders of the points to solve are checked first (``store.check_point_folders``: a user's
    file named like a point's raises ``mphub_sym.atomic.ResultFolderError`` before anything is
    written); a point's files replace those of its earlier result, a user's other files stay.

    Returns a :class:`SweepOutcome`; raises :class:`SchedulerLostError` when the scheduler is lost
    (after writing the table and summary: re-running continues) and re-raises a
    ``KeyboardInterrupt`` after doing the same.
    """
    if client is None:
        dashboard_address = check_dashboard_address(dashboard_address)
    out = store.check_sweep_folder(out)
    run = _Run(plan, out, None, progress, retry_failed, compile)
    store.check_point_folders(out, [p for p in plan.points if p.index not in run.settled])
    if plots:
        from .plots import check_plots_folder
        check_plots_folder(out, plan)
    if compile and client is None and len(run.settled) < len(plan.points):
        from mphub_sym.c_build import check_compiler
        check_compiler()   # CompilerNotFoundError before anything is written
    out.mkdir(parents=True, exist_ok=True)
    _write_tables(run, "running")
    store.write_manifest(out, plan)
    cluster, dashboard, mark = None, None, None
    state = "finished"
    scope = contextlib.ExitStack()
    try:
        if client is None and len(run.settled) < len(plan.points):
            scope.enter_context(_log_levels_restored())
            mark = scope.enter_context(workers_ignore_sigint())
            cluster, client = local_cluster(workers, dashboard_address)
            if should_stop is not None:
                scope.enter_context(_workers_killed_on_stop(cluster, mark, should_stop))
            dashboard = cluster.dashboard_link
        run.client = client
        if client is not None:
            run.workers_at_start = (local_workers(workers) if cluster is not None else
                                    len(client.scheduler_info()["workers"]))
        n_workers = run.workers_at_start
        if progress is not None:
            progress({"event": "start", "total": len(plan.points), "skipped": run.skipped,
                      "to_solve": len(plan.points) - run.skipped, "dashboard": dashboard,
                      "scheduler": getattr(getattr(client, "scheduler", None), "address", None),
                      "workers": n_workers})
        if client is not None:
            state = run.loop(should_stop)
    except KeyboardInterrupt:
        state = "interrupted"
        raise
    finally:
        if run.futures and cluster is None:   # a cluster of ours is closed instead
            run.cancel()
        if cluster is not None:
            _close(client, cluster, mark)
        scope.close()
        df = _write_tables(run, state)
    if plots and state == "finished":
        from .plots import write_plots
        write_plots(out, plan, df)
    outcome = SweepOutcome(table=df, out=out, solved=run.solved, skipped=run.skipped,
                           failed=int((~df["converged"] & (df["status"] != "pending")).sum()),
                           pending=int((df["status"] == "pending").sum()), state=state, dashboard=dashboard,
                           workers=run.worker_report())
    if progress is not None:
        progress({"event": "end", "outcome": outcome})
    if state == "scheduler lost":
        raise SchedulerLostError(f"lost the connection to the Dask scheduler after {run.solved} points of this run; "
                                 f"{outcome.pending} points are not solved yet: re-run the same sweep into {out} "
                                 f"to continue")
    return outcome


@contextlib.contextmanager
def _workers_killed_on_stop(cluster, mark: str | None, should_stop):
    """While inside, a thread looks at ``should_stop`` every :data:`STOP_POLL_S` s; once it is
    true the LocalCluster's worker processes are killed (their nannies told not to restart them),
    also those that start later.

    Their points are cancelled anyway, and many workers on few cores (still starting, or in IPOPT)
    starve the client, whose calls into Dask then take tens of seconds: killing them first makes
    the stop quick whatever their number."""
    import threading
    done = threading.Event()

    def watch() -> None:
        while not done.wait(STOP_POLL_S):
            if should_stop():
                _quiet_cluster_logs()
                for nanny in list(cluster.workers.values()):   # also those that start meanwhile
                    nanny.close_gracefully(reason="mphub-sweep-stop")   # no restart when its process dies
                _kill(spawned_workers(mark))

    thread = threading.Thread(target=watch, name="mphub-sweep-stop", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join(timeout=CLOSE_S)


def _close(client, cluster, mark: str | None) -> None:
    """Close the client and the LocalCluster, each within :data:`CLOSE_S`, then kill the worker
    processes still alive (a worker busy in IPOPT, or still starting, does not stop in time)."""
    _quiet_cluster_logs()
    for thing in (client, cluster):
        try:
            thing.close(timeout=CLOSE_S)
        except Exception:   # closing after a fault or past the timeout: the workers are killed below
            pass
    _kill(spawned_workers(mark))


_CLUSTER_LOGS = ("distributed", "tornado.application", "asyncio")


def _quiet_cluster_logs() -> None:
    """Silence what the cluster's machinery logs about workers killed on purpose (nannies that
    failed to start them, lost heartbeats); the sweep says what happened in one line. The run
    puts the levels back at its end (:func:`_log_levels_restored`)."""
    for name in _CLUSTER_LOGS:
        logging.getLogger(name).setLevel(logging.CRITICAL)


@contextlib.contextmanager
def _log_levels_restored():
    levels = {name: logging.getLogger(name).level for name in _CLUSTER_LOGS}
    try:
        yield
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def _kill(procs: list) -> None:
    """SIGKILL each process (not waited for here: multiprocessing reaps its own children)."""
    import psutil
    for proc in procs:
        try:
            proc.kill()
        except psutil.Error:   # gone already
            pass


def _write_tables(run: _Run, state: str):
    df = store.table(run.plan, run.rows)
    # the summary first: it marks the folder as a sweep's (check_result_folder) from the first moment
    store.write_summary(run.out, run.plan, df, state, {"solved_this_run": run.solved, "skipped_this_run": run.skipped,
                                                       "workers": run.worker_report()})
    store.write_table(run.out, df)
    return df

