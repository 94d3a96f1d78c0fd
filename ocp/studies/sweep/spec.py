"""What a setup sweep solves: the spec (base car, tracks, step, varied parameters, sampling), its
validation, the points it makes and the order in which they warm-start each other.

A spec is read from a TOML file (:func:`read_spec_file`), from ``mphub sweep`` options
(:func:`vary_from_text`) or built in Python (:class:`SweepSpec`). :func:`plan` checks every
point before any work (an unknown parameter, a value outside a field's range, an empty range, a
car that the track or the lap problem refuses raise :class:`SweepSpecError`) and returns the
:class:`SweepPlan`: the points, each with its car, its folder, a key that identifies its result on
disk, and the already solved neighbour it starts from (:func:`warm_start_tree`).

This module does no solving and imports neither Dask nor the solver.
"""
from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SweepSpec", "Varied", "SweepPoint", "SweepPlan", "SweepSpecError", "plan", "read_spec_file",
           "vary_from_text", "latin_hypercube", "warm_start_tree", "slug", "point_count", "SAMPLINGS", "SPEC_KEYS",
           "SOLVER", "MAX_POINTS"]

SAMPLINGS = ("grid", "lhs")
"""``grid``: every combination of the varied values; ``lhs``: Latin-hypercube samples."""
SPEC_KEYS = ("car", "tracks", "step_m", "sampling", "samples", "seed", "max_iter", "vary")
"""The keys of a sweep file (and of a spec given as a dict)."""
MAX_POINTS = 10_000
"""The most points (laps) of one sweep: a grid's combinations, or the Latin-hypercube samples,
times the tracks (``--samples`` at most this). A spec of more is refused before any point is made:
the plan costs O(n^2) in its warm-start tree (:func:`warm_start_tree`, 0.8 s for 8,000 points
on a 2-core machine, hours for a million) and memory in proportion to the points, and each point
is a lap of a second or more."""
SOLVER = {"degree": 2, "load_transfer": "exact", "tol": 1e-6}
"""The solve of every point (``ocp.solve_lap``'s defaults); part of each point's key."""
LAP_CHECK_FIELDS = ("width", "B_f", "C_f", "E_f", "B_r", "C_r", "E_r")
"""The car fields that ``ocp.check_lap_inputs`` checks against the track or the tyre model beyond
their own ranges (a car wider than the track, a tyre curve without a peak): it runs once per track
and distinct combination of these (on a long track it takes most of a second)."""


class SweepSpecError(ValueError):
    """A sweep spec that cannot be run; the message names the file or option and the problem."""


@dataclass(frozen=True)
class Varied:
    """One varied car parameter: explicit ``values`` (a list) or a range ``lo`` to ``hi``
    (``n`` evenly spaced values for a grid; the interval itself for Latin-hypercube sampling)."""

    name: str
    values: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    n: int | None = None

    @property
    def is_range(self) -> bool:
        return self.values is None

    def grid_values(self) -> np.ndarray:
        """The values of a grid sweep."""
        if not self.is_range:
            return np.array(self.values, dtype=float)
        return np.linspace(self.lo, self.hi, self.n)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map stratified uniform numbers ``u`` in [0, 1) to values: linearly onto a range, onto
        the list's entries in equal shares."""
        if self.is_range:
            return self.lo + u * (self.hi - self.lo)
        vals = np.array(self.values, dtype=float)
        return vals[np.minimum((u * vals.size).astype(int), vals.size - 1)]

    def as_json(self) -> dict:
        if self.is_range:
            out = {"from": self.lo, "to": self.hi}
            return out if self.n is None else {**out, "n": self.n}
        return {"values": list(self.values)}


