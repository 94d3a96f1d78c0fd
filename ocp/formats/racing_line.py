"""The racing line: per-node arrays of the optimal lap, and its CSV and JSON forms.

``racing_line.json`` is what the browser demo reads (schema ``mphub.racing_line/2``; files of
``mphub.racing_line/1``, which have no per-wheel channels, are still read); arrays hold one value
per node of the closed lap, without repeating the first node at the end. This module is the one
definition of that format: :func:`load_racing_line` validates a document (the optimiser's warm
start and the demo both read through it), :func:`racing_line_json` writes it.
``racing_line.csv`` holds the same channels, one column each, under a plain header line (the
units are the names' suffixes, :func:`column_unit`). It is a data module: it imports no solver.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from mphub_sym.atomic import atomic_write_text, read_input_file
from mphub_sym.params import seed_bridge
from mphub_sym.registry import N_SPANS

__all__ = ["racing_line_json", "track_json", "viaduct_of", "RacingLine", "SCHEMA", "READ_SCHEMAS", "CONVERGED_STATUSES", "JSON_LINE_FIELDS", "OPTIONAL_LINE_FIELDS",
           "PEDAL_FIELDS", "TRACK_FIELDS", "WHEELS", "WHEEL_FIELDS", "HELD_FIELDS", "wheel_columns", "column_unit",
           "RacingLineError",
           "load_racing_line", "line_curvature"]

SCHEMA = "mphub.racing_line/2"
"""The schema written: ``/1`` plus the per-wheel channels (:func:`wheel_columns`) in ``line``."""
READ_SCHEMAS = ("mphub.racing_line/1", SCHEMA)
"""The schemas read (``/1``: no per-wheel channels)."""
CONVERGED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""IPOPT's statuses of a converged solve (a line's ``status``; any other is a best iterate)."""
JSON_LINE_FIELDS = ("s_m", "t_s", "x_m", "y_m", "psi_rad", "kappa_radpm", "vx_mps", "vy_mps", "r_radps",
                    "ax_mps2", "ay_mps2", "n_m", "delta_rad", "F_drive_N", "F_brake_N")
"""The per-node arrays of ``racing_line.json``'s ``line`` object in every schema."""
PEDAL_FIELDS = ("throttle", "brake")
"""The pedal shares (0 to 1) of the car's one actuator layer that ask for a node's drive and brake
forces, one pedal at a time (:func:`ocp.solver.lap.pedal_channels`); read when present."""
OPTIONAL_LINE_FIELDS = ("xi_rad",) + PEDAL_FIELDS
"""Arrays written since the schema's first files and read when present (``xi_rad``: the heading
relative to the centre line, which a warm start needs; the pedals)."""
WHEELS = ("FL", "FR", "RL", "RR")
"""The wheels, in the order of the per-wheel arrays' rows."""
WHEEL_FIELDS = ("Fz_N", "Fx_N", "Fy_N", "alpha_rad", "util")
"""The per-wheel arrays of a :class:`RacingLine` (4 x N each, rows :data:`WHEELS`); column
``Fz_FL_N`` is row FL of ``Fz_N``, ``util_FL`` of ``util`` (see :func:`wheel_columns`)."""
HELD_FIELDS = ("delta_rad", "F_drive_N", "F_brake_N") + PEDAL_FIELDS
"""Channels held from a node to the next (the controls of the interval that starts there), not
interpolated between nodes."""
MAX_LINE_BYTES = 512 * 2 ** 20
"""Largest ``racing_line.json`` read (512 MiB; a 20 km lap at 0.5 m with every channel is about 40 MiB)."""
TRACK_FIELDS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
"""The arrays of its ``track`` object (the track's centre line and widths, CSV column names)."""
_UNITS = {"m": "m", "s": "s", "rad": "rad", "radpm": "rad/m", "mps": "m/s", "radps": "rad/s", "mps2": "m/s^2",
          "N": "N"}


def _wheel_column(field_name: str, wheel: str) -> str:
    quantity, _, unit = field_name.partition("_")
    return f"{quantity}_{wheel}" + (f"_{unit}" if unit else "")


def wheel_columns(field_name: str | None = None) -> list[str]:
    """Column names of the per-wheel channels (``Fz_FL_N`` ... ``util_RR``), quantity by quantity
    and wheel by wheel; of one :data:`WHEEL_FIELDS` entry when ``field_name`` is given."""
    names = WHEEL_FIELDS if field_name is None else (field_name,)
    return [_wheel_column(f, w) for f in names for w in WHEELS]


