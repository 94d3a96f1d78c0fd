"""Racing lines of one track side by side: where one car gains or loses time on another.

:func:`compare_lines` takes two or more ``racing_line.json`` documents (``mphub.racing_line/2`` or ``/1``,
read through :func:`ocp.formats.racing_line.load_racing_line`) of the same track, puts them on the first
line's arc-length grid and returns the time delta of each to the first over distance, the speed and
lateral-offset profiles, and a table of where the time goes: the first line split into corners
(its curvature above :data:`CORNER_CURVATURE`), braking zones (decelerating, on a straight or
into a corner) and straights, with each line's time in every segment. It is a data module: no solver, no CasADi.

Only what can be compared is: lines of one track (the same centre line, driven in the same
direction from the same start line: a circuit and its reverse are two tracks, whatever their
names), under distinct labels, and converged solves (a best iterate of a failed solve only when
asked for, and then marked as such in the table and the JSON).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..formats.circuits import corner_spans  # noqa: F401  (the corners mphub tracks counts; re-exported here)
from ..formats.racing_line import CONVERGED_STATUSES, RacingLine, load_racing_line
from ..formats.track import periodic_interp

__all__ = ["LineRecord", "Comparison", "compare_lines", "load_line_record", "corner_spans", "segments",
           "SCHEMA", "CORNER_CURVATURE", "BRAKING_DECELERATION", "SAME_TRACK_TOLERANCE_M", "SAME_START_TOLERANCE_M",
           "TrackMismatch", "UnconvergedLine", "check_same_track", "SUMMARY_SCHEMA", "COMPARE_FILES", "write_comparison",
           "time_at"]

SCHEMA = "mphub.compare/1"
SUMMARY_SCHEMA = "mphub.compare_summary/1"
COMPARE_FILES = ("compare.json", "summary.json", "compare_delta.png", "compare_speed.png", "compare_offset.png")
"""Every name :func:`write_comparison` may write in its folder (a user's file of one of them is refused)."""
CORNER_CURVATURE = 1 / 250
"""A point of a line is in a corner where its curvature exceeds this (1/m: radius below 250 m)."""
BRAKING_DECELERATION = 1.0
"""A point is in a braking zone where the car decelerates by more than this (m/s^2)."""
MIN_SEGMENT_M = 15.0
"""Segments shorter than this (m) are merged into their neighbour (no flicker at a boundary)."""
SAME_TRACK_TOLERANCE_M = 1.0
"""Largest distance (m) between the centre lines of two files for them to be the same track."""
SAME_START_TOLERANCE_M = 5.0
"""Largest difference (m) between where the same point lies along the two laps (their arc
lengths, scaled to one lap length): beyond it they start elsewhere or run the other way."""


class TrackMismatch(ValueError):
    """Two racing lines that do not belong to the same track."""


class UnconvergedLine(ValueError):
    """A racing line that is the best iterate of a solve that did not converge."""


@dataclass(frozen=True)
class LineRecord:
    """One racing line with where it came from: ``label``, ``path``, ``car``, ``track_name``,
    the track's centre line ``track_xy`` (2 x M) and widths ``track_w`` (right, left; 2 x M) at
    the line's nodes, its ``line`` and IPOPT's ``status`` of its solve."""

    label: str
    path: str
    car: str
    track_name: str
    track_xy: np.ndarray
    track_w: np.ndarray
    line: RacingLine
    status: str = "Solve_Succeeded"

    @property
    def converged(self) -> bool:
        """Whether the line is a converged solve (its status is one of ``CONVERGED_STATUSES``)."""
        return self.status in CONVERGED_STATUSES


def load_line_record(path, label: str | None = None) -> LineRecord:
    """Read a ``racing_line.json`` (validated) into a :class:`LineRecord`."""
    doc = load_racing_line(path)
    line = RacingLine.from_json(doc)
    tr = doc["track"]
    car = str(doc.get("car") or "?")
    return LineRecord(label=label or car, path=str(path), car=car, track_name=str(tr.get("name", "?")),
                      track_xy=np.vstack([tr["x_m"], tr["y_m"]]).astype(float),
                      track_w=np.vstack([tr["w_tr_right_m"], tr["w_tr_left_m"]]).astype(float), line=line,
                      status=str(doc.get("status")))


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


def _nearest_arc_length(points: np.ndarray, poly: np.ndarray, s_poly: np.ndarray, length: float) -> np.ndarray:
    """Arc length along the closed polyline ``poly`` (its vertices at ``s_poly``, lap ``length``)
    of the point of it nearest to each of ``points`` (2 x K)."""
    a = poly
    b = np.roll(poly, -1, axis=1)
    ab = b - a
    seg = np.diff(np.append(s_poly, length))
    L2 = np.maximum((ab ** 2).sum(axis=0), 1e-12)
    out = np.empty(points.shape[1])
    for i in range(points.shape[1]):
        p = points[:, i:i + 1]
        t = np.clip(((p - a) * ab).sum(axis=0) / L2, 0, 1)
        j = int(np.argmin((((a + t * ab) - p) ** 2).sum(axis=0)))
        out[i] = s_poly[j] + t[j] * seg[j]
    return out


def _check_direction_and_start(ref: "LineRecord", rec: "LineRecord") -> None:
    """Raise :class:`TrackMismatch` unless ``rec`` drives the centre line of ``ref`` in the same
    direction from the same start: each of its nodes lies where it should along ``ref``'s lap."""
    L_ref, L_rec = _lap_length(ref.line), _lap_length(rec.line)
    idx = np.arange(0, rec.track_xy.shape[1], max(1, rec.track_xy.shape[1] // 200))
    s_on_ref = _nearest_arc_length(rec.track_xy[:, idx], ref.track_xy, ref.line.s_m, L_ref)
    off = (s_on_ref - rec.line.s_m[idx] * L_ref / L_rec + 0.5 * L_ref) % L_ref - 0.5 * L_ref
    if np.abs(off).max() <= SAME_START_TOLERANCE_M:
        return
    steps = (np.diff(s_on_ref) + 0.5 * L_ref) % L_ref - 0.5 * L_ref
    if np.sum(steps < 0) > np.sum(steps > 0):
        raise TrackMismatch(f"{rec.path} drives track {rec.track_name!r} the other way round from {ref.path} "
                            f"(track {ref.track_name!r}): a circuit and its reverse are two tracks; compare lines "
                            f"of one track in one direction")
    raise TrackMismatch(f"{rec.path} (track {rec.track_name!r}) starts its lap {np.median(off):+.0f} m along the "
                        f"centre line from where {ref.path} starts: compare lines with the same start line")


def check_same_track(records) -> None:
    """Raise :class:`TrackMismatch` unless every record's track is the first one's: its centre
    line (points within :data:`SAME_TRACK_TOLERANCE_M` of the first's polyline, the same length to
    1 %), driven in the same direction from the same start line (each node where it should lie
    along the first's lap, within :data:`SAME_START_TOLERANCE_M`); the message names the files and
    what differs."""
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
        _check_direction_and_start(ref, rec)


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
                           "delta_to_reference_s": r.line.lap_time_s - self.records[0].line.lap_time_s,
                           "status": r.status, "converged": r.converged}
                          for r in self.records],
                "s_m": self.s_m.tolist(),
                "delta_t_s": {k: v.tolist() for k, v in self.delta_s.items()},
                "speed_mps": {k: v.tolist() for k, v in self.speed_mps.items()},
                "n_m": {k: v.tolist() for k, v in self.n_m.items()},
                "segments": [{k: v for k, v in seg.items() if k != "nodes"} for seg in self.segments],
                "totals": self.totals}

    def table_lines(self) -> list[str]:
        """The where-the-time-goes table as text lines (one per segment, then totals, then a note
        naming the unconverged lines, whose columns are marked ``*``)."""
        labels = self.labels
        mark = {r.label: "" if r.converged else "*" for r in self.records}
        head = f"{'segment':10s} {'from m':>8s} {'to m':>8s} " + " ".join(f"{lb[:12] + mark[lb]:>12s}" for lb in labels)
        head += "  " + " ".join(f"{('d ' + lb)[:12] + mark[lb]:>12s}" for lb in labels[1:])
        rows = [head]
        for seg in self.segments:
            t = seg["time_s"]
            rows.append(f"{seg['kind']:10s} {seg['s_start_m']:8.0f} {seg['s_end_m']:8.0f} "
                        + " ".join(f"{t[lb]:12.3f}" for lb in labels) + "  "
                        + " ".join(f"{t[lb] - t[labels[0]]:+12.3f}" for lb in labels[1:]))
        for kind, tot in self.totals.items():
            rows.append(f"{'all ' + kind:28s} " + " ".join(f"{tot[lb]:12.3f}" for lb in labels) + "  "
                        + " ".join(f"{tot[lb] - tot[labels[0]]:+12.3f}" for lb in labels[1:]))
        for r in self.records:
            if not r.converged:
                rows.append(f"* {r.label}: UNCONVERGED ({r.status}): the best iterate of a failed solve, not a lap")
        return rows


