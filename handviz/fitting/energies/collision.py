"""Finger-finger collision: phalanges of neighbouring fingers must not pass through each other.

Each phalanx is taken as the capsule around its cylinder's axis. For every pair of phalanges of
neighbouring fingers (thumb-index, index-middle, middle-ring, ring-little) the residual is the
depth by which the capsules overlap beyond a small margin, zero when they do not. Its derivative
moves the two closest axis points apart along the line between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.fitting.knobs import Knobs
from handviz.fitting.rows import Rows
from handviz.model.jacobians import ModelData, PoseBatch, jacobian_rows
from handviz.model.parameters import N_PARAMETERS

_NEIGHBOURS = (("T", "I"), ("I", "M"), ("M", "R"), ("R", "L"))


def collision_pairs(data: ModelData) -> np.ndarray:
    """(Q, 2) indices into the model's primitives of phalanges of neighbouring fingers."""
    if "collision_pairs" in data.cache:
        return data.cache["collision_pairs"]
    names = data.primitives.names
    pairs = []
    for a, b in _NEIGHBOURS:
        for i, n in enumerate(names):
            for j, o in enumerate(names):
                if n.startswith(f"{a}_") and o.startswith(f"{b}_"):
                    pairs.append((i, j))
    data.cache["collision_pairs"] = np.array(pairs)
    return data.cache["collision_pairs"]


def closest_points(p0, p1, q0, q1):
    """Closest points of segments p0-p1 and q0-q1, batched over leading axes (..., 3)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    denom = np.maximum(a * e - b * b, 1e-12)
    s = np.clip((b * f - c * e) / denom, 0.0, 1.0)
    t = np.clip((b * s + f) / e, 0.0, 1.0)
    s = np.clip((b * t - c) / a, 0.0, 1.0)  # again, for the clamped t
    return p0 + d1 * s[..., None], q0 + d2 * t[..., None]


@dataclass(frozen=True)
class CollisionSettings(Knobs):
    """The finger-finger collision term."""

    #: weight against data-to-model
    weight: float = 0.2
    #: the overlap of two capsules allowed before the term acts (mm)
    margin_mm: float = 1.0


class Collision:
    name = "collision"

    def __init__(self, data: ModelData, settings: CollisionSettings | None = None):
        s = settings or CollisionSettings()
        self.pairs = collision_pairs(data)
        prims = data.primitives
        self.radius = prims.dims[:, 0]
        self.half = prims.dims[:, 1] / 2
        self.reach = self.radius[self.pairs].sum(-1) - s.margin_mm  # (Q,)
        self.segments = prims.segment[self.pairs]  # (Q, 2)
        self.root = np.sqrt(s.weight)

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        tf = batch.transforms  # (M, K, 4, 4): the axis is local z
        axis, centre = tf[..., :3, 2], tf[..., :3, 3]
        ends0 = centre - axis * self.half[:, None]
        ends1 = centre + axis * self.half[:, None]
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        c1, c2 = closest_points(ends0[:, i], ends1[:, i], ends0[:, j], ends1[:, j])
        gap = c1 - c2
        dist = np.sqrt((gap * gap).sum(-1))
        overlap = np.maximum(self.reach - dist, 0.0)
        r = overlap * self.root
        if not jacobian:
            return Rows(r)
        if not r.any():  # the usual case: no overlap, a zero Jacobian
            return Rows(r, direct=np.zeros((1, 1, N_PARAMETERS)))
        n = gap / np.maximum(dist, 1e-9)[..., None]
        active = (overlap > 0)[..., None]
        n = np.where(active, n, 0.0)
        # overlap = reach - |c1 - c2|: moving c1 along n or c2 against n lowers it. A row spans
        # two segments, so it is formed directly (there are few pairs).
        rows = jacobian_rows(batch.tables, self.segments[:, 1], c2, n)
        rows -= jacobian_rows(batch.tables, self.segments[:, 0], c1, n)
        return Rows(r, direct=rows * self.root)
