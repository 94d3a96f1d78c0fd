"""Shared fixtures of the test suite."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from ulp import bit_identical, ulp_error

REPO = Path(__file__).resolve().parents[1]
_BIT_IDENTITY: list[str] = []


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


# Property tests are derandomised (the same examples on every run), so the suite never fails at
# random; `--hypothesis-profile explore` draws new examples when looking for bugs on purpose.
settings.register_profile("default", derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", derandomize=False, deadline=None, max_examples=500)
settings.load_profile("default")


@pytest.fixture
def record_bit_identity(request, record_property):
    """``record(what, got, ref, axis=0)``: record (never assert) whether this machine's engine gave
    the reference's bits, and by how many ulp it differs (tests/ulp.py). The records go to the
    JUnit XML (``record_property``) and to a section at the end of pytest's output."""
    def record(what: str, got, ref, axis: int | None = 0) -> bool:
        same = bit_identical(got, ref)
        text = "bit-identical" if same else f"not bit-identical, {ulp_error(got, ref, axis):.3g} ulp"
        record_property(f"bit identity: {what}", text)
        _BIT_IDENTITY.append(f"{what}: {text} ({request.node.name})")
        return same
    return record


def pytest_terminal_summary(terminalreporter):
    if _BIT_IDENTITY:
        terminalreporter.section("cross-engine bit identity on this machine (recorded, not asserted)")
        for line in _BIT_IDENTITY:
            terminalreporter.write_line(line)
