"""Shared fixtures of the test suite."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


# Property tests are derandomised (the same examples on every run), so the suite never fails at
# random; `--hypothesis-profile explore` draws new examples when looking for bugs on purpose.
settings.register_profile("default", derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", derandomize=False, deadline=None, max_examples=500)
settings.load_profile("default")
