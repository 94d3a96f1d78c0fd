"""One point of a sweep, solved where it runs (a Dask worker, or the calling process).

:func:`solve_point` is the task: it solves one lap with ``ocp.solve_lap``, warm-started from a
neighbour's :class:`WarmStart` when it has one, and returns everything the point's folder holds
as plain data (the caller writes the folder, so a worker on another machine needs no shared file
system). It never raises for a failed solve: an error is returned with its status.

The compiled interval library is built once per machine: a solve holds an exclusive lock on a file
in the compile cache folder from its start until IPOPT's first iteration, which covers the build
(and the compile, if the library is not cached yet); a second worker on the machine waits and then
loads the cached library instead of compiling it again.
"""
from __future__ import annotations

import contextlib
import os
import socket
import time
import traceback
from dataclasses import dataclass

import numpy as np

__all__ = ["WarmStart", "NLPPoint", "PointTask", "solve_point", "machine_build_lock"]


@dataclass(frozen=True)
class NLPPoint:
    """The NLP's primal-dual point of a solved lap (``LapResult.nlp``'s ``w``, ``lam_x``,
    ``lam_g``): a solve on the same grid starts from it."""

    w: np.ndarray
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None


@dataclass(frozen=True)
class WarmStart:
    """What a neighbour's solve hands on: its racing line (any grid: interpolated) and its NLP
    point (same grid: primal and dual). ``source`` names the neighbour (its folder)."""

    racing_line: object
    nlp: NLPPoint | None
    source: str

    @classmethod
    def from_result(cls, result: dict, source: str) -> "WarmStart":
        """What a converged :func:`solve_point` ``result`` hands on (its racing line, read
        through :meth:`~ocp.formats.racing_line.RacingLine.from_json`, and its NLP point)."""
        from ...formats.racing_line import RacingLine
        return cls(racing_line=RacingLine.from_json(result["racing_line"]), nlp=result["nlp"], source=source)


@dataclass(frozen=True)
class PointTask:
    """Everything a worker needs for one point (picklable, no file paths)."""

    index: int
    key: str
    folder: str
    values: dict
    track: object
    car_vector: np.ndarray
    car_name: str
    car_source: str | None
    step_m: float
    max_iter: int
    warm: WarmStart | None
    compile: bool = True

    @classmethod
    def of(cls, plan, point, warm: WarmStart | None, compile: bool = True) -> "PointTask":
        """The task of ``point`` of a :class:`~ocp.studies.sweep.spec.SweepPlan`, warm-started from ``warm``;
        ``compile``: the NLP in compiled C (else CasADi's virtual machine, the same problem)."""
        return cls(index=point.index, key=point.key, folder=point.folder, values=point.values,
                   track=plan.tracks[point.track], car_vector=point.car.vector(), car_name=plan.car_label,
                   car_source=plan.car_source, step_m=float(plan.spec.step_m), max_iter=int(plan.spec.max_iter),
                   warm=warm, compile=compile)


@contextlib.contextmanager
def machine_build_lock():
    """An exclusive lock on ``<compile cache>/.sweep-build.lock`` (``fcntl.flock``), shared by
    every process of this user on this machine; yields False (no lock) where it cannot be taken."""
    try:
        import fcntl

        from mphub_sym.c_build import make_private_folder

        from ...solver.compiled import library_folder
        folder = library_folder()
        make_private_folder(folder)   # as the compile cache makes it (each missing level 0700)
        fd = os.open(folder / ".sweep-build.lock", os.O_CREAT | os.O_RDWR, 0o600)
    except (ImportError, OSError):
        yield False
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield fd
    finally:
        os.close(fd)   # releases the lock if still held


def _where() -> tuple[str, str]:
    """The Dask worker's address (or ``local``) and this machine's host name."""
    try:
        from distributed import get_worker
        address = get_worker().address
    except (ImportError, ValueError):
        address = "local"
    return address, socket.gethostname()


def _warm_kind(warm: WarmStart | None, n_w: int | None, n_g: int | None) -> str:
    if warm is None:
        return "cold"
    nlp = warm.nlp
    if nlp is not None and nlp.lam_g is not None and nlp.w.size == n_w and nlp.lam_g.size == n_g:
        return "primal-dual"
    return "line"


def solve_point(task: PointTask, should_stop=None) -> dict:
    """Solve one point; returns its result as plain data.

    Keys: ``index``, ``key``, ``status`` (IPOPT's, or ``error``), ``success``, ``lap_time_s``,
    ``iterations``, ``solve_s``, ``build_s``, ``wall_s``, ``worker``, ``host``, ``pid``,
    ``compiled`` (this solve compiled the interval library), ``warm_start`` (``cold``,
    ``primal-dual`` or ``line``) and ``warm_from``, ``racing_line`` (the ``racing_line.json``
    document) and ``summary`` (``summary.json``'s) or None after an error, ``nlp`` (an
    :class:`NLPPoint` of a converged solve, else None), ``error`` (text or None), ``stopped``.
    """
    from mphub_sym.params import CarParams

    from ...solver.lap import solve_lap
    from ...formats.racing_line import racing_line_json
    from ...output.lap_files import lap_summary
    from .spec import SOLVER

    t0 = time.perf_counter()
    worker, host = _where()
    out = {"index": task.index, "key": task.key, "worker": worker, "host": host, "pid": os.getpid(),
           "compiled": False, "warm_from": task.warm.source if task.warm is not None else None,
           "racing_line": None, "summary": None, "nlp": None, "error": None, "stopped": False}
    lock = contextlib.ExitStack()
    try:
        car = CarParams.from_vector(task.car_vector)

        def progress(d: dict) -> None:
            if "stage" in d:
                out["compiled"] |= d["stage"].startswith("compiled")
            else:
                lock.close()   # the build is done: let the next solve on this machine build

        lock.enter_context(machine_build_lock())
        result = solve_lap(task.track, car, step_m=task.step_m, warm_start=task.warm, progress=progress,
                           car_name=task.car_name, car_source=task.car_source, max_iter=task.max_iter,
                           should_stop=should_stop, compile=task.compile,
                           **SOLVER)   # the solver settings the point's key names
        lock.close()
        nlp = result.nlp
        out["warm_start"] = _warm_kind(task.warm, nlp.w.size if nlp.w is not None else None,
                                       nlp.lam_g.size if nlp.lam_g is not None else None)
        extra = {"sweep_point": {"key": task.key, "index": task.index, "values": task.values,
                                 "folder": task.folder, "warm_start": out["warm_start"],
                                 "warm_from": out["warm_from"], "worker": worker, "host": host}}
        out.update(status=result.status, success=bool(result.success), lap_time_s=float(result.lap_time_s),
                   iterations=int(result.iterations), solve_s=float(result.solve_s), build_s=float(result.build_s),
                   stopped=bool(result.stopped), racing_line=racing_line_json(result),
                   summary=lap_summary(result, extra))
        if result.success and nlp.w is not None:
            out["nlp"] = NLPPoint(nlp.w, nlp.lam_x, nlp.lam_g)
    except Exception as exc:   # a point that fails is recorded and the sweep goes on
        lock.close()
        out.update(status="error", success=False, lap_time_s=float("nan"), iterations=0, solve_s=0.0,
                   build_s=0.0, warm_start=_warm_kind(task.warm, None, None),
                   error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=8))
    out["wall_s"] = time.perf_counter() - t0
    return out

