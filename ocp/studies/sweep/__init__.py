"""Setup sweeps: many laps as independent tasks on Dask distributed.

::

    import ocp
    df = ocp.sweep({"car": "seed", "tracks": ["rounded_rectangle"], "step_m": 5.0,
                    "vary": {"m": "1200:1400:3", "Cl": [0.8, 1.2]}}, out="sweep_out")

The spec and its checks are in :mod:`.spec`, the task a worker runs in :mod:`.worker`, the output
folder (also the checkpoint) in :mod:`.store`, the client's loop in :mod:`.run`, the plots in
:mod:`.plots`. The package itself (``ocp.sweep`` is its :func:`sweep`) imports none of them, nor
Dask, until :func:`sweep` is called, so a worker or ``mphub sweep --help`` that needs only the spec
stays light.
"""
from __future__ import annotations

__all__ = ["sweep", "as_spec"]


def as_spec(spec):
    """A :class:`~ocp.studies.sweep.spec.SweepSpec` from a spec, a dict of a sweep file's keys, or the
    path of a sweep file (TOML)."""
    from os import PathLike

    from .spec import SweepSpec, read_spec_file, spec_from_dict
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, dict):
        return spec_from_dict(spec)
    if isinstance(spec, (str, PathLike)):
        return read_spec_file(spec)
    raise TypeError(f"spec must be a SweepSpec, a dict or a sweep file path, got {type(spec).__name__}")


def sweep(spec, client=None, *, out="sweep_out", workers: int | None = None,
          dashboard_address: str = "127.0.0.1:8787", retry_failed: bool = False, progress=None,
          should_stop=None, plots: bool = True, compile: bool = True):
    """Solve a setup sweep and return its table.

    Parameters
    ----------
    spec : a :class:`~ocp.studies.sweep.spec.SweepSpec`, a dict of a sweep file's keys (``car``,
        ``tracks``, ``step_m``, ``vary``, ``sampling``, ``samples``, ``seed``, ``max_iter``) or a
        sweep file's path. Every point is checked before anything runs
        (:class:`~ocp.studies.sweep.spec.SweepSpecError`, a ``ValueError``).
    client : a ``distributed.Client`` of an existing cluster; None starts a LocalCluster of
        ``workers`` processes (default: one per core, one thread each) for the call.
    out : the output folder; points already finished in it are not solved again.
    retry_failed : also solve again the finished points that did not converge.
    progress : callable receiving event dicts (see :func:`ocp.studies.sweep.run.run_sweep`).
    should_stop : callable; when it returns true the run stops (finished points stay).
    plots : write ``OUT/plots/``.
    compile : solve each point's NLP in compiled C (the compiler is checked before anything runs
        on a LocalCluster: ``mphub_sym.c_build.CompilerNotFoundError``); False: in CasADi's VM.

    Returns
    -------
    pandas.DataFrame
        One row per point, also written to ``OUT/sweep.csv``: the varied parameters (named as
        the car fields), ``track``, ``lap_time_s``, ``status``, ``iterations``, ``solve_s``,
        ``worker``, then ``converged``, ``warm_start`` (``cold``, ``primal-dual`` or ``line``),
        ``warm_from``, ``wall_s``, ``compiled``, ``folder``. ``df.attrs["sweep"]`` holds the
        run's counts (solved, skipped, failed, pending, state).
    """
    from .run import run_sweep
    from .spec import plan as make_plan
    plan = make_plan(as_spec(spec))
    outcome = run_sweep(plan, out, client, workers=workers, dashboard_address=dashboard_address,
                        retry_failed=retry_failed, progress=progress, should_stop=should_stop, plots=plots,
                        compile=compile)
    df = outcome.table
    df.attrs["sweep"] = {"solved": outcome.solved, "skipped": outcome.skipped, "failed": outcome.failed,
                         "pending": outcome.pending, "state": outcome.state, "out": str(outcome.out)}
    return df
