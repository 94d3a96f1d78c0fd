"""Closed race tracks: centre line, widths, arc length, heading and curvature.

A :class:`Track` is a closed loop sampled uniformly in arc length from a periodic cubic spline of
its centre line, so heading and curvature are the spline's analytic derivatives, not finite
differences of noisy points. Tracks come from control points (:func:`track_from_points`, an
interpolating or smoothing periodic spline) or from the widely used CSV format
``# x_m,y_m,w_tr_right_m,w_tr_left_m`` (:func:`load_track_file`). Loading a track by name (the
default circuit, a shipped circuit, a file) is the catalogue's: :func:`ocp.formats.circuits.load_track`.

Conventions: the lateral offset ``n`` is positive to the left of the direction of travel,
curvature ``kappa`` is positive in a left turn, heading is measured from the x axis (rad).
"""
from __future__ import annotations

import csv
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mphub_sym.atomic import atomic_write_text, read_input_file
from mphub_sym.params import is_real_number

from . import track_cache

__all__ = ["Track", "TrackError", "periodic_interp", "track_from_points", "load_track_file", "read_track_csv",
           "DEFAULT_SMOOTHING", "MAX_COORDINATE_M", "MAX_LAP_M"]

DEFAULT_SMOOTHING = 10.0
"""Default smoothing of surveyed centre lines: ``splprep``'s ``s`` (m^2, sum of squared deviations)
on the points resampled at 1 m. 0 interpolates the points exactly."""

MAX_COORDINATE_M = 1e6
"""Largest admitted coordinate or width (m): 1,000 km from the origin."""
MAX_LAP_M = 100e3
"""Longest admitted centre line (m); the Nordschleife is 20.8 km."""
MIN_LAP_M = 200.0
"""A lap shorter than this (m) that is wider than its radius is taken for one drawn in km."""
MAX_TRACK_FILE_BYTES = 64 * 2 ** 20
"""Largest admitted track CSV (64 MiB; a 20 km circuit surveyed every 0.1 m is about 8 MiB)."""
CLOSING_GAP_FACTOR = 5.0
"""A loop whose closing step (last point to first) is longer than this many times its longest
other step, and than :data:`CLOSING_GAP_MIN_M`, is taken for an open line."""
CLOSING_GAP_MIN_M = 20.0
_RESAMPLE_M = 1.0
_SAMPLE_M = 0.5
_OVERLAP_SPACING_M = 2.0


class TrackError(ValueError):
    """A track that cannot be raced: the message names the problem and where it is."""