def column_unit(name: str) -> str:
    """The SI unit of a channel from its name's suffix (``vx_mps`` -> ``m/s``, ``Fz_FL_N`` -> ``N``);
    ``-`` for a dimensionless one (``util_FL``)."""
    return _UNITS.get(name.rpartition("_")[2], "-")


class RacingLineError(ValueError):
    """A ``racing_line.json`` that does not follow the schema; the message names the file and the
    problem."""


def _arrays(obj, keys, where: str, what: str, n_min: int = 4, allow_missing=()) -> int:
    if not isinstance(obj, dict):
        raise RacingLineError(f"{where}: {what} must be an object, got {type(obj).__name__}")
    n = None
    for k in keys:
        if k not in obj:
            if k in allow_missing:
                continue
            raise RacingLineError(f"{where}: {what} has no field {k!r}")
        v = obj[k]
        if not isinstance(v, list) or any(isinstance(e, bool) or not isinstance(e, (int, float)) for e in v):
            raise RacingLineError(f"{where}: {what} field {k!r} must be a list of numbers")
        if n is None:
            n = len(v)
        elif len(v) != n:
            raise RacingLineError(f"{where}: {what} field {k!r} has {len(v)} values, expected {n}")
        bad = [i for i, e in enumerate(v) if not np.isfinite(e)]
        if bad:
            raise RacingLineError(f"{where}: {what} field {k!r} has a non-finite value at index {bad[0]}")
    if n is None or n < n_min:
        raise RacingLineError(f"{where}: {what} needs at least {n_min} points, got {n or 0}")
    return n


def _check_on_track(doc: dict, where: str) -> None:
    """The line of a racing-line document drives forward (``vx_mps > 0``, its time increasing)
    and stays on its track (``n_m`` within the widest the track is to either side)."""
    line, track = doc["line"], doc["track"]
    vx = np.asarray(line["vx_mps"], dtype=float)
    if np.any(vx <= 0):
        k = int(np.argmin(vx))
        raise RacingLineError(f"{where}: line vx_mps is {vx[k]:g} m/s at node {k}: a lap drives forward (vx > 0)")
    if np.any(np.diff(np.asarray(line["t_s"], dtype=float)) <= 0):
        raise RacingLineError(f"{where}: line t_s must increase along the lap")
    n = np.asarray(line["n_m"], dtype=float)
    left, right = max(track["w_tr_left_m"]), max(track["w_tr_right_m"])
    off = np.flatnonzero((n > left + 1e-6) | (n < -right - 1e-6))
    if off.size:
        k = int(off[0])
        raise RacingLineError(f"{where}: line n_m = {n[k]:g} m at node {k} is off its track (at most {left:g} m "
                              f"to the left and {right:g} m to the right of the centre line)")