@dataclass(frozen=True)
class SweepSpec:
    """A setup sweep.

    Parameters
    ----------
    car : the base car: ``"seed"``, ``"tum-racecar"`` or a car TOML file (``mphub car --show seed``).
    tracks : circuit names (``mphub tracks``), ``"default"`` or track CSV files.
    step_m : collocation step in m (``ocp.STEP_RANGE_M``).
    vary : the varied car fields by name: a list of values, or a range ``"LO:HI:N"`` (``N`` values
        from ``LO`` to ``HI``; ``"LO:HI"`` for Latin-hypercube sampling), or :class:`Varied`.
    sampling : ``"grid"`` (every combination) or ``"lhs"`` (``samples`` Latin-hypercube points).
    samples : number of Latin-hypercube points. seed : its random seed.
    max_iter : IPOPT's iteration limit of each point.
    source : the sweep file the spec was read from (relative paths are relative to its folder).
    """

    car: str = "seed"
    tracks: tuple = ("default",)
    step_m: float = 3.0
    vary: dict = field(default_factory=dict)
    sampling: str = "grid"
    samples: int | None = None
    seed: int = 0
    max_iter: int = 3000
    source: str | None = None

    def where(self, key: str) -> str:
        """Where a key of the spec is written (``FILE:LINE``, or the option's name)."""
        if self.source is None:
            return {"tracks": "--track", "car": "--car", "step_m": "--step", "samples": "--samples",
                    "seed": "--seed", "max_iter": "--max-iter"}.get(key, f"--vary {key}" if key in self.vary else key)
        from mphub_sym.params import toml_key_line   # the car files' line finder: one for every TOML input
        try:
            text = Path(self.source).read_text(encoding="utf-8-sig")
        except OSError:
            return self.source
        line = toml_key_line(text, key)
        return f"{self.source}:{line}" if line else self.source

    def as_json(self) -> dict:
        """The spec as plain data (``sweep.json``)."""
        return {"car": self.car, "tracks": list(self.tracks), "step_m": float(self.step_m),
                "vary": {k: _varied(k, v, self).as_json() for k, v in self.vary.items()},
                "sampling": self.sampling, "samples": self.samples, "seed": int(self.seed),
                "max_iter": int(self.max_iter), "source": self.source}


@dataclass(frozen=True)
class SweepPoint:
    """One lap of the sweep: ``index`` in the plan, ``track`` (name), the varied ``values``, the
    full ``car`` (``CarParams``), the ``folder`` of its result relative to the output folder, the
    ``key`` that identifies that result (car, track geometry, step, solver), its warm-start
    ``parent`` (the index of a neighbour on the same track, None for the cold-started root) and
    ``depth`` in that tree."""

    index: int
    track: str
    values: dict
    car: object
    folder: str
    key: str
    parent: int | None
    depth: int


@dataclass(frozen=True)
class SweepPlan:
    """A checked spec: the ``points``, the loaded ``tracks`` by name, the base ``car`` and its
    ``car_label`` / ``car_source``, the varied parameter ``names`` (CSV column order)."""

    spec: SweepSpec
    points: tuple
    tracks: dict
    car: object
    car_label: str
    car_source: str | None
    names: tuple

    def manifest(self) -> dict:
        """The ``sweep.json`` document: the spec, the base car and every point."""
        return {"schema": "mphub.sweep_manifest/1", "spec": self.spec.as_json(), "car": self.car_label,
                "car_file": self.car_source, "car_params": _json_numbers(self.car.as_dict()),
                "varied": list(self.names), "solver": SOLVER,
                "tracks": {n: {"length_m": float(t.length), "digest": track_digest(t)} for n, t in self.tracks.items()},
                "points": [{"index": p.index, "track": p.track, "values": p.values, "folder": p.folder,
                            "key": p.key, "warm_start_from": p.parent} for p in self.points]}


# ----------------------------------------------------------------------------- parsing
_RANGE = re.compile(r"^\s*([^:]+):([^:]+)(?::([^:]+))?\s*$")


def vary_from_text(text: str, option: str = "--vary") -> tuple[str, object]:
    """``NAME=LO:HI:N``, ``NAME=LO:HI`` or ``NAME=V1,V2,...`` (``--vary``) as ``(name, value)``
    where the value is a range string or a list of floats."""
    name, sep, rest = str(text).partition("=")
    name = name.strip()
    if not sep or not name or not rest.strip():
        raise SweepSpecError(f"{option} {text!r}: write NAME=LO:HI:N (a range) or NAME=V1,V2,... (a list)")
    if ":" in rest:
        return name, rest.strip()
    values = []
    for item in rest.split(","):
        values.append(_real(item, f"{option} {name}"))
    return name, values


def _real(item, where: str) -> float:
    if isinstance(item, bool):
        raise SweepSpecError(f"{where}: {item!r} is not a number")
    try:
        value = float(str(item).strip()) if isinstance(item, str) else float(item)
    except (TypeError, ValueError):
        raise SweepSpecError(f"{where}: {item!r} is not a number") from None
    if np.isnan(value):
        raise SweepSpecError(f"{where}: {item!r} is not a number")
    return value


