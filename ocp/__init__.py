"""Minimum-lap-time optimal control on the registry's double-track car.

Public API::

    import ocp
    from mphub_sym import seed_car
    track = ocp.default_track()                      # or ocp.load_track("path.csv", smoothing=10)
    result = ocp.solve_lap(track, seed_car(), step_m=3.0)
    print(result.status, result.lap_time_s)
    ocp.write_outputs(result, "out/")                # racing_line.csv/.json, summary.json, plots
"""
from .default_track import default_track
from .lap import LapResult, solve_lap
from .problem import LapProblem, lap_model, time_per_distance
from .racing_line import SCHEMA, RacingLine
from .track import DEFAULT_SMOOTHING, Track, TrackError, load_track, read_track_csv, track_from_points
from .transcription import RadauCollocation
from .output import write_outputs
from .checks import interval_defects, resimulate

__all__ = ["DEFAULT_SMOOTHING", "LapProblem", "LapResult", "RacingLine", "RadauCollocation", "SCHEMA",
           "Track", "TrackError", "default_track", "interval_defects", "resimulate", "lap_model", "load_track", "read_track_csv",
           "solve_lap", "time_per_distance", "track_from_points", "write_outputs"]
