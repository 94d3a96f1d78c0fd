"""Racing lines already solved, kept in the user cache and found again by content.

A converged line is stored under a key made of what determines it: the track's centre line and
widths, the car's parameters, the step, and a digest of the source of the model and the
transcription (so a changed model never reuses an old line). ``mphub demo`` reuses a line for the
same track and car whatever its ``--out``; a line that did not converge is never stored.
Files are written atomically (``mphub_sym.atomic``) in ``<cache>/lines`` (``mphub_sym.c_build``'s
cache folder, ``$MPHUB_CACHE_DIR`` and so on).
"""
from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from mphub_sym.atomic import atomic_write_text
from mphub_sym.c_build import cache_dir, make_private_folder

from ..formats.racing_line import RacingLineError, load_racing_line

__all__ = ["cache_folder", "line_key", "find", "store"]

_MODEL_SOURCES = ("mphub_sym/car.py", "mphub_sym/tyre.py", "mphub_sym/aero.py", "mphub_sym/params.py",
                  "mphub_sym/powertrain.py",
                  "mphub_sym/registry.py", "mphub_sym/integrate.py", "ocp/solver/problem.py", "ocp/solver/transcription.py",
                  "ocp/solver/lap.py", "ocp/formats/track.py", "ocp/formats/racing_line.py")


def cache_folder() -> Path:
    """``lines`` in the user cache folder (not created here)."""
    return cache_dir() / "lines"


@lru_cache(maxsize=1)
def _model_digest() -> str:
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for rel in _MODEL_SOURCES:
        h.update((root / rel).read_bytes())
    return h.hexdigest()


def line_key(track, car, step_m: float) -> str:
    """The cache key (hex SHA-256) of the lap of ``car`` on ``track`` at ``step_m``."""
    h = hashlib.sha256(_model_digest().encode())
    for a in (track.x, track.y, track.w_right, track.w_left):
        h.update(np.round(np.asarray(a, float), 6).tobytes())
    h.update(np.asarray(car.vector(), float).tobytes())
    h.update(repr(float(step_m)).encode())
    return h.hexdigest()


def find(key: str) -> dict | None:
    """The stored converged line of ``key`` (a validated ``racing_line.json`` document), or None."""
    path = cache_folder() / f"{key}.json"
    if not path.is_file():
        return None
    try:
        doc = load_racing_line(path)
    except (RacingLineError, OSError):
        return None
    return doc


def store(key: str, doc: dict) -> Path:
    """Keep the converged line ``doc`` under ``key``; returns its path."""
    folder = cache_folder()
    make_private_folder(folder)
    return atomic_write_text(folder / f"{key}.json", json.dumps(doc))