def _varied(name: str, value, spec: SweepSpec) -> Varied:
    """One ``vary`` entry checked for its form (the values' ranges are checked by :func:`plan`)."""
    where = spec.where(name)
    if isinstance(value, Varied):
        return value
    if isinstance(value, str):
        m = _RANGE.match(value)
        if not m:
            raise SweepSpecError(f"{where}: {name} = {value!r}: a range is LO:HI:N (or LO:HI with sampling lhs)")
        lo, hi = _real(m.group(1), f"{where}: {name}"), _real(m.group(2), f"{where}: {name}")
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise SweepSpecError(f"{where}: {name} = {value!r}: a range needs finite ends")
        if hi <= lo:
            raise SweepSpecError(f"{where}: {name} = {value!r} is an empty range: LO must be below HI")
        n = None
        if m.group(3) is not None:
            try:
                n = int(m.group(3).strip(), 10)
            except ValueError:
                raise SweepSpecError(f"{where}: {name} = {value!r}: N must be a whole number") from None
            if n < 2:
                raise SweepSpecError(f"{where}: {name} = {value!r} is an empty range: N must be at least 2 "
                                     f"(a single value is written as a list, {name} = [{lo:g}])")
        return Varied(name, lo=lo, hi=hi, n=n)
    if isinstance(value, (list, tuple)):
        if not value:
            raise SweepSpecError(f"{where}: {name} = [] is an empty list of values")
        vals = tuple(_real(v, f"{where}: {name}") for v in value)
        if len(set(vals)) != len(vals):
            dup = next(v for v in vals if vals.count(v) > 1)
            raise SweepSpecError(f"{where}: {name} lists {dup:g} twice (each value makes its own points)")
        return Varied(name, values=vals)
    raise SweepSpecError(f"{where}: {name} must be a list of values or a range string \"LO:HI:N\", got {value!r}")


def read_spec_file(path) -> SweepSpec:
    """A :class:`SweepSpec` from a TOML sweep file (keys :data:`SPEC_KEYS`, the varied parameters
    in a ``[vary]`` table); every error names the file and line. Relative car and track paths are
    relative to the file's folder."""
    from mphub_sym.params import read_toml_file
    path = Path(path)
    try:
        data, _ = read_toml_file(path, "sweep file")
    except ValueError as exc:
        raise SweepSpecError(str(exc)) from None
    return spec_from_dict(data, source=str(path.resolve()))


