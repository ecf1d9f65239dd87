"""Small synthetic recordings for the annotation tests: each test gets its own copy (its
annotations are written beside it)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from handviz.depth.frames import DepthFrame
from handviz.depth.recordings import save_recording
from handviz.depth.segmentation import segment_hand
from handviz.depth.synthetic import synthesize

N_FRAMES = 8
#: the frame of ``damaged_npz`` whose fingers the sensor sees through (a wall where they were)
DAMAGED = 3


def _hide_fingers(depth: np.ndarray, intrinsics) -> np.ndarray:
    """The frame with the upper part of the hand replaced by the wall's depth: a fit there
    puts its fingers where the sensor sees through, and its verdict is doubtful."""
    out = depth.copy()
    seg = segment_hand(DepthFrame(depth.astype(np.float32), intrinsics))
    vv, uu = np.nonzero(seg.mask)
    top = vv < np.percentile(vv, 45)
    out[vv[top], uu[top]] = 1800
    return out


@pytest.fixture(scope="session")
def recordings_dir(tmp_path_factory) -> Path:
    """``fist.npz``: 8 frames of open_to_fist with Kinect noise and its theta; ``damaged.npz``:
    the same with frame DAMAGED's fingers hidden."""
    folder = tmp_path_factory.mktemp("annotated")
    rec = synthesize("open_to_fist", n_frames=N_FRAMES, seed=3, noise=True)
    save_recording(folder / "fist.npz", **rec)
    depth = rec["depth"].copy()
    depth[DAMAGED] = _hide_fingers(depth[DAMAGED], rec["intrinsics"])
    save_recording(folder / "damaged.npz", **{**rec, "depth": depth})
    return folder


@pytest.fixture
def fist_npz(recordings_dir, tmp_path) -> Path:
    return Path(shutil.copy(recordings_dir / "fist.npz", tmp_path / "fist.npz"))


@pytest.fixture
def damaged_npz(recordings_dir, tmp_path) -> Path:
    return Path(shutil.copy(recordings_dir / "damaged.npz", tmp_path / "damaged.npz"))
