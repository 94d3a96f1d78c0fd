"""A sweep's output folder, which is also its checkpoint.

::

    OUT/summary.json                       mphub.sweep/1: counts, state, iterations cold and warm
    OUT/sweep.json                         the manifest: the spec, the base car, every point
    OUT/sweep.csv                          one row per point (see COLUMNS)
    OUT/plots/                             lap time against each varied parameter, heat maps, deltas
    OUT/points/<track>/<point>/summary.json        the lap's summary and its sweep_point record
    OUT/points/<track>/<point>/racing_line.json    the lap (mphub.racing_line/1)
    OUT/points/<track>/<point>/warm_start.npz      the NLP's primal-dual point (converged laps)

Each point's folder is published as a whole (``mphub_sym.atomic.StagingFolder``) when its solve
returns, so an interrupted run leaves only complete points; like a lap's folder it lists what it
wrote in its manifest, and a point solved again replaces exactly those files (:data:`POINT_FILES`),
keeping every other file a user put there. A point is finished when its
``summary.json`` carries the point's key (car, track geometry, step, solver), so a re-run skips it
and a changed spec solves it again. The summary files are written atomically.
"""
from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from mphub_sym.atomic import (SUMMARY, StagingFolder, atomic_write_bytes, atomic_write_text, check_result_folder,
                               read_summary)

from .worker import NLPPoint, WarmStart

__all__ = ["SWEEP_SCHEMA", "POINT_ERROR_SCHEMA", "POINT_FILES", "POINT_KINDS", "COLUMNS", "check_sweep_folder",
           "check_point_folders", "finished_point",
           "write_point", "load_warm_start", "table", "write_table", "write_summary", "write_manifest",
           "pending_row", "result_row", "summary_row", "median_iterations"]

SWEEP_SCHEMA = "mphub.sweep/1"
POINT_ERROR_SCHEMA = "mphub.sweep_point_error/1"
COLUMNS = ("track", "lap_time_s", "status", "iterations", "solve_s", "worker", "converged", "warm_start",
           "warm_from", "wall_s", "compiled", "folder")
"""The columns of ``sweep.csv`` after the varied parameters (named as the car fields)."""
WARM_FILE = "warm_start.npz"
POINT_FILES = (SUMMARY, "racing_line.json", WARM_FILE)
"""Every name a point writes in its folder: a user's file of one of these names is refused, the
others are kept."""
POINT_KINDS = ("mphub.lap_summary/1", POINT_ERROR_SCHEMA)
"""The results a point's folder holds (its summary's schema: a solve's lap summary, or an error)."""


def check_sweep_folder(out) -> Path:
    """The output folder (``check_result_folder``), refused if it holds a result of another kind
    (a ``mphub lap`` folder): a sweep continues only its own folder."""
    return check_result_folder(out, "--out", kinds=(SWEEP_SCHEMA,))


def check_point_folders(out: Path, points) -> None:
    """The folders of ``points`` that exist, checked before any work as a lap's output folder is
    (``check_result_folder`` with :data:`POINT_KINDS` and :data:`POINT_FILES`): a user's file
    with the name of one a point writes, or a folder that cannot be written, raises
    ``ResultFolderError`` naming it; the user's other files are kept when the point is solved."""
    for p in points:
        folder = out / p.folder
        if os.path.lexists(folder):
            check_result_folder(folder, "the point folder", kinds=POINT_KINDS, names=POINT_FILES)


def finished_point(out: Path, point) -> dict | None:
    """The summary of ``point``'s finished result in ``out``, or None (no folder, another key)."""
    summary = read_summary(out / point.folder)
    if summary is None:
        return None
    record = summary.get("sweep_point") or {}
    return summary if record.get("key") == point.key else None


def write_point(out: Path, point, result: dict) -> Path:
    """Publish ``point``'s files from a :func:`~ocp.studies.sweep.worker.solve_point` result as one
    set: they replace the files of the point's earlier result, a user's other files stay."""
    target = out / point.folder
    with StagingFolder(target, names=POINT_FILES) as staging:
        if result["summary"] is not None:
            summary = result["summary"]
            atomic_write_text(staging.path / "racing_line.json", json.dumps(result["racing_line"]))
        else:
            summary = {"schema": POINT_ERROR_SCHEMA, "converged": False, "status": result["status"],
                       "error": result["error"], "traceback": result.get("traceback"),
                       "sweep_point": {"key": point.key, "index": point.index, "values": point.values,
                                       "folder": point.folder, "worker": result["worker"], "host": result["host"],
                                       "warm_start": result["warm_start"], "warm_from": result["warm_from"]}}
        summary = {**summary, "sweep_point": {**summary["sweep_point"], "compiled": bool(result["compiled"]),
                                              "wall_s": float(result["wall_s"])}}
        atomic_write_text(staging.path / "summary.json", json.dumps(summary, indent=2))
        nlp = result.get("nlp")
        if nlp is not None:
            buf = io.BytesIO()
            arrays = {"w": nlp.w}
            if nlp.lam_x is not None and nlp.lam_g is not None:
                arrays.update(lam_x=nlp.lam_x, lam_g=nlp.lam_g)
            np.savez(buf, **arrays)
            atomic_write_bytes(staging.path / WARM_FILE, buf.getvalue())
        staging.commit()
    return target