def load_racing_line(path_or_doc, *, need_line: bool = True) -> dict:
    """Read and validate a racing-line document of one of :data:`READ_SCHEMAS` (a path or an
    already parsed dict).

    Checks the schema name, the keys, that every array of ``line`` (:data:`JSON_LINE_FIELDS`, and
    in ``/2`` the per-wheel columns :func:`wheel_columns`) and of ``track`` (:data:`TRACK_FIELDS`)
    is a list of finite numbers of one length, a positive lap time, a line that drives forward on
    its track (:func:`_check_on_track`) and the ``viaduct`` object (or null: no viaduct). ``need_line = False`` admits ``line = null``
    (a track without a solved line, as the demo uses). Raises :class:`RacingLineError` naming the
    file; ``OSError`` if it cannot be read.
    """
    if isinstance(path_or_doc, dict):
        doc, where = path_or_doc, "racing line"
    else:
        where = str(path_or_doc)
        try:
            doc = json.loads(read_input_file(path_or_doc, "racing line", MAX_LINE_BYTES, RacingLineError,
                                             folder=RacingLineError).decode("utf-8-sig"))
        except UnicodeDecodeError:
            raise RacingLineError(f"{where}: not UTF-8 text (a racing_line.json is JSON)") from None
        except json.JSONDecodeError as exc:
            raise RacingLineError(f"{where}:{exc.lineno}: not JSON ({exc.msg})") from None
    if not isinstance(doc, dict):
        raise RacingLineError(f"{where}: a racing line is a JSON object, got a {type(doc).__name__}")
    if doc.get("schema") not in READ_SCHEMAS:
        raise RacingLineError(f"{where}: not a {' or '.join(READ_SCHEMAS)} file (schema {doc.get('schema')!r})")
    for key in ("lap_time_s", "track", "viaduct", "line"):
        if key not in doc:
            raise RacingLineError(f"{where}: missing {key!r}")
    _arrays(doc["track"], TRACK_FIELDS, where, "track")
    if doc["line"] is None and not need_line:
        return doc
    wheels = tuple(wheel_columns()) if doc["schema"] == SCHEMA else ()
    _arrays(doc["line"], JSON_LINE_FIELDS + wheels + OPTIONAL_LINE_FIELDS, where, "line",
            allow_missing=OPTIONAL_LINE_FIELDS)
    lap = doc["lap_time_s"]
    if isinstance(lap, bool) or not isinstance(lap, (int, float)) or not (np.isfinite(lap) and lap > 0):
        raise RacingLineError(f"{where}: lap_time_s must be a positive number, got {lap!r}")
    s = np.asarray(doc["line"]["s_m"], dtype=float)
    if np.any(np.diff(s) <= 0):
        raise RacingLineError(f"{where}: line s_m must increase along the lap")
    _check_on_track(doc, where)
    v = doc["viaduct"]
    if v is not None:
        if not isinstance(v, dict) or not all(isinstance(v.get(k), (int, float)) and not isinstance(v.get(k), bool)
                                              for k in ("s_start_m", "n_spans", "span_m")):
            raise RacingLineError(f"{where}: viaduct must be null or have numbers s_start_m, n_spans, span_m")
    return doc


