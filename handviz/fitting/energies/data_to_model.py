"""Data-to-model: every observed point's signed distance to the nearest primitive surface.

Points beyond the wrist (a stub of forearm that segmentation kept) can be left out.

The distance is the exact one of capped cylinders and boxes in their local frames
(:mod:`handviz.model.sdf`, compiled in :mod:`handviz.model.sdf_kernels`), the minimum over the
16 primitives, under a Huber loss. Its
derivative for a pose parameter is minus the surface normal dotted with the velocity the
parameter gives the primitive at the point (a rigid motion moves the distance by -n . v).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.fitting.energies.robust import huber
from handviz.fitting.knobs import Knobs
from handviz.fitting.rows import Rows
from handviz.model.jacobians import PoseBatch, moments


def nearest_distance(batch: PoseBatch, points: np.ndarray) -> np.ndarray:
    """(M, P) signed distance of each point to the posed model (the union of the primitives)."""
    return batch.data.primitives.nearest(points, batch.transforms)[0]


def beyond_wrist(batch: PoseBatch, points: np.ndarray, cut_mm: float) -> np.ndarray:
    """(M, P) bool: points more than ``cut_mm`` beyond the wrist, along the hand's axis.

    The model ends at the wrist; a segmented hand often brings a stub of forearm along, which
    would drag the palm towards it. Such points are left out of data-to-model.
    """
    palm = batch.frames[:, 0]
    along = ((points[None] - palm[:, None, :3, 3]) * palm[:, None, :3, 1]).sum(-1)
    return along < -cut_mm


@dataclass(frozen=True)
class DataToModelSettings(Knobs):
    """The data term: the unit the other terms' weights are relative to."""

    #: Huber threshold of the distance (mm)
    huber_mm: float = 4.0
    #: points farther than this beyond the wrist, along the hand, are forearm: the term and the
    #: reported residuals leave them out (mm; None keeps every point)
    wrist_cut_mm: float | None = 0.0
    #: what a point beyond the wrist costs: as much as a point this far from the model (mm)
    forearm_cost_mm: float = 12.0


class DataToModel:
    """sum_i huber(d_i) / P over the points of the frame's subset."""

    name = "data_to_model"

    def __init__(self, points: np.ndarray, settings: DataToModelSettings | None = None):
        s = settings or DataToModelSettings()
        self.points = np.ascontiguousarray(points, dtype=float)
        self.huber_mm = s.huber_mm
        self.scale = np.sqrt(1.0 / len(self.points))
        self.wrist_cut_mm = s.wrist_cut_mm
        self._forearm_residual = float(huber(np.array(s.forearm_cost_mm), s.huber_mm)[0])

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        prims = batch.data.primitives
        d, nearest, normal = prims.nearest(self.points, batch.transforms, normals=jacobian)
        r, slope = huber(d, self.huber_mm)
        if self.wrist_cut_mm is not None:
            # a point beyond the wrist costs as much as one this far from the model, whatever
            # the pose: the forearm does not drag the palm, and hiding a palm point behind the
            # wrist gains nothing
            forearm = beyond_wrist(batch, self.points, self.wrist_cut_mm)
            r = np.where(forearm, self._forearm_residual, r)
            slope = np.where(forearm, 0.0, slope)
        if not jacobian:
            return Rows(r * self.scale)
        # d(distance) = -normal . velocity of the nearest primitive at the point
        q = moments(np.broadcast_to(self.points, normal.shape), normal)
        q *= (-slope * self.scale)[..., None]
        return Rows(r * self.scale, q, prims.segment[nearest])