def load_warm_start(out: Path, point) -> WarmStart | None:
    """The warm start that ``point``'s finished folder hands on (its racing line and NLP point),
    or None if it did not converge or its files are gone."""
    from ...formats.racing_line import RacingLine, RacingLineError
    folder = out / point.folder
    summary = finished_point(out, point)
    if summary is None or not summary.get("converged"):
        return None
    try:
        line = RacingLine.from_json(folder / "racing_line.json")
    except (OSError, ValueError, RacingLineError):
        return None
    nlp = None
    try:
        with np.load(folder / WARM_FILE) as z:
            nlp = NLPPoint(z["w"], z["lam_x"] if "lam_x" in z else None, z["lam_g"] if "lam_g" in z else None)
    except (OSError, ValueError, KeyError):
        pass   # the line alone still warm-starts (interpolated)
    return WarmStart(racing_line=line, nlp=nlp, source=point.folder)


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def pending_row(point) -> dict:
    """The row of a point not solved yet."""
    return {**point.values, "track": point.track, "lap_time_s": float("nan"), "status": "pending",
            "iterations": np.nan, "solve_s": float("nan"), "worker": "", "converged": False, "warm_start": "",
            "warm_from": "", "wall_s": float("nan"), "compiled": False, "folder": point.folder}


def summary_row(point, summary: dict) -> dict:
    """A point's row from its folder's ``summary.json``."""
    rec = summary.get("sweep_point", {})
    return {**point.values, "track": point.track, "lap_time_s": _num(summary.get("lap_time_s")),
            "status": summary.get("status", "unknown"), "iterations": summary.get("iterations", 0),
            "solve_s": _num(summary.get("solve_s", 0.0)), "worker": rec.get("worker", ""),
            "converged": bool(summary.get("converged", False)), "warm_start": rec.get("warm_start", ""),
            "warm_from": rec.get("warm_from") or "", "wall_s": _num(rec.get("wall_s")),
            "compiled": bool(rec.get("compiled", False)), "folder": point.folder}


def result_row(point, result: dict, status: str | None = None) -> dict:
    """A point's row from a solve's result (or a task that failed: ``status`` given)."""
    if status is not None:
        return {**pending_row(point), "status": status}
    return {**point.values, "track": point.track, "lap_time_s": result["lap_time_s"], "status": result["status"],
            "iterations": result["iterations"], "solve_s": result["solve_s"], "worker": result["worker"],
            "converged": bool(result["success"]), "warm_start": result["warm_start"],
            "warm_from": result["warm_from"] or "", "wall_s": result["wall_s"], "compiled": bool(result["compiled"]),
            "folder": point.folder}


def table(plan, rows: dict):
    """The sweep's table (pandas DataFrame) in the plan's point order: the varied parameters, then
    :data:`COLUMNS`."""
    import pandas as pd
    records = [rows.get(p.index) or pending_row(p) for p in plan.points]
    df = pd.DataFrame.from_records(records, columns=[*plan.names, *COLUMNS])
    df["iterations"] = df["iterations"].astype("Int64")
    return df


def write_table(out: Path, df) -> Path:
    """``sweep.csv``, atomically."""
    return atomic_write_text(out / "sweep.csv", df.to_csv(index=False, float_format="%.10g"))


def median_iterations(df) -> dict:
    """Median IPOPT iterations of the converged points started cold and of those warm-started
    from a neighbour's primal-dual point (None where there are none)."""
    conv = df[df["converged"] & (df["status"] != "pending")]
    out = {}
    for name, kind in (("cold", "cold"), ("warm", "primal-dual")):
        it = conv.loc[conv["warm_start"] == kind, "iterations"].dropna().astype(float)
        out[name] = float(np.median(it)) if len(it) else None
    return out


def write_summary(out: Path, plan, df, state: str, extra: dict | None = None) -> Path:
    """``summary.json`` (``mphub.sweep/1``): counts, the run's ``state`` (``running``,
    ``finished``, ``interrupted``, ``scheduler lost``), median iterations of cold and warm solves."""
    done = df[df["status"] != "pending"]
    conv = done[done["converged"]]
    med = median_iterations(df)
    doc = {"schema": SWEEP_SCHEMA, "state": state, "points": len(df), "finished": int(len(done)),
           "converged": int(len(conv)), "not_converged": int(len(done) - len(conv)),
           "pending": int(len(df) - len(done)), "varied": list(plan.names), "tracks": list(plan.tracks),
           "median_iterations_cold": med["cold"], "median_iterations_warm": med["warm"],
           "compiled_points": int(done["compiled"].sum()),
           "best": _extremes(conv, "idxmin"), "worst": _extremes(conv, "idxmax"), **(extra or {})}
    return atomic_write_text(out / "summary.json", json.dumps(doc, indent=2))


def _extremes(conv, how: str) -> dict:
    """The fastest (``idxmin``) or slowest (``idxmax``) converged point of each track."""
    out = {}
    for track, rows in conv.groupby("track", sort=False):
        row = rows.loc[getattr(rows["lap_time_s"], how)()]
        out[track] = {"folder": row["folder"], "lap_time_s": float(row["lap_time_s"])}
    return out


def write_manifest(out: Path, plan) -> Path:
    """``sweep.json``: the spec and every point (its values, folder, key, warm-start parent)."""
    return atomic_write_text(out / "sweep.json", json.dumps(plan.manifest(), indent=2))
