"""The project's own circuit: 2.1 km, a 500 m main straight that carries the viaduct (three 40 m
spans), corners of radius 30 m to 120 m, left and right, an S bend and a chicane.

Designed here (not surveyed): the control points below are interpolated by a periodic cubic
spline (``smoothing = 0``), the track is 12 m wide (6 m each side of the centre line).
"""
from __future__ import annotations

import numpy as np

from .track import Track, track_from_points

__all__ = ["CONTROL_POINTS_M", "HALF_WIDTH_M", "default_track"]

CONTROL_POINTS_M = np.array([
    [0, 0], [150, 0], [300, 0], [450, 0],                      # main straight (viaduct)
    [530, 12], [565, 55], [560, 105],                          # turn 1, left
    [520, 135], [470, 140],
    [420, 150], [395, 185], [410, 225],                        # turns 2-3, right then left
    [450, 255], [470, 300], [450, 345], [400, 360],            # turn 4, long left
    [330, 350], [270, 320], [220, 300],                        # back section, right kink
    [160, 310], [120, 345], [80, 360], [40, 345], [25, 310],   # turn 6, left
    [45, 270], [60, 230], [30, 190],                           # S bend
    [-30, 170], [-90, 160], [-140, 130], [-160, 80], [-140, 30], [-80, 3],  # last corner, left
], dtype=float)
"""Centre-line control points in m, counter-clockwise, starting on the main straight."""

HALF_WIDTH_M = 6.0
"""Distance from the centre line to each edge in m."""


def default_track(smoothing: float = 0.0) -> Track:
    """The embedded default circuit as a :class:`Track` (named ``"default"``)."""
    return track_from_points(CONTROL_POINTS_M[:, 0], CONTROL_POINTS_M[:, 1], HALF_WIDTH_M, HALF_WIDTH_M,
                             name="default", smoothing=smoothing)