def _lap_length(line: RacingLine) -> float:
    """Length (m) of the closed lap of a line on equal intervals: the last node plus one step."""
    return float(line.s_m[-1] + (line.s_m[-1] - line.s_m[-2]))


def time_at(line: RacingLine, s) -> np.ndarray:
    """Time (s) at arc lengths ``s`` in ``[0, length]`` along a closed lap."""
    return np.interp(s, np.append(line.s_m, _lap_length(line)), np.append(line.t_s, line.lap_time_s))


def _periodic(line: RacingLine, values, s) -> np.ndarray:
    return periodic_interp(s, line.s_m, values, _lap_length(line))


def _as_record(item) -> LineRecord:
    if isinstance(item, LineRecord):
        return item
    if isinstance(item, (str, Path)):
        return load_line_record(item)
    raise TypeError(f"a line to compare must be a LineRecord or the path of a racing_line.json (str or Path), "
                    f"got {type(item).__name__}")


def compare_lines(records, allow_unconverged: bool = False) -> Comparison:
    """Compare :class:`LineRecord` s (or paths of ``racing_line.json`` files) of one track on
    the first one's grid; the first is the reference. Lines of another step are interpolated
    (their arc length scaled to the reference's lap length, which differs by round-off only).

    Raises :class:`TrackMismatch` for lines of different tracks (:func:`check_same_track`),
    ``ValueError`` for two lines under one label, :class:`UnconvergedLine` for a line that did not
    converge unless ``allow_unconverged`` (it is then marked in the table and the JSON),
    ``TypeError`` for anything but records and paths."""
    if isinstance(records, (str, Path, LineRecord)):
        raise TypeError("compare_lines takes a list of lines (LineRecord or racing_line.json paths)")
    records = [_as_record(r) for r in records]
    if len(records) < 2:
        raise ValueError("compare needs at least two racing lines")
    labels = [r.label for r in records]
    twice = sorted({lb for lb in labels if labels.count(lb) > 1})
    if twice:
        raise ValueError(f"two lines have the label {twice[0]!r}: give each line its own label")
    if not allow_unconverged:
        for r in records:
            if not r.converged:
                raise UnconvergedLine(f"{r.path} is not a converged lap (status {r.status}): its solve did not "
                                      f"converge; compare it only knowingly (--allow-unconverged)")
    check_same_track(records)
    ref = records[0]
    L_ref = _lap_length(ref.line)
    s = ref.line.s_m
    scale = {r.label: _lap_length(r.line) / L_ref for r in records}
    t = {r.label: time_at(r.line, s * scale[r.label]) for r in records}
    speed = {r.label: _periodic(r.line, r.line.speed_mps, s * scale[r.label]) for r in records}
    n = {r.label: _periodic(r.line, r.line.n_m, s * scale[r.label]) for r in records}
    delta = {lb: t[lb] - t[ref.label] for lb in t}
    segs = segments(ref.line, L_ref)
    totals = {}
    for seg in segs:
        seg["time_s"] = {}
        for r in records:
            k = scale[r.label]
            ta, tb = time_at(r.line, seg["s_start_m"] * k), time_at(r.line, seg["s_end_m"] * k)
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
    summary = {"schema": SUMMARY_SCHEMA, "track": cmp.track, "reference": cmp.labels[0],
               "lines": [{"label": r.label, "file": r.path, "car": r.car, "lap_time_s": r.line.lap_time_s,
                          "status": r.status, "converged": r.converged} for r in cmp.records],
               "totals": cmp.totals}
    paths["summary.json"] = atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    if plots:
        from ..output.plots import plot_comparison
        paths.update(plot_comparison(cmp, out))
    return paths
