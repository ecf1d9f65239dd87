"""Data-to-model: every observed point's signed distance to the nearest primitive surface.

Points beyond the wrist (a stub of forearm that segmentation kept) can be left out.

The distance is the exact one of capped cylinders and boxes in their local frames
(:mod:`handviz.model.sdf`), the minimum over the 16 primitives, under a Huber loss. Its
derivative for a pose parameter is minus the surface normal dotted with the velocity the
parameter gives the primitive at the point (a rigid motion moves the distance by -n . v).
"""

from __future__ import annotations

import numpy as np

from handviz.fitting.energies.robust import huber
from handviz.fitting.kinematics import PoseBatch, Rows, moments
from handviz.model.sdf import box_distance, box_sdf, cylinder_distance, cylinder_sdf


def local_points(points: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """(M, K, P, 3): points (P, 3) in each of the K posed primitive frames of M poses."""
    rot = transforms[:, :, :3, :3]
    trans = transforms[:, :, None, :3, 3]
    # R^T (p - t) as row vectors is (p - t) R, one matmul per primitive and pose
    return (points[None, None] - trans) @ rot


def distances(batch: PoseBatch, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances (M, K, P) to every primitive, the nearest primitive (M, P), the local points."""
    prims = batch.data.primitives
    nb = prims.n_boxes
    local = local_points(points, batch.transforms)
    d = np.empty(local.shape[:3])
    d[:, :nb] = box_distance(local[:, :nb], prims.dims[:nb, None, :])
    d[:, nb:] = cylinder_distance(local[:, nb:], prims.dims[nb:, 0, None], prims.dims[nb:, 1, None])
    return d, np.argmin(d, axis=1), local


def nearest_distance(batch: PoseBatch, points: np.ndarray) -> np.ndarray:
    """(M, P) signed distance of each point to the posed model (the union of the primitives)."""
    d, _, _ = distances(batch, points)
    return d.min(axis=1)


def beyond_wrist(batch: PoseBatch, points: np.ndarray, cut_mm: float) -> np.ndarray:
    """(M, P) bool: points more than ``cut_mm`` beyond the wrist, along the hand's axis.

    The model ends at the wrist; a segmented hand often brings a stub of forearm along, which
    would drag the palm towards it. Such points are left out of data-to-model.
    """
    palm = batch.frames[:, 0]
    along = ((points[None] - palm[:, None, :3, 3]) * palm[:, None, :3, 1]).sum(-1)
    return along < -cut_mm


#: what a point beyond the wrist costs: as much as a point this far from the model (mm)
FOREARM_COST_MM = 12.0


class DataToModel:
    """sum_i huber(d_i) / P over the points of the frame's subset."""

    name = "data_to_model"

    def __init__(
        self,
        points: np.ndarray,
        huber_mm: float = 4.0,
        weight: float = 1.0,
        wrist_cut_mm: float | None = None,
        candidates: int | None = None,
    ):
        self.points = np.asarray(points, dtype=float)
        self.huber_mm = huber_mm
        self.scale = np.sqrt(weight / len(self.points))
        self.wrist_cut_mm = wrist_cut_mm
        self._forearm_residual = float(huber(np.array(FOREARM_COST_MM), huber_mm)[0])
        #: for one pose at a time (tracking): after the first evaluation only each point's
        #: ``candidates`` nearest primitives there are measured (a frame's poses stay close)
        self.candidates = candidates
        self._candidates: np.ndarray | None = None

    def _nearest(self, batch: PoseBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance (M, P) to the nearest primitive, its index (M, P), the local point."""
        if self.candidates and batch.size == 1 and self._candidates is not None:
            return self._nearest_of_candidates(batch)
        d_all, nearest, local = distances(batch, self.points)
        m, p = nearest.shape
        mi, pi = np.arange(m)[:, None], np.arange(p)[None, :]
        if self.candidates and batch.size == 1:
            k = min(self.candidates, d_all.shape[1])
            self._candidates = np.argpartition(d_all[0], k - 1, axis=0)[:k].T  # (P, k)
        return d_all[mi, nearest, pi], nearest, local[mi, nearest, pi]

    def _nearest_of_candidates(self, batch: PoseBatch):
        prims = batch.data.primitives
        cand = self._candidates  # (P, k)
        tf = batch.transforms[0, cand]  # (P, k, 4, 4)
        local = ((self.points[:, None, None, :] - tf[..., None, :3, 3]) @ tf[..., :3, :3])[
            ..., 0, :
        ]
        dims = prims.dims[cand]
        d = np.where(
            prims.box[cand],
            box_distance(local, dims),
            cylinder_distance(local, dims[..., 0], dims[..., 1]),
        )
        best = np.argmin(d, axis=1)
        rows = np.arange(len(cand))
        return d[rows, best][None], cand[rows, best][None], local[rows, best][None]

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        d, nearest, loc = self._nearest(batch)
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
        prims = batch.data.primitives
        # the gradient at the nearest primitive only: both formulas on (M, P), then pick
        dims = prims.dims[nearest]  # (M, P, 3)
        _, g_box = box_sdf(loc, dims)
        _, g_cyl = cylinder_sdf(loc, dims[..., 0], dims[..., 1])
        g_local = np.where(prims.box[nearest][..., None], g_box, g_cyl)
        mi = np.arange(batch.size)[:, None]
        rot = batch.transforms[mi, nearest, :3, :3]  # (M, P, 3, 3)
        normal = (rot @ g_local[..., None])[..., 0]
        # d(distance) = -normal . velocity of the primitive at the point
        q = moments(np.broadcast_to(self.points, normal.shape), normal)
        q *= (-slope * self.scale)[..., None]
        return Rows(r * self.scale, q, prims.segment[nearest])
