"""Racing lines of one track side by side: where one car gains or loses time on another.

:func:`compare_lines` takes two or more ``racing_line.json`` documents (``mphub.racing_line/2`` or ``/1``,
read through :func:`ocp.racing_line.load_racing_line`) of the same track, puts them on the first
line's arc-length grid and returns the time delta of each to the first over distance, the speed and
lateral-offset profiles, and a table of where the time goes: the first line split into corners
(its curvature above :data:`CORNER_CURVATURE`), braking zones (decelerating, on a straight or
into a corner) and straights, with each line's time in every segment. It is a data module: no solver, no CasADi.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .circuits import corner_spans  # noqa: F401  (the corners mphub tracks counts; re-exported here)
from .racing_line import RacingLine, load_racing_line
from .track import periodic_interp

__all__ = ["LineRecord", "Comparison", "compare_lines", "load_line_record", "corner_spans", "segments",
           "SCHEMA", "CORNER_CURVATURE", "BRAKING_DECELERATION", "SAME_TRACK_TOLERANCE_M", "TrackMismatch"]

SCHEMA = "mphub.compare/1"
CORNER_CURVATURE = 1 / 250
"""A point of a line is in a corner where its curvature exceeds this (1/m: radius below 250 m)."""
BRAKING_DECELERATION = 1.0
"""A point is in a braking zone where the car decelerates by more than this (m/s^2)."""
MIN_SEGMENT_M = 15.0
"""Segments shorter than this (m) are merged into their neighbour (no flicker at a boundary)."""
SAME_TRACK_TOLERANCE_M = 1.0
"""Largest distance (m) between the centre lines of two files for them to be the same track."""


class TrackMismatch(ValueError):
    """Two racing lines that do not belong to the same track."""


@dataclass(frozen=True)
class LineRecord:
    """One racing line with where it came from: ``label``, ``path``, ``car``, ``track_name``,
    the track's centre line ``track_xy`` (2 x M) and widths ``track_w`` (right, left; 2 x M) at
    the line's nodes, and its ``line``."""

    label: str
    path: str
    car: str
    track_name: str
    track_xy: np.ndarray
    track_w: np.ndarray
    line: RacingLine


def load_line_record(path, label: str | None = None) -> LineRecord:
    """Read a ``racing_line.json`` (validated) into a :class:`LineRecord`."""
    doc = load_racing_line(path)
    line = RacingLine.from_json(doc)
    tr = doc["track"]
    car = str(doc.get("car") or "?")
    return LineRecord(label=label or car, path=str(path), car=car, track_name=str(tr.get("name", "?")),
                      track_xy=np.vstack([tr["x_m"], tr["y_m"]]).astype(float),
                      track_w=np.vstack([tr["w_tr_right_m"], tr["w_tr_left_m"]]).astype(float), line=line)


