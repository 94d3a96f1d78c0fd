"""Minimum-lap-time optimal control on the registry's double-track car.

Public API::

    import ocp
    from mphub_sym import seed_car
    track = ocp.load_track("Spa")                    # a shipped circuit, "default" or a CSV path
    result = ocp.solve_lap(track, seed_car(), step_m=3.0)
    print(result.status, result.lap_time_s)
    ocp.write_outputs(result, "out/")                # racing_line.csv/.json, summary.json, plots
    table = ocp.sweep("study.toml")                  # a setup sweep on Dask (docs/sweep.md)
    sens = ocp.sensitivities(result)                 # dT/dp of every car parameter, per interval
    best = ocp.optimize_setup(track, seed_car(), {"wing": (0, 1)})   # the setup that wins (docs/optimize.md)

The names are loaded on first use, so that the data modules (``ocp.track``, ``ocp.racing_line``,
``ocp.circuits``) can be imported without the solver.
"""
from __future__ import annotations

import importlib

from .default_track import default_track   # the function (same name as its module)
from .sweep import sweep                   # the function (same name as its light module)

_NAMES = {
    "LapResult": "lap", "solve_lap": "lap", "check_lap_inputs": "lap", "STEP_RANGE_M": "lap", "wheel_channels": "lap",
    "MAX_INTERVALS": "lap",
    "LapProblem": "problem", "lap_model": "problem", "time_per_distance": "problem",
    "SCHEMA": "racing_line", "RacingLine": "racing_line", "RacingLineError": "racing_line",
    "load_racing_line": "racing_line",
    "DEFAULT_SMOOTHING": "track", "Track": "track", "TrackError": "track", "load_track": "track",
    "read_track_csv": "track", "track_from_points": "track",
    "find_circuit": "circuits",
    "RadauCollocation": "transcription",
    "write_outputs": "output",
    "write_telemetry": "telemetry", "time_channels": "telemetry",
    "interval_defects": "checks", "resimulate": "checks",
    "SweepSpec": "sweep_spec", "SweepSpecError": "sweep_spec",
    "sensitivities": "sensitivities", "Sensitivities": "sensitivities",
    "compare_lines": "compare",
    "optimize_setup": "studies.optimize", "SetupOptimum": "studies.optimize",
}

__all__ = sorted([*_NAMES, "default_track", "sweep"])


def __getattr__(name: str):
    try:
        module = _NAMES[name]
    except KeyError:
        raise AttributeError(f"module 'ocp' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_NAMES))
