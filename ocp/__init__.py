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
    ggv = ocp.ggv_envelope(seed_car(), [20.0, 40.0])  # the g-g-V envelope (docs/ggv.md)

The package is in four layers, each importing only those before it:

* :mod:`ocp.formats`: the data formats (tracks, the shipped circuits, racing lines); no solver;
* :mod:`ocp.solver`: the lap-time problem, its transcription and IPOPT solve, its checks, the
  car's steady-state g-g-V envelope on the same model;
* :mod:`ocp.output`: a solved lap's files, plots and telemetry;
* :mod:`ocp.studies`: what is built on many laps or on one lap's solution (sensitivities,
  comparisons, setup sweeps).

The public names below are loaded on first use, so ``import ocp`` loads none of them (nor
CasADi, SciPy or Dask) and the formats can be imported without the solver.
"""
from __future__ import annotations

import importlib

_NAMES = {
    "LapResult": "solver.lap", "solve_lap": "solver.lap", "check_lap_inputs": "solver.lap", "check_solver_settings": "solver.lap",
    "STEP_RANGE_M": "solver.lap", "wheel_channels": "solver.lap", "MAX_INTERVALS": "solver.lap",
    "LapProblem": "solver.problem", "lap_model": "solver.problem", "time_per_distance": "solver.problem",
    "SCHEMA": "formats.racing_line", "RacingLine": "formats.racing_line", "RacingLineError": "formats.racing_line",
    "load_racing_line": "formats.racing_line",
    "DEFAULT_SMOOTHING": "formats.track", "Track": "formats.track", "TrackError": "formats.track",
    "read_track_csv": "formats.track", "track_from_points": "formats.track",
    "load_track": "formats.circuits", "find_circuit": "formats.circuits",
    "default_track": "formats.default_circuit",
    "RadauCollocation": "solver.transcription",
    "write_outputs": "output.lap_files",
    "write_telemetry": "output.telemetry", "time_channels": "output.telemetry",
    "interval_defects": "solver.checks", "resimulate": "solver.checks",
    "sweep": "studies.sweep", "SweepSpec": "studies.sweep.spec", "SweepSpecError": "studies.sweep.spec",
    "sensitivities": "studies.sensitivities", "Sensitivities": "studies.sensitivities",
    "compare_lines": "studies.compare",
    "ggv_envelope": "solver.ggv", "GGV": "solver.ggv", "GGVError": "solver.ggv", "write_ggv": "output.ggv_files",
    "optimize_setup": "studies.optimize", "SetupOptimum": "studies.optimize",
}

__all__ = sorted(_NAMES)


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
