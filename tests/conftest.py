"""Shared fixtures of the test suite."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_TRACKS = REPO.parent / "shared" / "tracks"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_tracks() -> Path:
    """The reference circuits in ../shared/tracks (read-only data, never copied into the project)."""
    if not SHARED_TRACKS.is_dir():
        raise FileNotFoundError(f"reference tracks not found at {SHARED_TRACKS}")
    return SHARED_TRACKS
