"""Shared fixtures: the model, random poses inside the ranges, the shared real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handviz import HandModel
from handviz.model.parameters import LOWER, UPPER

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SR305 = SHARED / "data" / "realsense-sr305-hand"


def random_poses(n: int, seed: int = 0, position_range: float = 300.0) -> np.ndarray:
    """n poses drawn uniformly inside the documented ranges (positions within +-position_range)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -position_range)
    hi = np.where(np.isfinite(UPPER), UPPER, position_range)
    return rng.uniform(lo, hi, size=(n, 21))


@pytest.fixture(scope="session")
def model() -> HandModel:
    return HandModel()


@pytest.fixture(scope="session")
def sr305_dir() -> Path:
    if not SR305.is_dir():
        pytest.skip(f"shared real data not found at {SR305}")
    return SR305
