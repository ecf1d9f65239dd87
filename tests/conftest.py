"""Shared fixtures and helpers: the model, random poses inside the ranges, the shared real data,
a free port, waiting for a condition."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from handviz import HandModel
from handviz.model.parameters import LOWER, UPPER
from tests.support.serve import free_port  # noqa: F401 (the tests import it from here)

REPO = Path(__file__).resolve().parents[1]


def _find_shared() -> Path:
    """The workspace's shared/ folder: $HANDVIZ_SHARED, else the nearest `shared` beside an
    ancestor of the repository (CI clones next to it; worktrees sit a level deeper)."""
    if os.environ.get("HANDVIZ_SHARED"):
        return Path(os.environ["HANDVIZ_SHARED"])
    for parent in REPO.parents:
        if (parent / "shared" / "data").is_dir():
            return parent / "shared"
    return REPO.parent / "shared"


SHARED = _find_shared()
SR305 = SHARED / "data" / "realsense-sr305-hand"


def random_poses(n: int, seed: int = 0, position_range: float = 300.0) -> np.ndarray:
    """n poses drawn uniformly inside the documented ranges (positions within +-position_range)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -position_range)
    hi = np.where(np.isfinite(UPPER), UPPER, position_range)
    return rng.uniform(lo, hi, size=(n, 21))


def wait_until(pred: Callable[[], object], timeout: float = 10.0, step: float = 0.02) -> bool:
    """Poll ``pred`` until it is true or ``timeout`` s pass; its last answer as a bool."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


@pytest.fixture(scope="session")
def model() -> HandModel:
    return HandModel()


@pytest.fixture(scope="session")
def sr305_dir() -> Path:
    if not SR305.is_dir():
        pytest.skip(f"shared real data not found at {SR305}")
    return SR305