def spec_from_dict(data: dict, source: str | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from the keys of a sweep file (unknown keys refused)."""
    probe = SweepSpec(source=source)
    for key in data:
        if key not in SPEC_KEYS:
            close = difflib.get_close_matches(key, SPEC_KEYS, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise SweepSpecError(f"{probe.where(key)}: unknown key {key!r}{hint}; a sweep file has "
                                 f"{', '.join(SPEC_KEYS)}")
    base = Path(source).parent if source else None

    def local(p: str) -> str:
        if base is None or not isinstance(p, str) or Path(p).is_absolute():
            return p
        if p.endswith((".toml", ".csv")) or "/" in p:
            return str(base / p)
        return p

    car = data.get("car", "seed")
    if not isinstance(car, str):
        raise SweepSpecError(f"{probe.where('car')}: car must be a car name or a .toml file, got {car!r}")
    tracks = data.get("tracks", ["default"])
    if isinstance(tracks, str) or not isinstance(tracks, list) or not all(isinstance(t, str) for t in tracks):
        raise SweepSpecError(f"{probe.where('tracks')}: tracks must be a list of circuit names or CSV files, "
                             f"e.g. tracks = [\"handling_track\"]")
    vary = data.get("vary", {})
    if not isinstance(vary, dict):
        raise SweepSpecError(f"{probe.where('vary')}: vary must be a table, e.g. [vary] m = \"1200:1500:4\"")
    kw = {}
    for key, kind in (("step_m", float), ("samples", int), ("seed", int), ("max_iter", int)):
        if key in data:
            v = data[key]
            ok = (not isinstance(v, bool)) and (isinstance(v, (int, float)) if kind is float else isinstance(v, int))
            if not ok:
                raise SweepSpecError(f"{probe.where(key)}: {key} must be {'a number' if kind is float else 'a whole number'}, "
                                     f"got {v!r}")
            kw[key] = v
    if "sampling" in data:
        kw["sampling"] = data["sampling"]
    return SweepSpec(car=local(car), tracks=tuple(local(t) for t in tracks), vary=dict(vary), source=source, **kw)


# ----------------------------------------------------------------------------- points
def latin_hypercube(n: int, d: int, seed: int) -> np.ndarray:
    """``n`` Latin-hypercube samples in ``[0, 1)^d`` (McKay, Beckman & Conover 1979): in every
    dimension each of the ``n`` equal strata holds exactly one sample, placed uniformly inside it,
    the strata paired at random across dimensions. Reproducible for a ``seed``."""
    rng = np.random.default_rng(seed)
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def _samples(varied: list[Varied], spec: SweepSpec) -> tuple[np.ndarray, np.ndarray]:
    """The varied values (points x parameters) and each point's coordinates for the neighbour
    search (grid indices, or the unit-cube sample scaled to a unit spacing)."""
    d = len(varied)
    if d == 0:
        return np.zeros((1, 0)), np.zeros((1, 0))
    if spec.sampling == "grid":
        axes = [v.grid_values() for v in varied]
        idx = np.array(np.meshgrid(*[np.arange(a.size) for a in axes], indexing="ij")).reshape(d, -1).T
        values = np.column_stack([axes[j][idx[:, j]] for j in range(d)])
        return values, idx.astype(float)
    u = latin_hypercube(spec.samples, d, spec.seed)
    values = np.column_stack([v.from_unit(u[:, j]) for j, v in enumerate(varied)])
    return values, u * spec.samples ** (1.0 / d)


def warm_start_tree(coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's warm-start parent and its depth, from the points' coordinates (one row each).

    The root (parent -1) is the point nearest to the centroid; every other point starts from a
    neighbour on the cheapest path to the root when a hop costs its squared length (so paths take
    short hops: on a grid, to an adjacent point), ties going to the shallower path (more points
    can run at once). Dijkstra's algorithm on the complete graph, O(n^2).
    """
    n = coords.shape[0]
    parent = np.full(n, -1)
    depth = np.zeros(n, dtype=int)
    if n == 0:
        return parent, depth
    centre = coords.mean(axis=0)
    root = int(np.argmin(((coords - centre) ** 2).sum(axis=1)))
    cost = np.full(n, np.inf)
    cost[root] = 0.0
    done = np.zeros(n, dtype=bool)
    for _ in range(n):
        open_ = np.flatnonzero(~done)
        best = open_[np.lexsort((depth[open_], cost[open_]))[0]]
        done[best] = True
        hop = ((coords - coords[best]) ** 2).sum(axis=1)
        new = cost[best] + hop
        tol = 1e-9 * max(1.0, cost[best])
        better = ~done & ((new < cost - tol) | ((np.abs(new - cost) <= tol) & (depth[best] + 1 < depth)))
        cost[better] = new[better]
        parent[better] = best
        depth[better] = depth[best] + 1
    return parent, depth


def track_digest(track) -> str:
    """SHA-256 (hex, 16 digits) of a track's centre line and widths: the same name with other
    geometry is another track."""
    h = hashlib.sha256()
    for a in (track.x, track.y, track.w_right, track.w_left):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def _json_numbers(d: dict) -> dict:
    return {k: (v if np.isfinite(v) else ("inf" if v > 0 else "-inf")) for k, v in d.items()}


def point_key(car, track, step_m: float, max_iter: int) -> str:
    """What identifies a point's result: the whole car, the track's geometry, the step, the solver."""
    doc = {"car": _json_numbers(car.as_dict()), "track": track_digest(track), "step_m": float(step_m),
           "solver": {**SOLVER, "max_iter": int(max_iter)}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]


def slug(text: str) -> str:
    """``text`` as one part of a file name: every character but letters, digits and ``._+=-``
    replaced by ``_`` (``"_"`` for an empty text). The points' folders on disk are named so."""
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", text) or "_"


def _point_name(names, row) -> str:
    if not names:
        return "base"
    return "_".join(f"{n}={v:.10g}" for n, v in zip(names, row))


# ----------------------------------------------------------------------------- the plan
def _load_car(spec: SweepSpec):
    from mphub_sym.params import CAR_NAMES, car_by_name, named_car
    text = spec.car
    if named_car(text):
        return car_by_name(text), named_car(text), None
    p = Path(text)
    if not p.is_file():
        raise SweepSpecError(f"{spec.where('car')}: car {text!r} is neither one of {', '.join(CAR_NAMES)} "
                             f"nor a .toml file")
    try:
        return car_by_name(text), p.stem, str(p.resolve())
    except ValueError as exc:
        raise SweepSpecError(f"{spec.where('car')}: {exc}") from None


def _load_tracks(spec: SweepSpec) -> dict:
    from ...formats.circuits import load_track
    if not spec.tracks:
        raise SweepSpecError(f"{spec.where('tracks')}: no track: name at least one")
    tracks = {}
    for name in spec.tracks:
        try:
            tr = load_track(name)
        except (OSError, ValueError) as exc:
            raise SweepSpecError(f"{spec.where('tracks')}: {exc}") from None
        if tr.name in tracks:
            raise SweepSpecError(f"{spec.where('tracks')}: two tracks are called {tr.name!r} "
                                 f"({name!r} and an earlier one): each track's points need their own folder")
        tracks[tr.name] = tr
    return tracks


def _check_scalars(spec: SweepSpec) -> None:
    if spec.sampling not in SAMPLINGS:
        raise SweepSpecError(f"{spec.where('sampling')}: sampling must be one of {', '.join(SAMPLINGS)}, "
                             f"got {spec.sampling!r}")
    if spec.sampling == "lhs":
        if isinstance(spec.samples, bool) or not isinstance(spec.samples, (int, np.integer)) or spec.samples < 1:
            raise SweepSpecError(f"{spec.where('samples')}: Latin-hypercube sampling needs samples, a whole number "
                                 f">= 1, got {spec.samples!r}")
        if not spec.vary:
            raise SweepSpecError(f"{spec.where('samples')}: Latin-hypercube sampling needs at least one varied parameter")
    elif spec.samples is not None:
        raise SweepSpecError(f"{spec.where('samples')}: samples is for Latin-hypercube sampling (sampling = \"lhs\"); "
                             f"a grid has every combination of the values")
    if isinstance(spec.seed, bool) or not isinstance(spec.seed, (int, np.integer)) or spec.seed < 0:
        raise SweepSpecError(f"{spec.where('seed')}: the seed must be a whole number >= 0, got {spec.seed!r}")


def _check_varied(varied: list[Varied], spec: SweepSpec, car) -> None:
    from mphub_sym.params import CarParams
    names = CarParams.names()
    for v in varied:
        if v.name not in names:
            close = difflib.get_close_matches(v.name, names, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise SweepSpecError(f"{spec.where(v.name)}: unknown car parameter {v.name!r}{hint}; "
                                 f"mphub car --show seed lists them")
        if spec.sampling == "grid" and v.is_range and v.n is None:
            raise SweepSpecError(f"{spec.where(v.name)}: {v.name} = {v.lo:g}:{v.hi:g} needs the number of values "
                                 f"for a grid: {v.lo:g}:{v.hi:g}:N")
        if spec.sampling == "lhs" and v.is_range and v.n is not None:
            raise SweepSpecError(f"{spec.where(v.name)}: with Latin-hypercube sampling a range is LO:HI "
                                 f"({v.lo:g}:{v.hi:g}); the number of points is samples")
        # the ends of a range (and every listed value) in the field's physical range
        probe = np.array([v.lo, v.hi]) if v.is_range else np.array(v.values)
        P = np.tile(car.vector()[:, None], (1, probe.size))
        P[names.index(v.name)] = probe
        try:
            CarParams.check_vectors(P)
        except ValueError as exc:
            raise SweepSpecError(f"{spec.where(v.name)}: {_without_column(str(exc))}") from None


def point_count(varied: list[Varied], spec: SweepSpec) -> int:
    """The number of points of a spec whose entries are checked (:func:`_check_varied`),
    counted without making them: the grid's combinations (the product of the numbers of values)
    or the samples, times the tracks (Latin-hypercube draws of listed values that repeat are
    solved once, so a sweep may have fewer)."""
    if spec.sampling == "lhs":
        per_track = int(spec.samples)
    else:
        per_track = math.prod(len(v.values) if not v.is_range else int(v.n) for v in varied)
    return per_track * len(spec.tracks)


def _check_count(varied: list[Varied], spec: SweepSpec) -> None:
    """:class:`SweepSpecError` for a spec of more than :data:`MAX_POINTS` points."""
    n = point_count(varied, spec)
    if n <= MAX_POINTS:
        return
    tracks = len(spec.tracks)
    on = f" on {tracks} tracks" if tracks > 1 else ""
    if spec.sampling == "lhs":
        where, what = spec.where("samples"), f"{int(spec.samples):,} samples{on}"
    else:
        sizes = [(len(v.values) if not v.is_range else int(v.n), v.name) for v in varied]
        where = spec.where(max(sizes, key=lambda t: t[0])[1])
        what = " x ".join(f"{name} {size:,}" for size, name in sizes) + on
    raise SweepSpecError(f"{where}: the sweep has {n:,} points ({what}); at most {MAX_POINTS:,} points are "
                         f"solved in one sweep: vary fewer values, or split the sweep")


def _without_column(msg: str) -> str:
    return re.sub(r" \(column \d+\)", "", msg)


def plan(spec: SweepSpec) -> SweepPlan:
    """Check every input of ``spec`` and make its points (see the module docstring).

    Raises :class:`SweepSpecError` naming the key (file and line, or the option) on the first
    problem: an unknown key or parameter, a malformed or empty range, a value outside a field's
    physical range (``CarParams.check_vectors``, cross-field checks included), more than
    :data:`MAX_POINTS` points (counted before any is made), a step or car that
    ``ocp.check_lap_inputs`` refuses on a track, a bad sampling, no track.
    """
    from mphub_sym.params import CarParams

    from ...solver.lap import MAX_ITER, check_lap_inputs

    if not isinstance(spec, SweepSpec):
        raise TypeError(f"spec must be a SweepSpec, got {type(spec).__name__}")
    _check_scalars(spec)
    if isinstance(spec.max_iter, bool) or not isinstance(spec.max_iter, (int, np.integer)) \
            or not 0 <= spec.max_iter <= MAX_ITER:
        raise SweepSpecError(f"{spec.where('max_iter')}: max_iter must be a whole number from 0 to {MAX_ITER:,}, "
                             f"got {spec.max_iter!r}")
    if isinstance(spec.step_m, bool) or not isinstance(spec.step_m, (int, float, np.floating, np.integer)):
        raise SweepSpecError(f"{spec.where('step_m')}: the step must be a number of m, got {spec.step_m!r}")
    car, label, source = _load_car(spec)
    varied = [_varied(k, v, spec) for k, v in spec.vary.items()]
    _check_varied(varied, spec, car)
    _check_count(varied, spec)   # before anything of that size is made
    tracks = _load_tracks(spec)
    names = tuple(v.name for v in varied)
    values, coords = _samples(varied, spec)
    _, first = np.unique(values, axis=0, return_index=True)   # Latin-hypercube draws of listed values repeat
    keep = np.sort(first)
    values, coords = values[keep], coords[keep]
    P = np.tile(car.vector()[:, None], (1, values.shape[0]))
    for j, n in enumerate(names):
        P[CarParams.names().index(n)] = values[:, j]
    try:
        CarParams.check_vectors(P)
    except ValueError as exc:
        k = int(re.search(r"column (\d+)", str(exc)).group(1)) if "column" in str(exc) else 0
        at = ", ".join(f"{n} = {values[k, j]:g}" for j, n in enumerate(names))
        raise SweepSpecError(f"{spec.where(names[0] if names else 'car')}: the point {at}: "
                             f"{_without_column(str(exc))}") from None
    cars = [CarParams.from_vector(P[:, k]) for k in range(P.shape[1])]
    rows = [CarParams.names().index(n) for n in LAP_CHECK_FIELDS]
    parent, depth = warm_start_tree(coords)
    points = []
    for tname, tr in tracks.items():
        base = len(points)
        checked = set()
        for k, c in enumerate(cars):
            if tuple(P[rows, k]) not in checked:
                checked.add(tuple(P[rows, k]))
                try:
                    check_lap_inputs(tr, c, spec.step_m, spec.max_iter)
                except ValueError as exc:
                    at = ", ".join(f"{n} = {values[k, j]:g}" for j, n in enumerate(names)) or "the base car"
                    key = "step_m" if "step" in str(exc) else (names[0] if names else "car")
                    raise SweepSpecError(f"{spec.where(key)}: on {tname}, the point {at}: {exc}") from None
            points.append(SweepPoint(
                index=len(points), track=tname, values={n: float(values[k, j]) for j, n in enumerate(names)},
                car=c, folder=f"points/{slug(tname)}/{slug(_point_name(names, values[k]))}",
                key=point_key(c, tr, spec.step_m, spec.max_iter),
                parent=None if parent[k] < 0 else base + int(parent[k]), depth=int(depth[k])))
    folders = [p.folder for p in points]
    if len(set(folders)) != len(folders):   # values equal to 10 digits: number the folders
        points = [SweepPoint(**{**p.__dict__, "folder": f"{p.folder}-{p.index}"}) for p in points]
    return SweepPlan(spec=spec, points=tuple(points), tracks=tracks, car=car, car_label=label,
                     car_source=source, names=names)