@dataclass(frozen=True, eq=False)
class RacingLine:
    """One optimal lap, node by node (SI units; the lap is closed, the first node not repeated).

    ``s_m`` arc length along the track's centre line, ``t_s`` time since the first node, ``x_m``,
    ``y_m`` position, ``psi_rad`` the car's heading, ``kappa_radpm`` the line's curvature, ``vx_mps``,
    ``vy_mps`` body-frame velocity, ``r_radps`` yaw rate, ``ax_mps2``, ``ay_mps2`` body-frame
    accelerations, ``n_m`` lateral offset from the centre line (left positive), ``xi_rad`` heading
    relative to the centre line, ``delta_rad``, ``F_drive_N``, ``F_brake_N`` the controls held from
    this node to the next. ``lap_time_s`` is the time of the whole closed lap.

    ``throttle`` and ``brake`` (None for a line written before them) are the pedal shares, 0 to 1,
    that ask the car's one actuator layer for the net of those forces at the node.

    Per wheel (4 x N, rows :data:`WHEELS`; None for a line read from a ``/1`` file): ``Fz_N``,
    ``Fx_N``, ``Fy_N`` the wheel's load and its longitudinal and lateral forces, ``alpha_rad`` its
    slip angle, ``util`` the share of its friction ellipse in use, ``|F| / D`` (``D`` the ellipse's
    radius, the tyre's peak force ``mu_eff(Fz) Fz`` for ``ellipse_load_sensitivity = 1``), as the
    lap-time problem constrained them at the node (:func:`ocp.solver.lap.racing_line_of`).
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
    Fz_N: np.ndarray | None = None
    Fx_N: np.ndarray | None = None
    Fy_N: np.ndarray | None = None
    alpha_rad: np.ndarray | None = None
    util: np.ndarray | None = None
    throttle: np.ndarray | None = None
    brake: np.ndarray | None = None

    @property
    def speed_mps(self) -> np.ndarray:
        """Speed ``sqrt(vx^2 + vy^2)`` in m/s."""
        return np.hypot(self.vx_mps, self.vy_mps)

    @property
    def has_wheels(self) -> bool:
        """Whether the line carries the per-wheel channels."""
        return all(getattr(self, f) is not None for f in WHEEL_FIELDS)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-node arrays (one value a node) by name, the per-wheel ones left out."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name not in ("lap_time_s",) + WHEEL_FIELDS and getattr(self, f.name) is not None}

    def channels(self) -> dict[str, np.ndarray]:
        """Every channel by column name: :meth:`arrays`, then the per-wheel ones (``Fz_FL_N`` ...
        ``util_RR``, :func:`wheel_columns`) when the line has them."""
        out = dict(self.arrays())
        if self.has_wheels:
            for f in WHEEL_FIELDS:
                out.update(zip(wheel_columns(f), np.asarray(getattr(self, f), dtype=float)))
        return out

    def to_csv(self, path) -> Path:
        """Write every channel as a column under a plain header line (``pandas.read_csv`` reads it
        as is), as a whole (a temporary file renamed over ``path``)."""
        cols = self.channels()
        fh = io.StringIO(newline="")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for row in zip(*cols.values()):
            w.writerow([f"{v:.9g}" for v in row])
        return atomic_write_text(path, fh.getvalue())

    def json_line(self) -> dict[str, list]:
        """The ``line`` object of ``racing_line.json``."""
        return {k: np.asarray(v, dtype=float).tolist() for k, v in self.channels().items()}

    @classmethod
    def from_json(cls, path_or_doc) -> "RacingLine":
        """Read the line of a ``racing_line.json`` (path or parsed document), validated by
        :func:`load_racing_line` (``xi_rad`` is rebuilt as 0 where missing; a ``/1`` file gives a
        line without per-wheel channels)."""
        data = load_racing_line(path_or_doc)
        line = {k: np.asarray(v, dtype=float) for k, v in data["line"].items()}
        line.setdefault("xi_rad", np.zeros_like(line["s_m"]))
        base = {k: line[k] for k in JSON_LINE_FIELDS + OPTIONAL_LINE_FIELDS if k in line}
        wheels = {f: np.vstack([line[c] for c in wheel_columns(f)]) for f in WHEEL_FIELDS
                  if data["schema"] == SCHEMA}
        return cls(**base, **wheels, lap_time_s=float(data["lap_time_s"]))


def line_curvature(x, y) -> np.ndarray:
    """Curvature (1/m) of a closed polyline from periodic central differences of its heading."""
    dx = np.roll(x, -1) - x
    dy = np.roll(y, -1) - y
    seg = np.hypot(dx, dy)
    head = np.unwrap(np.arctan2(dy, dx))
    turn = np.mod(head - np.roll(head, 1) + np.pi, 2 * np.pi) - np.pi
    return turn / (0.5 * (seg + np.roll(seg, 1)))


def viaduct_of(track, spans: int = N_SPANS, span_m: float | None = None) -> dict | None:
    """Where the demo's viaduct stands on ``track``: the straightest stretch
    (``Track.viaduct_start_s``) for ``spans`` spans (the registry's ``N_SPANS``) of ``span_m``
    each (default the seed span's ``BridgeParams.L``), or None when the lap is too short to carry
    it (at least twice the viaduct's length)."""
    span_m = float(seed_bridge().L if span_m is None else span_m)
    length = spans * span_m
    if track.length < 2 * length:
        return None
    return {"s_start_m": track.viaduct_start_s(length), "n_spans": spans, "span_m": span_m}


def track_json(name: str, x, y, w_right, w_left) -> dict:
    """A racing-line document's ``track`` object (:data:`TRACK_FIELDS`) of a centre line and its widths (m)."""
    return {"name": name, "x_m": np.asarray(x).tolist(), "y_m": np.asarray(y).tolist(),
            "w_tr_right_m": np.asarray(w_right).tolist(), "w_tr_left_m": np.asarray(w_left).tolist()}


def racing_line_json(result) -> dict:
    """The ``mphub.racing_line/2`` document of a :class:`~ocp.solver.lap.LapResult` (``/1`` for a line
    without per-wheel channels, e.g. one read from a ``/1`` file); its non-finite numbers become null
    in the file (:func:`mphub_sym.json_data.json_safe`)."""
    tr = result.track
    d = tr.at(result.racing_line.s_m)
    return {
        "schema": SCHEMA if result.racing_line.has_wheels else READ_SCHEMAS[0],
        "lap_time_s": float(result.lap_time_s),
        "status": result.status,
        "car": result.car_name,
        "car_params": {k: (v if np.isfinite(v) else None) for k, v in result.car.as_dict().items()},
        "track": track_json(tr.name, d["x"], d["y"], d["w_right"], d["w_left"]),
        "viaduct": viaduct_of(tr),
        "line": result.racing_line.json_line(),
    }