@dataclass(frozen=True, eq=False)
class Track:
    """A closed track sampled uniformly in arc length (the first sample is not repeated at the end).

    Attributes
    ----------
    name : track name.
    s : arc length of each sample in m, from 0 to ``length - ds``.
    x, y : centre line in m.
    heading : direction of the centre line in rad (unwrapped).
    curvature : signed curvature in 1/m (positive turning left).
    w_right, w_left : distance from the centre line to the right and left edge in m.
    length : lap length in m.
    allow_crossings : accept a centre line that crosses itself (a figure-eight circuit with an
        overpass, e.g. Suzuka); by default a crossing is an error.
    """

    name: str
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    w_right: np.ndarray
    w_left: np.ndarray
    length: float
    allow_crossings: bool = False
    _check: bool = field(default=True, repr=False)

    def __post_init__(self) -> None:
        if self._check:
            validate_track(self)

    # --- sampling ---------------------------------------------------------------------------
    def at(self, s_query) -> dict[str, np.ndarray]:
        """Periodic linear interpolation of every field at arc lengths ``s_query`` (m).

        Returns a dict with ``x, y, heading, curvature, w_right, w_left``; the heading is
        interpolated continuously across the start line.
        """
        sq = np.mod(np.asarray(s_query, dtype=float), self.length)
        s_ext = np.append(self.s, self.length)
        out = {}
        for key in ("x", "y", "curvature", "w_right", "w_left"):
            v = getattr(self, key)
            out[key] = np.interp(sq, s_ext, np.append(v, v[0]))
        closing = self.heading[-1] + _wrap(self.heading[0] - self.heading[-1])
        out["heading"] = np.interp(sq, s_ext, np.append(self.heading, closing))
        return out

    def nodes(self, step_m: float) -> tuple[np.ndarray, float]:
        """Arc lengths of ``N = round(length / step_m)`` evenly spaced nodes and their spacing ``h``."""
        if not (np.isfinite(step_m) and step_m > 0):
            raise ValueError(f"step_m must be a positive length in m, got {float(step_m)}")
        n = max(int(round(self.length / step_m)), 8)
        h = self.length / n
        return np.arange(n) * h, h

    def interval_curvature(self, s0, h: float) -> np.ndarray:
        """Mean curvature (1/m) over ``[s0, s0 + h]``: the heading change divided by ``h``.

        The transcription uses it on each interval instead of point samples of the spline's
        curvature: the heading it integrates then matches the centre line's exactly at every
        node, and survey noise shorter than the interval is filtered out."""
        a = self.at(s0)["heading"]
        b = self.at(np.asarray(s0) + h * 0.5)["heading"]
        c = self.at(np.asarray(s0) + h)["heading"]
        return (_wrap(b - a) + _wrap(c - b)) / h

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Left and right edge polylines ``(xl, yl, xr, yr)`` in m."""
        nx, ny = -np.sin(self.heading), np.cos(self.heading)
        return (self.x + self.w_left * nx, self.y + self.w_left * ny,
                self.x - self.w_right * nx, self.y - self.w_right * ny)

    def viaduct_start_s(self, length_m: float = 120.0) -> float:
        """Arc length (m) where a straight viaduct of ``length_m`` starts: the window of that
        length with the smallest largest |curvature| (centred in the straightest section).

        Raises ``ValueError`` if the lap is not longer than the viaduct.
        """
        if not (length_m > 0 and length_m < self.length):
            raise ValueError(f"viaduct length {length_m} m must be positive and below the lap length {self.length:.1f} m")
        ds = self.length / self.s.size
        k = max(int(np.ceil(length_m / ds)), 1)
        ak = np.abs(self.curvature)
        ext = np.concatenate([ak, ak[:k]])
        # sliding max via a stride view (windows of k+1 samples starting at each sample)
        win = np.lib.stride_tricks.sliding_window_view(ext, k + 1)[: ak.size]
        worst = win.max(axis=1)
        best = worst.min()
        starts = np.flatnonzero(worst <= best * (1 + 1e-9) + 1e-12)
        # several equally straight windows: take the middle of the longest run of them
        runs = np.split(starts, np.flatnonzero(np.diff(starts) > 1) + 1)
        if len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == ak.size - 1:
            runs[0] = np.concatenate([runs[-1] - ak.size, runs[0]])
            runs.pop()
        run = max(runs, key=len)
        return float(np.mod(run[len(run) // 2] * ds, self.length))

    # --- output -----------------------------------------------------------------------------
    def to_csv(self, path, step_m: float | None = None) -> Path:
        """Write ``# x_m,y_m,w_tr_right_m,w_tr_left_m`` (closed loop, no repeated end point).

        ``step_m`` resamples (default: the stored samples). Written as a whole (a temporary file
        renamed over ``path``)."""
        if step_m is None:
            x, y, wr, wl = self.x, self.y, self.w_right, self.w_left
        else:
            s, _ = self.nodes(step_m)
            d = self.at(s)
            x, y, wr, wl = d["x"], d["y"], d["w_right"], d["w_left"]
        rows = (",".join(f"{v:.6f}" for v in row) for row in zip(x, y, wr, wl))
        return atomic_write_text(path, "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "".join(r + "\n" for r in rows))


def periodic_interp(s, nodes, values, length: float) -> np.ndarray:
    """Linear interpolation of ``values`` given at ``nodes`` (increasing, in ``[0, length)``) on a
    closed lap: ``s`` taken modulo ``length``, the last node joined to the first."""
    return np.interp(np.mod(s, length), np.append(nodes, length), np.append(values, values[0]))


def _wrap(a):
    """Angle wrapped to (-pi, pi]."""
    return np.mod(np.asarray(a) + np.pi, 2 * np.pi) - np.pi


# --- validation -------------------------------------------------------------------------------
def validate_raw_points(x, y, w_right, w_left) -> None:
    """Checks on the given points before any fitting: finite, enough distinct points, no repeated
    consecutive points, positive widths. Raises :class:`TrackError`."""
    arrays = {"x": x, "y": y, "w_right": w_right, "w_left": w_left}
    for key, v in arrays.items():
        if v.ndim != 1:
            raise TrackError(f"track {key} must be a 1-D array, got shape {v.shape}")
        if v.size != x.size:
            raise TrackError(f"track {key} has {v.size} values but x has {x.size}")
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise TrackError(f"track {key} has non-finite values at point(s) {bad[:5].tolist()}")
    for key, v in arrays.items():
        far = np.flatnonzero(np.abs(v) > MAX_COORDINATE_M)
        if far.size:
            raise TrackError(f"track {key} = {float(v[far[0]]):g} m at point {far[0]} is beyond "
                             f"{MAX_COORDINATE_M / 1e3:,.0f} km: the format is in metres")
    distinct = np.unique(np.round(np.column_stack([x, y]), 9), axis=0).shape[0]
    if distinct < 4:
        raise TrackError(f"a closed track needs at least 4 distinct centre-line points, got {distinct}")
    step = np.hypot(np.diff(x), np.diff(y))
    rep = np.flatnonzero(step <= 1e-9 * max(1.0, np.ptp(x) + np.ptp(y)))
    if rep.size:
        raise TrackError(f"repeated consecutive centre-line points at index {rep[:5].tolist()} "
                         f"(x={x[rep[0]]:.3f}, y={y[rep[0]]:.3f})")
    for key in ("w_right", "w_left"):
        bad = np.flatnonzero(arrays[key] <= 0)
        if bad.size:
            raise TrackError(f"track width {key} must be positive; point {bad[0]} has {float(arrays[key][bad[0]]):g} m")
    loop = float(np.hypot(np.diff(np.append(x, x[0])), np.diff(np.append(y, y[0]))).sum())
    if loop > MAX_LAP_M:
        raise TrackError(f"the centre line is {loop / 1e3:,.0f} km long, longer than any circuit "
                         f"({MAX_LAP_M / 1e3:.0f} km at most): the format is in metres")
    radius = loop / (2 * np.pi)
    width = float(np.median(w_right + w_left))
    if loop < MIN_LAP_M and width > radius:
        raise TrackError(f"the lap is only {loop:.3g} m long but {width:.3g} m wide (wider than its "
                         f"radius {radius:.3g} m): are the coordinates in km? The format is in metres")


def _segments_intersect(x, y) -> tuple[int, int] | None:
    """First pair of non-adjacent polyline segments (closed loop) that cross, or None."""
    p = np.column_stack([x, y])
    q = np.roll(p, -1, axis=0)
    n = p.shape[0]
    lo, hi = np.minimum(p, q), np.maximum(p, q)
    chunk = 256
    for i0 in range(0, n, chunk):
        i = np.arange(i0, min(i0 + chunk, n))[:, None]
        j = np.arange(n)[None, :]
        near = (j > i + 1) & ~((i == 0) & (j == n - 1))
        box = ((lo[i, 0] <= hi[j, 0]) & (lo[j, 0] <= hi[i, 0]) & (lo[i, 1] <= hi[j, 1]) & (lo[j, 1] <= hi[i, 1]))
        cand = near & box
        if not cand.any():
            continue
        ii, jj = np.nonzero(cand)
        ii = ii + i0
        a, b, c, d = p[ii], q[ii], p[jj], q[jj]

        def orient(u, v, w):
            return np.sign((v[:, 0] - u[:, 0]) * (w[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (w[:, 0] - u[:, 0]))

        hit = (orient(a, b, c) * orient(a, b, d) < 0) & (orient(c, d, a) * orient(c, d, b) < 0)
        if hit.any():
            k = np.flatnonzero(hit)[0]
            return int(ii[k]), int(jj[k])
    return None


_CROSSINGS: dict[bytes, tuple] = {}
"""The results of :func:`_crossings` by the digest of the arrays they depend on (a track is
validated when it is made and again by each lap problem; the same arrays give the same answer)."""


def _crossings(track: Track) -> tuple:
    """``(self-intersection, overlapping surface)`` of the track (:func:`_segments_intersect`,
    :func:`_surfaces_overlap`), each None when there is none; computed once for the same arrays."""
    digest = hashlib.blake2b(digest_size=16)
    for key in ("s", "x", "y", "heading", "w_right", "w_left"):
        digest.update(np.ascontiguousarray(getattr(track, key), dtype=float).tobytes())
    digest.update(repr(float(track.length)).encode())
    key = digest.digest()
    if key not in _CROSSINGS:
        hit = _segments_intersect(track.x, track.y)
        if len(_CROSSINGS) >= 64:
            _CROSSINGS.clear()
        _CROSSINGS[key] = (hit, _surfaces_overlap(track) if hit is None else None)
    return _CROSSINGS[key]


def validate_track(track: Track, min_width_m: float = 0.0) -> None:
    """Checks on a fitted track: finite samples, positive widths wider than ``min_width_m``, no
    self-intersection of the centre line, corner radius larger than the inner half-width, no part
    of the surface over another (the last two not with ``allow_crossings``).

    Raises :class:`TrackError` naming the problem and its arc length on the track.
    """
    for key in ("s", "x", "y", "heading", "curvature", "w_right", "w_left"):
        v = getattr(track, key)
        if not np.all(np.isfinite(v)):
            raise TrackError(f"track {track.name!r}: non-finite {key}")
    length = track.length
    if not (is_real_number(length) and np.isfinite(length) and length > 0):
        raise TrackError(f"track {track.name!r}: its length must be a finite number of m > 0, got {length!r}")
    if track.s.size < 4 or track.s[0] < 0 or np.any(np.diff(track.s) <= 0) or track.s[-1] >= length:
        raise TrackError(f"track {track.name!r}: the samples' arc lengths s must increase from 0 to below the "
                         f"length {length:g} m")
    width = track.w_right + track.w_left
    if np.any(track.w_right <= 0) or np.any(track.w_left <= 0):
        k = int(np.argmin(np.minimum(track.w_right, track.w_left)))
        raise TrackError(f"track {track.name!r}: non-positive width at s = {track.s[k]:.1f} m")
    if np.any(width <= min_width_m):
        k = int(np.argmin(width))
        raise TrackError(f"track {track.name!r} is {width[k]:.2f} m wide at s = {track.s[k]:.1f} m, "
                         f"not wider than the car plus margin ({min_width_m:.2f} m)")
    hit, overlap = (None, None) if track.allow_crossings else _crossings(track)
    if hit is not None:
        i, j = hit
        raise TrackError(f"track {track.name!r}: the centre line intersects itself "
                         f"(near s = {track.s[i]:.1f} m and s = {track.s[j]:.1f} m)")
    inner = np.where(track.curvature > 0, track.w_left, track.w_right)
    ratio = np.abs(track.curvature) * inner
    if np.any(ratio >= 1):
        k = int(np.argmax(ratio))
        raise TrackError(f"track {track.name!r}: corner radius {1 / abs(track.curvature[k]):.2f} m at "
                         f"s = {track.s[k]:.1f} m is smaller than the inner half-width {inner[k]:.2f} m "
                         f"(the inner edge would fold over itself); check the widths there, or load the track with "
                         f"clip_inner_width (mphub --clip-inner-width) to clip the inner width to 0.9 times the radius")
    if overlap is not None:
        s_i, s_j, dist, widths = overlap
        raise TrackError(f"track {track.name!r}: its surface overlaps itself: near s = {s_i:.1f} m and s = {s_j:.1f} m "
                         f"the centre line passes {dist:.1f} m from itself, less than the {widths:.1f} m of the two "
                         f"half-widths there; check the points and widths (a circuit that crosses itself on a bridge "
                         f"is loaded with allow_crossings, mphub --allow-crossings)")


def validate_closed_loop(x, y) -> None:
    """The points of an open loop (no repeated end point) describe a closed circuit: the closing
    step, from the last point back to the first, is not :data:`CLOSING_GAP_FACTOR` times longer
    than the longest other step (and longer than :data:`CLOSING_GAP_MIN_M`), which would close an
    open line (a stretch of road, three quarters of a circuit) with a straight of its own.
    Raises :class:`TrackError`."""
    steps = np.hypot(np.diff(x), np.diff(y))
    gap = float(np.hypot(x[0] - x[-1], y[0] - y[-1]))
    longest = float(steps.max())
    if gap > max(CLOSING_GAP_FACTOR * longest, CLOSING_GAP_MIN_M):
        raise TrackError(f"the centre line is not closed: its last point is {gap:.1f} m from its first, "
                         f"{gap / longest:.0f} times its longest other step ({longest:.1f} m); a track is a closed "
                         f"loop: end it next to its first point")


def _near_pairs(x, y, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``i < j`` of the points closer than ``radius`` (and some farther): the points
    binned in square cells of that size, each compared with the points of its own and the
    neighbouring cells."""
    cx = np.floor(x / radius).astype(np.int64)
    cy = np.floor(y / radius).astype(np.int64)
    span = int(cy.max() - cy.min()) + 3
    key = (cx - cx.min() + 1) * span + (cy - cy.min() + 1)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    pairs_i, pairs_j = [], []
    for ox in (-1, 0, 1):
        for oy in (-1, 0, 1):
            want = key + ox * span + oy
            lo = np.searchsorted(sorted_key, want, side="left")
            count = np.searchsorted(sorted_key, want, side="right") - lo
            i = np.repeat(np.arange(x.size), count)
            start = np.repeat(lo - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
            j = order[np.arange(i.size) + start]
            keep = i < j
            pairs_i.append(i[keep])
            pairs_j.append(j[keep])
    return np.concatenate(pairs_i), np.concatenate(pairs_j)


def _surfaces_overlap(track: Track) -> tuple[float, float, float, float] | None:
    """Where two parts of the track that are not neighbours along it overlap most: the point pair
    (on samples about 2 m apart) whose distance is furthest below the sum of the half-widths facing
    each other, by more than that spacing, as ``(s_i, s_j, distance, half-widths)``, or None.

    Parts closer along the track than pi times the larger half-width are neighbours: on a corner
    whose radius exceeds the inner half-width (checked apart) their surfaces cannot fold over."""
    n = track.s.size
    ds = track.length / n
    k = np.arange(0, n, max(1, int(_OVERLAP_SPACING_M // ds)))
    x, y, s = track.x[k], track.y[k], track.s[k]
    tx, ty = np.cos(track.heading[k]), np.sin(track.heading[k])
    wl, wr = track.w_left[k], track.w_right[k]
    tol = max(float(np.diff(s).max(initial=ds)), 0.5)
    i, j = _near_pairs(x, y, 2 * float(np.maximum(wl, wr).max()) + tol)
    dx, dy = x[j] - x[i], y[j] - y[i]
    dist = np.hypot(dx, dy)
    sep = np.abs(s[j] - s[i])
    sep = np.minimum(sep, track.length - sep)
    h_i = np.where(tx[i] * dy - ty[i] * dx > 0, wl[i], wr[i])    # the side of i that faces j
    h_j = np.where(tx[j] * dy - ty[j] * dx < 0, wl[j], wr[j])    # and of j that faces i
    apart = sep > np.pi * np.maximum(np.maximum(wl[i], wr[i]), np.maximum(wl[j], wr[j])) + tol
    over = np.flatnonzero(apart & (dist < h_i + h_j - tol))
    if not over.size:
        return None
    q = over[np.argmax((h_i + h_j - dist)[over])]
    return float(s[i[q]]), float(s[j[q]]), float(dist[q]), float(h_i[q] + h_j[q])


# --- construction -----------------------------------------------------------------------------
def _open_loop(x, y, wr, wl):
    """Drop a repeated end point of a closed loop."""
    if x.size > 1 and np.hypot(x[-1] - x[0], y[-1] - y[0]) <= 1e-6 * max(1.0, np.ptp(x) + np.ptp(y)):
        return x[:-1], y[:-1], wr[:-1], wl[:-1]
    return x, y, wr, wl


def _polyline_s(x, y):
    """Cumulative chord length of the closed polyline, with the closing segment: n + 1 values."""
    seg = np.hypot(np.diff(np.append(x, x[0])), np.diff(np.append(y, y[0])))
    return np.concatenate([[0.0], np.cumsum(seg)])


def track_from_points(x, y, w_right, w_left=None, *, name: str = "track",
                      smoothing: float = DEFAULT_SMOOTHING, sample_m: float = _SAMPLE_M,
                      allow_crossings: bool = False, clip_inner_width: bool = False) -> Track:
    """A closed :class:`Track` through (``smoothing = 0``) or near the points of its centre line.

    Parameters
    ----------
    x, y : centre-line points in m, a closed loop with or without a repeated end point.
    w_right, w_left : width from the centre line to the right / left edge in m (scalars or per
        point). With ``w_left = None``, ``w_right`` is the total width, split evenly.
    name : track name.
    smoothing : ``scipy.interpolate.splprep``'s smoothing ``s`` (m^2) of a periodic cubic spline
        fitted to the points resampled every 1 m; 0 interpolates the given points (control points
        of a designed circuit). Surveyed centre lines need about 10.
    sample_m : spacing of the stored samples in m.
    allow_crossings : accept a self-crossing centre line (figure-eight circuits with an overpass).
    clip_inner_width : where a corner's radius is below the inner half-width (surveyed hairpins
        whose inner edge, offset from the centre line, would fold over), clip that width to 0.9
        times the radius instead of raising.

    Raises
    ------
    TrackError
        For fewer than 4 distinct points, repeated consecutive points, non-finite values,
        non-positive widths, a self-intersecting centre line or a corner tighter than its inner
        half-width.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if w_left is None:
        total = np.broadcast_to(np.asarray(w_right, dtype=float), x.shape)
        w_right, w_left = total / 2, total / 2
    w_right = np.array(np.broadcast_to(np.asarray(w_right, dtype=float), x.shape))
    w_left = np.array(np.broadcast_to(np.asarray(w_left, dtype=float), x.shape))
    if not (np.isfinite(smoothing) and smoothing >= 0):
        raise ValueError(f"smoothing must be a finite non-negative number, got {float(smoothing)}")
    validate_raw_points(x, y, w_right, w_left)
    x, y, w_right, w_left = _open_loop(x, y, w_right, w_left)
    validate_raw_points(x, y, w_right, w_left)
    validate_closed_loop(x, y)

    fit_key = track_cache.key((x, y, w_right, w_left), (float(smoothing), float(sample_m), bool(clip_inner_width)))
    fitted = track_cache.find(fit_key)
    if fitted is None:
        fitted = _fit_centre_line(x, y, w_right, w_left, smoothing, sample_m, clip_inner_width)
        track_cache.store(fit_key, fitted)
    arrays = {f: fitted[f] for f in track_cache.FIELDS if f != "length"}
    return Track(name=name, **arrays, length=float(fitted["length"]), allow_crossings=allow_crossings)


def _fit_centre_line(x, y, w_right, w_left, smoothing: float, sample_m: float, clip_inner_width: bool) -> dict:
    """The sampled arrays (:data:`ocp.formats.track_cache.FIELDS`) of the periodic spline through
    or near the open loop ``x, y`` (see :func:`track_from_points`)."""
    from scipy.interpolate import splev, splprep   # 0.6 s to import: only when the fit is not cached

    s_poly = _polyline_s(x, y)
    if smoothing > 0:
        # resample the closed polyline at ~1 m so the smoothing acts per metre of track
        m = max(int(np.ceil(s_poly[-1] / _RESAMPLE_M)), 8)
        sr = np.linspace(0, s_poly[-1], m, endpoint=False)
        xf, yf = np.interp(sr, s_poly, np.append(x, x[0])), np.interp(sr, s_poly, np.append(y, y[0]))
    else:
        xf, yf = x, y
    tck, _ = splprep([np.append(xf, xf[0]), np.append(yf, yf[0])], s=smoothing, per=1, k=3)

    # arc length of the spline by dense evaluation, then uniform samples in arc length
    uu = np.linspace(0, 1, max(20 * xf.size, 4000) + 1)
    dx, dy = splev(uu, tck, der=1)
    speed = np.hypot(dx, dy)
    s_of_u = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(uu))])
    length = float(s_of_u[-1])
    n = max(int(round(length / sample_m)), 16)
    s = np.arange(n) * (length / n)
    u = np.interp(s, s_of_u, uu)
    px, py = splev(u, tck)
    d1x, d1y = splev(u, tck, der=1)
    d2x, d2y = splev(u, tck, der=2)
    heading = np.unwrap(np.arctan2(d1y, d1x))
    curvature = (d1x * d2y - d1y * d2x) / np.hypot(d1x, d1y) ** 3

    # widths: periodic interpolation of the given points along the polyline arc length, mapped
    # onto the spline's arc length by the nearest of the original points' parameter
    frac = s_poly[:-1] / s_poly[-1]
    wr = np.interp(s / length, np.append(frac, 1.0), np.append(w_right, w_right[0]))
    wl = np.interp(s / length, np.append(frac, 1.0), np.append(w_left, w_left[0]))
    if clip_inner_width:
        radius = 1 / np.maximum(np.abs(curvature), 1e-12)
        left = curvature > 0
        wl = np.where(left, np.minimum(wl, 0.9 * radius), wl)
        wr = np.where(~left, np.minimum(wr, 0.9 * radius), wr)
    return {"s": s, "x": np.asarray(px, dtype=float), "y": np.asarray(py, dtype=float), "heading": heading,
            "curvature": np.asarray(curvature, dtype=float), "w_right": wr, "w_left": wl, "length": np.array(length)}


def read_track_csv(path, text: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read ``x_m, y_m, w_tr_right_m, w_tr_left_m`` (or 3 columns: x, y, total width split evenly),
    separated by ``,`` or ``;``, lines starting with ``#`` ignored, UTF-8 with or without a BOM.

    This is the one reader of the track format (the optimiser's and the demo's). ``text``, when
    given, is read instead of the file and ``path`` only names it in messages.

    Raises ``FileNotFoundError`` for a missing file, ``IsADirectoryError`` for a folder and
    :class:`TrackError` for an empty name, a file that is not a regular one or is larger than
    :data:`MAX_TRACK_FILE_BYTES` (``mphub_sym.atomic.read_input_file``) and a malformed one; every
    message names the file (and the line).
    """
    if text is None:
        raw = read_input_file(path, "track file", MAX_TRACK_FILE_BYTES, TrackError)
        path = Path(path)
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            line = raw[:exc.start].count(b"\n") + 1
            raise TrackError(f"{path}:{line}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                             f"{exc.start}): a track is a CSV text file") from None
    elif text.startswith("\ufeff"):
        text = text[1:]
    path = Path(path)
    rows, lines, lineno = [], [], 0
    delim = ";" if text.count(";") > text.count(",") else ","
    try:
        for lineno, row in enumerate(csv.reader(text.splitlines(), delimiter=delim), start=1):
            if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                continue
            if len(row) not in (3, 4):
                raise TrackError(f"{path}:{lineno}: expected 3 or 4 columns (x_m, y_m, w_tr_right_m, "
                                 f"w_tr_left_m), got {len(row)}")
            try:
                rows.append([float(v) for v in row])
            except ValueError:
                shown = ", ".join(v if len(v) <= 20 else v[:17] + "..." for v in row)
                raise TrackError(f"{path}:{lineno}: not a number in '{shown}'") from None
            lines.append(lineno)
    except csv.Error as exc:
        raise TrackError(f"{path}:{lineno + 1}: {exc}") from None
    if not rows:
        raise TrackError(f"{path}: no track points")
    ncol = {len(r) for r in rows}
    if len(ncol) != 1:
        raise TrackError(f"{path}: rows have different numbers of columns {sorted(ncol)}")
    a = np.array(rows)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = bad[0]
        raise TrackError(f"{path}:{lines[i]}: column {j + 1} is not a finite number ({float(a[i, j])})")
    if a.shape[1] == 3:
        return a[:, 0], a[:, 1], a[:, 2] / 2, a[:, 2] / 2
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def load_track_file(path, smoothing: float | None = None, *, name: str | None = None,
                    allow_crossings: bool = False, clip_inner_width: bool = False, text: str | None = None) -> Track:
    """A track from a CSV file (see :func:`read_track_csv` and :func:`track_from_points`); every
    error names the file."""
    x, y, wr, wl = read_track_csv(path, text=text)
    try:
        return track_from_points(x, y, wr, wl, name=name or Path(path).stem, allow_crossings=allow_crossings,
                                 clip_inner_width=clip_inner_width,
                                 smoothing=DEFAULT_SMOOTHING if smoothing is None else smoothing)
    except TrackError as exc:
        raise TrackError(f"{path}: {exc}") from None
