"""Fixtures of the depth tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import SR305

_DATA = Path("data") / "realsense-sr305-hand"


@pytest.fixture(scope="session")
def sr305_dir() -> Path:
    """The shared SR305 frames; also found from a worktree (/work/wt/NAME sits one level deeper
    than /work/main, so tests/conftest.py's REPO.parent / "shared" misses /work/shared)."""
    candidates = [SR305] + [p / "shared" / _DATA for p in Path(__file__).resolve().parents]
    for path in candidates:
        if path.is_dir():
            return path
    pytest.skip(f"shared real data not found at {SR305}")