def _polyline_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` (2 x K) to the closed polyline ``poly`` (2 x M)."""
    a = poly
    b = np.roll(poly, -1, axis=1)
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(axis=0), 1e-12)
    out = np.empty(points.shape[1])
    for i in range(points.shape[1]):
        p = points[:, i:i + 1]
        t = np.clip(((p - a) * ab).sum(axis=0) / L2, 0, 1)
        out[i] = np.sqrt((((a + t * ab) - p) ** 2).sum(axis=0)).min()
    return out


def check_same_track(records) -> None:
    """Raise :class:`TrackMismatch` unless every record's centre line is the first one's (its
    points within :data:`SAME_TRACK_TOLERANCE_M` of the first's polyline, and the same length to
    1 %), naming the files and what differs."""
    ref = records[0]
    ref_len = np.hypot(*np.diff(np.hstack([ref.track_xy, ref.track_xy[:, :1]]), axis=1)).sum()
    for rec in records[1:]:
        length = np.hypot(*np.diff(np.hstack([rec.track_xy, rec.track_xy[:, :1]]), axis=1)).sum()
        if abs(length - ref_len) > 0.01 * ref_len:
            raise TrackMismatch(f"{rec.path} is a {length:.0f} m lap of track {rec.track_name!r}, {ref.path} a "
                                f"{ref_len:.0f} m lap of {ref.track_name!r}: compare lines of one track")
        pts = rec.track_xy[:, ::max(1, rec.track_xy.shape[1] // 200)]
        gap = float(_polyline_distance(pts, ref.track_xy).max())
        if gap > SAME_TRACK_TOLERANCE_M:
            raise TrackMismatch(f"{rec.path} (track {rec.track_name!r}) and {ref.path} (track {ref.track_name!r}) "
                                f"have different centre lines ({gap:.1f} m apart): compare lines of one track")


def _runs(kind: np.ndarray, s: np.ndarray, length: float, min_length: float) -> list[tuple[int, np.ndarray]]:
    """Runs of equal ``kind`` around the closed lap as ``(kind, node indices)``, in order from the
    first boundary; a run shorter than ``min_length`` (m) joins the run before it, shortest first."""
    kind = np.asarray(kind).copy()
    n = kind.size
    while True:
        starts = np.flatnonzero(kind != np.roll(kind, 1))
        if starts.size < 2:
            return [(int(kind[0]), np.arange(n))]
        ends = np.roll(starts, -1)
        spans = (np.append(s, length)[ends] - s[starts]) % length
        i = int(np.argmin(spans))
        if spans[i] >= min_length:
            return [(int(kind[a]), np.arange(a, a + ((e - a) % n)) % n) for a, e in zip(starts, ends)]
        a, e = starts[i], ends[i]
        kind[np.arange(a, a + ((e - a) % n)) % n] = kind[(a - 1) % n]


SEGMENT_KINDS = ("straight", "braking", "corner")


def segments(line: RacingLine, length: float) -> list[dict]:
    """The lap split into ``braking`` zones (decelerating by more than
    :data:`BRAKING_DECELERATION`, straight or in a corner's entry), ``corner`` (the line's
    curvature above :data:`CORNER_CURVATURE`, not braking: apex and exit) and ``straight``
    segments, in order from the first boundary: ``{"kind", "s_start_m", "s_end_m", "nodes"}``."""
    s = line.s_m
    v = line.speed_mps
    dv_ds = np.gradient(np.append(v, v[0]), np.append(s, length))[:-1]
    corner = np.abs(line.kappa_radpm) > CORNER_CURVATURE
    kind = np.where(v * dv_ds < -BRAKING_DECELERATION, 1, np.where(corner, 2, 0))
    out = []
    for k, idx in _runs(kind, s, length, MIN_SEGMENT_M):
        nxt = (idx[-1] + 1) % s.size
        out.append({"kind": SEGMENT_KINDS[k], "s_start_m": float(s[idx[0]]),
                    "s_end_m": float(s[nxt]) if nxt else float(length), "nodes": idx})
    return out


@dataclass
class Comparison:
    """Lines on the first one's grid: ``s_m``, per label ``t_s`` (time at each s), ``delta_s``
    (``t - t_first``), ``speed_mps``, ``n_m``; ``segments`` the first line's split with every
    line's time in each; ``totals`` per segment kind."""

    track: str
    length_m: float
    records: list
    s_m: np.ndarray
    t_s: dict
    delta_s: dict
    speed_mps: dict
    n_m: dict
    segments: list
    totals: dict

    @property
    def labels(self) -> list[str]:
        return [r.label for r in self.records]

    def as_json(self) -> dict:
        ref = self.records[0].label
        return {"schema": SCHEMA, "track": self.track, "length_m": self.length_m, "reference": ref,
                "lines": [{"label": r.label, "file": r.path, "car": r.car, "lap_time_s": r.line.lap_time_s,
                           "delta_to_reference_s": r.line.lap_time_s - self.records[0].line.lap_time_s}
                          for r in self.records],
                "s_m": self.s_m.tolist(),
                "delta_t_s": {k: v.tolist() for k, v in self.delta_s.items()},
                "speed_mps": {k: v.tolist() for k, v in self.speed_mps.items()},
                "n_m": {k: v.tolist() for k, v in self.n_m.items()},
                "segments": [{k: v for k, v in seg.items() if k != "nodes"} for seg in self.segments],
                "totals": self.totals}

    def table_lines(self) -> list[str]:
        """The where-the-time-goes table as text lines (one per segment, then totals)."""
        labels = self.labels
        head = f"{'segment':10s} {'from m':>8s} {'to m':>8s} " + " ".join(f"{lb[:12]:>12s}" for lb in labels)
        head += "  " + " ".join(f"{('d ' + lb)[:12]:>12s}" for lb in labels[1:])
        rows = [head]
        for seg in self.segments:
            t = seg["time_s"]
            rows.append(f"{seg['kind']:10s} {seg['s_start_m']:8.0f} {seg['s_end_m']:8.0f} "
                        + " ".join(f"{t[lb]:12.3f}" for lb in labels) + "  "
                        + " ".join(f"{t[lb] - t[labels[0]]:+12.3f}" for lb in labels[1:]))
        for kind, tot in self.totals.items():
            rows.append(f"{'all ' + kind:28s} " + " ".join(f"{tot[lb]:12.3f}" for lb in labels) + "  "
                        + " ".join(f"{tot[lb] - tot[labels[0]]:+12.3f}" for lb in labels[1:]))
        return rows


def _lap_length(line: RacingLine) -> float:
    """Length (m) of the closed lap of a line on equal intervals: the last node plus one step."""
    return float(line.s_m[-1] + (line.s_m[-1] - line.s_m[-2]))


def _time_at(line: RacingLine, s) -> np.ndarray:
    """Time (s) at arc lengths ``s`` in ``[0, length]`` along a closed lap."""
    return np.interp(s, np.append(line.s_m, _lap_length(line)), np.append(line.t_s, line.lap_time_s))


def _periodic(line: RacingLine, values, s) -> np.ndarray:
    return periodic_interp(s, line.s_m, values, _lap_length(line))


def compare_lines(records) -> Comparison:
    """Compare :class:`LineRecord` s of one track (raises :class:`TrackMismatch` otherwise) on
    the first one's grid; the first is the reference. Lines of another step are interpolated
    (their arc length scaled to the reference's lap length, which differs by round-off only)."""
    if len(records) < 2:
        raise ValueError("compare needs at least two racing lines")
    check_same_track(records)
    ref = records[0]
    L_ref = _lap_length(ref.line)
    s = ref.line.s_m
    scale = {r.label: _lap_length(r.line) / L_ref for r in records}
    t = {r.label: _time_at(r.line, s * scale[r.label]) for r in records}
    speed = {r.label: _periodic(r.line, r.line.speed_mps, s * scale[r.label]) for r in records}
    n = {r.label: _periodic(r.line, r.line.n_m, s * scale[r.label]) for r in records}
    delta = {lb: t[lb] - t[ref.label] for lb in t}
    segs = segments(ref.line, L_ref)
    totals = {}
    for seg in segs:
        seg["time_s"] = {}
        for r in records:
            k = scale[r.label]
            ta, tb = _time_at(r.line, seg["s_start_m"] * k), _time_at(r.line, seg["s_end_m"] * k)
            whole = len(segs) == 1
            seg["time_s"][r.label] = float(r.line.lap_time_s if whole else (tb - ta) % r.line.lap_time_s)
        tot = totals.setdefault(seg["kind"], {r.label: 0.0 for r in records})
        for lb, v in seg["time_s"].items():
            tot[lb] += v
    return Comparison(track=ref.track_name, length_m=L_ref, records=list(records), s_m=s.copy(), t_s=t,
                      delta_s=delta, speed_mps=speed, n_m=n, segments=segs, totals=totals)


def write_comparison(cmp: Comparison, folder, plots: bool = True) -> dict[str, Path]:
    """Write ``compare.json``, ``summary.json`` and (``plots``) ``compare_delta.png``,
    ``compare_speed.png``, ``compare_offset.png`` into the existing ``folder``."""
    from mphub_sym.atomic import atomic_write_text
    out = Path(folder)
    paths = {"compare.json": atomic_write_text(out / "compare.json", json.dumps(cmp.as_json()))}
    summary = {"schema": "mphub.compare_summary/1", "track": cmp.track, "reference": cmp.labels[0],
               "lines": [{"label": r.label, "file": r.path, "car": r.car, "lap_time_s": r.line.lap_time_s}
                         for r in cmp.records], "totals": cmp.totals}
    paths["summary.json"] = atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    if plots:
        from .plots import plot_comparison
        paths.update(plot_comparison(cmp, out))
    return paths
