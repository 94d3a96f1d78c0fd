"""The racing line: per-node arrays of the optimal lap, and its CSV and JSON forms.

``racing_line.json`` is what the browser demo reads (schema ``mphub.racing_line/1``); arrays hold
one value per node of the closed lap, without repeating the first node at the end.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

__all__ = ["RacingLine", "SCHEMA", "JSON_LINE_FIELDS", "line_curvature"]

SCHEMA = "mphub.racing_line/1"
JSON_LINE_FIELDS = ("s_m", "t_s", "x_m", "y_m", "psi_rad", "kappa_radpm", "vx_mps", "vy_mps", "r_radps",
                    "ax_mps2", "ay_mps2", "n_m", "delta_rad", "F_drive_N", "F_brake_N")
"""The per-node arrays of ``racing_line.json``'s ``line`` object."""


@dataclass(frozen=True, eq=False)
class RacingLine:
    """One optimal lap, node by node (SI units; the lap is closed, the first node not repeated).

    ``s_m`` arc length along the track's centre line, ``t_s`` time since the first node, ``x_m``,
    ``y_m`` position, ``psi_rad`` the car's heading, ``kappa_radpm`` the line's curvature, ``vx_mps``,
    ``vy_mps`` body-frame velocity, ``r_radps`` yaw rate, ``ax_mps2``, ``ay_mps2`` body-frame
    accelerations, ``n_m`` lateral offset from the centre line (left positive), ``xi_rad`` heading
    relative to the centre line, ``delta_rad``, ``F_drive_N``, ``F_brake_N`` the controls held from
    this node to the next. ``lap_time_s`` is the time of the whole closed lap.
    """

    s_m: np.ndarray
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    kappa_radpm: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    r_radps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    n_m: np.ndarray
    xi_rad: np.ndarray
    delta_rad: np.ndarray
    F_drive_N: np.ndarray
    F_brake_N: np.ndarray
    lap_time_s: float

    @property
    def speed_mps(self) -> np.ndarray:
        """Speed ``sqrt(vx^2 + vy^2)`` in m/s."""
        return np.hypot(self.vx_mps, self.vy_mps)

    def arrays(self) -> dict[str, np.ndarray]:
        """All per-node arrays by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "lap_time_s"}

    def to_csv(self, path) -> Path:
        """Write every per-node array as a column (header line starts with ``#``)."""
        path = Path(path)
        cols = self.arrays()
        with open(path, "w", newline="") as fh:
            fh.write("# " + ",".join(cols) + "\n")
            w = csv.writer(fh)
            for row in zip(*cols.values()):
                w.writerow([f"{v:.9g}" for v in row])
        return path

    def json_line(self) -> dict[str, list]:
        """The ``line`` object of ``racing_line.json``."""
        return {k: np.asarray(getattr(self, k), dtype=float).tolist() for k in JSON_LINE_FIELDS}

    @classmethod
    def from_json(cls, path) -> "RacingLine":
        """Read the line of a ``racing_line.json`` (``xi_rad`` is rebuilt as 0 where missing)."""
        data = json.loads(Path(path).read_text())
        if data.get("schema") != SCHEMA:
            raise ValueError(f"{path}: not a {SCHEMA} file (schema {data.get('schema')!r})")
        line = {k: np.asarray(v, dtype=float) for k, v in data["line"].items()}
        line.setdefault("xi_rad", np.zeros_like(line["s_m"]))
        return cls(**{k: line[k] for k in (f.name for f in fields(cls)) if k != "lap_time_s"},
                   lap_time_s=float(data["lap_time_s"]))


def line_curvature(x, y) -> np.ndarray:
    """Curvature (1/m) of a closed polyline from periodic central differences of its heading."""
    dx = np.roll(x, -1) - x
    dy = np.roll(y, -1) - y
    seg = np.hypot(dx, dy)
    head = np.unwrap(np.arctan2(dy, dx))
    turn = np.mod(head - np.roll(head, 1) + np.pi, 2 * np.pi) - np.pi
    return turn / (0.5 * (seg + np.roll(seg, 1)))
