"""The circuits shipped with the package, by name, and :func:`load_track`, the one way to load a track
by name (the default circuit, a shipped circuit or a CSV file).

29 real circuits in ``ocp/formats/track_data`` (LGPL-3.0, see ``track_data/README.md`` and its licence
file): four from TUM's minimum-time optimiser (``gtro/``) and 25 from TUM's racetrack database
(``rtdb/``, with that database's racing lines in ``rtdb/racelines/``). Each CSV has a manifest
beside it (``<name>.toml``: name, source, length, corner count and the loading options the circuit
needs, e.g. Suzuka's overpass crossing or the clipped inner widths of surveyed hairpins), so the
circuit loads with ``ocp.load_track("Spa")`` or ``--track spa`` (names are case-insensitive)
without the user knowing those options.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from mphub_sym.params import read_toml_file

from .default_circuit import default_track
from .track import Track, TrackError, load_track_file

__all__ = ["DATA_DIR", "Circuit", "circuits", "find_circuit", "load_track", "as_track", "corner_spans", "count_corners",
           "CORNER_RADIUS_M", "CORNER_TURN_RAD"]

DATA_DIR = Path(__file__).resolve().parent / "track_data"
CORNER_RADIUS_M = 300.0
"""A stretch of centre line tighter than this radius (m) may be a corner (see :func:`count_corners`)."""
CORNER_TURN_RAD = np.radians(25.0)
"""... if it turns the car by at least this much (rad) in one direction."""


@dataclass(frozen=True)
class Circuit:
    """One shipped circuit: ``name``, the CSV ``path``, its ``source`` (attribution), the
    manifest's ``length_m`` and ``corners`` (from the smoothed centre line), the loading options
    ``allow_crossings`` and ``clip_inner_width``, and the optional reference ``raceline`` CSV
    (``# x_m,y_m``) of the database it comes from."""

    name: str
    path: Path
    source: str
    length_m: float
    corners: int
    allow_crossings: bool
    clip_inner_width: bool
    raceline: Path | None
    manifest: Path

    def load(self, smoothing: float | None = None, **options) -> Track:
        """The circuit as a :class:`~ocp.formats.track.Track` (``options`` override the manifest's)."""
        opts = {"allow_crossings": self.allow_crossings, "clip_inner_width": self.clip_inner_width}
        opts.update({k: v for k, v in options.items() if v is not None})
        return load_track_file(self.path, smoothing=smoothing, name=self.name, **opts)


def _read_manifest(path: Path) -> Circuit:
    data, _ = read_toml_file(path, "circuit manifest")
    raceline = data.get("raceline")
    return Circuit(name=data["name"], path=path.with_name(data["file"]), source=data["source"],
                   length_m=float(data["length_m"]), corners=int(data["corners"]),
                   allow_crossings=bool(data.get("allow_crossings", False)),
                   clip_inner_width=bool(data.get("clip_inner_width", False)),
                   raceline=path.parent / raceline if raceline else None, manifest=path)


@lru_cache(maxsize=1)
def circuits() -> dict[str, Circuit]:
    """Every shipped circuit by name, in alphabetical order (case-insensitive)."""
    found = [_read_manifest(p) for p in sorted(DATA_DIR.glob("*/*.toml"))]
    return {c.name: c for c in sorted(found, key=lambda c: c.name.lower())}


def find_circuit(name: str) -> Circuit | None:
    """The circuit called ``name`` (case-insensitive), or None."""
    key = str(name).strip().lower()
    for c in circuits().values():
        if c.name.lower() == key:
            return c
    return None


def suggestion(name: str) -> str:
    """``" (did you mean X?)"`` for the closest circuit names, or ``""``."""
    names = list(circuits()) + ["default"]
    close = difflib.get_close_matches(str(name).lower(), [n.lower() for n in names], n=2, cutoff=0.6)
    real = [n for n in names if n.lower() in close]
    return f" (did you mean {' or '.join(real)}?)" if real else ""


def corner_spans(track, radius_m: float = CORNER_RADIUS_M,
                 turn_rad: float = CORNER_TURN_RAD) -> list[tuple[float, float]]:
    """``(s_start, s_end)`` (m) of each corner of a closed track's centre line: a maximal stretch
    tighter than ``radius_m`` whose curvature keeps one sign and that turns by at least
    ``turn_rad`` (a chicane is two corners, a slight kink none). A corner across the start line
    has ``s_end < s_start``. ``track``: a ``Track`` (or anything with its ``curvature``, ``s`` and
    ``length``), or a circuit's name."""
    if isinstance(track, str):
        track = load_track(track)
    k = np.asarray(track.curvature, dtype=float)
    s = np.asarray(track.s, dtype=float)
    n, ds = k.size, track.length / k.size
    sign = (np.sign(k) * (np.abs(k) > 1.0 / radius_m)).astype(int)
    starts = np.flatnonzero(sign != np.roll(sign, 1))
    if starts.size == 0:     # one kind all round the lap (a circle)
        return [(0.0, float(track.length))] if sign[0] and abs(k.sum() * ds) >= turn_rad else []
    out = []
    for a, e in zip(starts, np.roll(starts, -1)):
        idx = np.arange(a, a + (e - a) % n) % n
        if sign[a] and abs(k[idx].sum() * ds) >= turn_rad:
            out.append((float(s[a]), float(s[e]) if e else float(track.length)))
    return out


def count_corners(track, radius_m: float = CORNER_RADIUS_M, turn_rad: float = CORNER_TURN_RAD) -> int:
    """Number of corners of a closed track (:func:`corner_spans`)."""
    return len(corner_spans(track, radius_m, turn_rad))


def as_track(track, what: str = "track") -> "Track":
    """``track`` itself if it is a :class:`Track`, the circuit it names if it is a string
    (:func:`load_track`: ``"default"``, a shipped circuit, a CSV path); ``TypeError`` naming the
    accepted types otherwise (``what`` names the argument)."""
    if isinstance(track, Track):
        return track
    if isinstance(track, str):
        return load_track(track)
    raise TypeError(f"{what} must be a Track or a circuit's name (str, e.g. 'rounded_rectangle'), "
                    f"got {type(track).__name__}")


def load_track(name_or_path="default", smoothing: float | None = None, *, allow_crossings: bool | None = None,
               clip_inner_width: bool | None = None) -> Track:
    """The embedded default circuit (``"default"``), a shipped circuit by name (``"Spa"``,
    case-insensitive; ``mphub tracks`` lists them) or a track CSV file.

    Parameters
    ----------
    name_or_path : ``"default"``, a circuit name, or a path to a ``# x_m,y_m,w_tr_right_m,w_tr_left_m``
        file. A string with a path separator or a ``.csv`` ending is always a path.
    smoothing : periodic smoothing spline's ``s`` (m^2, on 1 m resampled points); default
        :data:`DEFAULT_SMOOTHING` for surveyed tracks, 0 (interpolation) for the designed default circuit.
    allow_crossings, clip_inner_width : see :func:`track_from_points`; ``None`` takes a shipped
        circuit's own setting (off for files).

    Raises
    ------
    FileNotFoundError, IsADirectoryError, TrackError
        Naming the file, or the unknown name with the closest circuit names.
    """
    text = str(name_or_path)
    if text.lower() == "default":
        return default_track() if smoothing is None else default_track(smoothing=smoothing)
    looks_like_path = isinstance(name_or_path, Path) or "/" in text or "\\" in text or text.lower().endswith(".csv")
    circuit = None if looks_like_path else find_circuit(text)
    if circuit is not None:
        return circuit.load(smoothing=smoothing, allow_crossings=allow_crossings, clip_inner_width=clip_inner_width)
    if not looks_like_path and not Path(text).exists():
        raise TrackError(f"no track called {text!r}{suggestion(text)}: give a circuit name "
                         f"(mphub tracks lists them), 'default' or a CSV file")
    return load_track_file(text, smoothing=smoothing, allow_crossings=bool(allow_crossings),
                           clip_inner_width=bool(clip_inner_width))
