"""Smoothed centre lines kept in the user cache, found again by content.

Fitting the periodic spline of a surveyed centre line needs ``scipy.interpolate`` (about 0.6 s to
import) and the fit itself (0.1 s on berlin_2018); the result, the :class:`~ocp.formats.track.Track`'s
sampled arrays, depends only on the points, the widths, the options and the code that fits them.
:func:`key` is the SHA-256 of all of these (the source of :mod:`ocp.formats.track` and SciPy's
version included, so a changed fit never reuses an old line), and :func:`find` / :func:`store` keep
the arrays as ``<cache>/tracks/<key>.npz`` (``mphub_sym.c_build``'s cache folder,
``$MPHUB_CACHE_DIR`` and so on), written atomically. A file that cannot be read is ignored (the
fit runs again and replaces it); a cache folder that cannot be written only costs the fit.
"""
from __future__ import annotations

import hashlib
import io
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

from mphub_sym.atomic import atomic_write_bytes
from mphub_sym.c_build import cache_dir, make_private_folder

__all__ = ["FIELDS", "cache_folder", "key", "find", "store"]

FIELDS = ("s", "x", "y", "heading", "curvature", "w_right", "w_left", "length")
"""The arrays of a fitted track (``length`` a 0-d array)."""


def cache_folder() -> Path:
    """``tracks`` in the user cache folder (not created here)."""
    return cache_dir() / "tracks"


@lru_cache(maxsize=1)
def _code_digest() -> bytes:
    h = hashlib.sha256((Path(__file__).parent / "track.py").read_bytes())
    h.update(metadata.version("scipy").encode())
    return h.digest()


def key(arrays, options) -> str:
    """The cache key (hex SHA-256) of a fit of the float ``arrays`` (points and widths, exactly as
    given) with ``options`` (a tuple of floats and bools)."""
    h = hashlib.sha256(_code_digest())
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr(tuple(options)).encode())
    return h.hexdigest()


def find(name: str) -> dict | None:
    """The stored arrays (:data:`FIELDS`) of ``name`` (a :func:`key`), or None."""
    path = cache_folder() / f"{name}.npz"
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {f: np.array(data[f]) for f in FIELDS}
    except (OSError, KeyError, ValueError, EOFError):
        return None
    sizes = {out[f].size for f in FIELDS if f != "length"}
    if len(sizes) != 1 or out["length"].shape != () or not all(np.all(np.isfinite(v)) for v in out.values()):
        return None
    return out


def store(name: str, arrays: dict) -> None:
    """Keep ``arrays`` (:data:`FIELDS`) under ``name``; an unwritable cache is skipped."""
    buf = io.BytesIO()
    np.savez(buf, **{f: np.asarray(arrays[f], dtype=float) for f in FIELDS})
    try:
        make_private_folder(cache_folder())
        atomic_write_bytes(cache_folder() / f"{name}.npz", buf.getvalue())
    except OSError:
        pass
