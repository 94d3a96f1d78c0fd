"""Files of a solved lap: racing_line.csv, racing_line.json (the demo's input), summary.json, plots,
and with a sample rate the time-based telemetry (telemetry.csv, telemetry.mf4).

:func:`write_outputs` writes them as one set (``mphub_sym.atomic``): into a staging folder,
published when complete, with a manifest of the files. A converged result replaces the previous
result's files (its ``unconverged/`` sub-result's too); a result that did not converge (IPOPT's
status is not a success, or the solve was stopped) goes to ``<target>/unconverged/`` and leaves a
converged result in the target untouched, so a failed or interrupted re-run never destroys a
good lap. Every other file in the folder (the user's) is kept; one with the name of a file of
:data:`LAP_FILES` is refused before any work.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from mphub_sym.atomic import SUMMARY, StagingFolder, atomic_write_text, check_result_folder
from mphub_sym.json_data import json_safe

from ..formats.racing_line import racing_line_json

__all__ = ["write_outputs", "write_lap_files", "lap_summary", "result_target", "check_lap_folder",
           "LAP_SUMMARY_SCHEMA", "LAP_KINDS", "LAP_FILES", "UNCONVERGED"]

LAP_SUMMARY_SCHEMA = "mphub.lap_summary/1"
UNCONVERGED = "unconverged"
"""Sub-folder of an output folder that receives a result that did not converge."""
LAP_KINDS = (LAP_SUMMARY_SCHEMA, "legacy")
"""The results a lap may replace: a lap's, and one written before summaries named their schema."""
LAP_FILES = ("racing_line.csv", "racing_line.json", SUMMARY, "racing_line.png", "profiles.png", "gg.png",
             "sensitivities.json", "sensitivities.csv", "sensitivities.png", "sensitivities_distance.png",
             "sensitivity_map.png", "telemetry.csv", "telemetry.mf4", UNCONVERGED + "/")
"""Every name a lap may write in its folder (with ``--sensitivities``, ``--rate``, plots and the
sub-folder of an unconverged result): a user's file of one of these names is refused, the others are kept."""


def check_lap_folder(out_dir, what: str = "output folder") -> Path:
    """The lap's output folder checked before any work (``mphub_sym.atomic.check_result_folder``
    with the lap's kinds and names); raises ``ResultFolderError``."""
    return check_result_folder(out_dir, what, kinds=LAP_KINDS, names=LAP_FILES)


def lap_summary(result, extra: dict | None = None) -> dict:
    """The ``summary.json`` document: the result's figures, whether it converged, the schema."""
    return json_safe({"schema": LAP_SUMMARY_SCHEMA, "converged": bool(result.success), **result.summary(),
                    **(extra or {})})


def write_lap_files(result, folder, plots: bool = True, extra_summary: dict | None = None,
                    telemetry_hz: float | None = None) -> dict[str, Path]:
    """Write the lap's files into the existing ``folder`` (no atomicity of its own: use it on a
    staging folder, as :func:`write_outputs` does); with ``telemetry_hz`` also ``telemetry.csv``
    and ``telemetry.mf4`` at that rate (:mod:`ocp.output.telemetry`). Returns the paths by name."""
    out = Path(folder)
    paths = {"racing_line.csv": result.racing_line.to_csv(out / "racing_line.csv")}
    paths["racing_line.json"] = atomic_write_text(out / "racing_line.json", json.dumps(json_safe(racing_line_json(result))))
    paths["summary.json"] = atomic_write_text(out / "summary.json", json.dumps(lap_summary(result, extra_summary), indent=2))
    if telemetry_hz is not None:
        from .telemetry import write_telemetry
        paths.update(write_telemetry(result.racing_line, telemetry_hz, result.track.length, out,
                                     comment=f"mphub lap: {result.track.name}, {result.car_name}, "
                                             f"lap {result.lap_time_s:.3f} s ({result.status})"))
    if plots:
        from .plots import plot_all
        paths.update(plot_all(result, out))
    return paths


def result_target(out_dir, converged: bool) -> Path:
    """Where a result goes: ``out_dir`` itself when it converged, else ``out_dir/unconverged``."""
    out = Path(out_dir)
    return out if converged else out / UNCONVERGED


def _check_output_arguments(result, out_dir, plots, extra_summary) -> None:
    """What :func:`write_outputs` is given, checked before any work (``TypeError`` naming it):
    a ``LapResult``, a folder's path, ``plots`` True or False (the text "no" drew them),
    ``extra_summary`` None or a dict."""
    from ..solver.lap import LapResult
    if not isinstance(result, LapResult):
        raise TypeError(f"result must be a LapResult (ocp.solve_lap), got {type(result).__name__}")
    if not isinstance(out_dir, (str, os.PathLike)):
        raise TypeError(f"out_dir must be a folder's path, got {type(out_dir).__name__} {out_dir!r}")
    if not isinstance(plots, (bool, np.bool_)):
        raise TypeError(f"plots must be True or False, got {plots!r}")
    if extra_summary is not None and not isinstance(extra_summary, dict):
        raise TypeError(f"extra_summary must be None or a dict, got {type(extra_summary).__name__}")


def write_outputs(result, out_dir, plots: bool = True, extra_summary: dict | None = None,
                  extra_files=None, telemetry_hz: float | None = None) -> dict[str, Path]:
    """Write ``racing_line.csv``, ``racing_line.json``, ``summary.json`` (with ``extra_summary``
    merged in), (``plots``) the PNG plots and (``telemetry_hz``) the telemetry as one set.

    A converged result replaces the previous result in ``out_dir``; one that did not converge is
    written to ``out_dir/unconverged/`` (see the module docstring). ``out_dir`` is checked first
    (:func:`check_lap_folder`: a file, an unwritable place, a result of another kind or a user's
    file named like one of ours raise ``ResultFolderError``). ``extra_files(folder) -> {name: path}``, when given, writes
    further files into the same set (e.g. ``ocp.sensitivities``). Returns the written paths by name.
    """
    _check_output_arguments(result, out_dir, plots, extra_summary)
    out = check_lap_folder(out_dir)
    target = result_target(out, bool(result.success))
    with StagingFolder(target, kind=LAP_SUMMARY_SCHEMA, names=LAP_FILES) as staging:
        written = write_lap_files(result, staging.path, plots=plots, extra_summary=extra_summary,
                                  telemetry_hz=telemetry_hz)
        if extra_files is not None:
            written.update(extra_files(staging.path))
        staging.commit()
    return {name: target / p.name for name, p in written.items()}
