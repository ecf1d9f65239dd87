"""One depth frame: its image in mm, the intrinsics it was taken with, when, and which."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.depth.camera import Intrinsics, backproject, downsample
from handviz.model.parameters import N_PARAMETERS


@dataclass
class DepthFrame:
    """A depth image in mm (0 = no reading) with its intrinsics, timestamp and index.

    ``theta`` is the ground-truth pose (21 values, the seed's order and units) when known, e.g.
    for synthetic frames; ``None`` otherwise.
    """

    depth: np.ndarray
    intrinsics: Intrinsics
    timestamp: float = 0.0
    index: int = 0
    theta: np.ndarray | None = None

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth)
        if depth.ndim != 2:
            raise ValueError(f"a depth image must be 2-D (H, W), got shape {depth.shape}")
        if depth.shape != self.intrinsics.shape:
            raise ValueError(
                f"depth image has shape {depth.shape} but the intrinsics are "
                f"{self.intrinsics.width}x{self.intrinsics.height} (shape {self.intrinsics.shape})"
            )
        if depth.dtype != np.float32:
            depth = depth.astype(np.float32)
        self.depth = depth
        if self.theta is not None:
            theta = np.asarray(self.theta, dtype=float)
            if theta.shape != (N_PARAMETERS,):
                raise ValueError(f"theta must have {N_PARAMETERS} values, got shape {theta.shape}")
            self.theta = theta
        self.timestamp = float(self.timestamp)
        self.index = int(self.index)

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a reading."""
        return self.depth > 0

    def points(self, mask: np.ndarray | None = None, max_points: int | None = None) -> np.ndarray:
        """World points (P, 3) mm of the pixels with a reading (inside ``mask`` if given).

        ``max_points`` keeps a uniform random subset (seeded by the frame index, so the same
        frame gives the same points).
        """
        pts = backproject(self.depth, self.intrinsics, mask)
        return downsample(pts, max_points, seed=self.index)
