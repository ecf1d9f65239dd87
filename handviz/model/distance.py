"""Signed distance from points to the posed observation model (negative inside).

Exact for each primitive in its own frame (a flat-capped cylinder along z, a box), then the
minimum over the 16 primitives: the distance to the union's surface outside the model, and a
lower bound on the depth inside it where primitives overlap. Vectorised over points and
primitives.
"""

from __future__ import annotations

import numpy as np

from handviz.model.geometry import SEGMENT_NAMES, Primitive


def primitive_transforms(primitives: list[Primitive], frames: np.ndarray) -> np.ndarray:
    """World transforms (P, 4, 4) of posed primitives from segment frames (15, 4, 4)."""
    seg = np.array([SEGMENT_NAMES.index(p.segment) for p in primitives])
    rest = np.stack([p.rest_transform for p in primitives])
    return frames[seg] @ rest


def signed_distances(
    points: np.ndarray, primitives: list[Primitive], frames: np.ndarray
) -> np.ndarray:
    """Signed distance (P, N) of N world points (mm) to each of P posed primitives."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    tf = primitive_transforms(primitives, frames)
    rot, trans = tf[:, :3, :3], tf[:, :3, 3]
    # points in each primitive's frame: R^T (p - t)
    local = np.einsum("pji,pnj->pni", rot, pts[None] - trans[:, None])
    out = np.empty((len(primitives), len(pts)))
    for k, prim in enumerate(primitives):
        q = local[k]
        if prim.kind == "cylinder":
            radius, height = prim.dimensions
            d = np.stack([np.hypot(q[:, 0], q[:, 1]) - radius, np.abs(q[:, 2]) - height / 2], 1)
        else:
            d = np.abs(q) - np.asarray(prim.dimensions) / 2
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
        inside = np.minimum(d.max(axis=1), 0.0)
        out[k] = outside + inside
    return out


def surface_distance(
    points: np.ndarray, primitives: list[Primitive], frames: np.ndarray
) -> np.ndarray:
    """Signed distance (N,) of world points to the posed model: the minimum over primitives."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    return signed_distances(pts, primitives, frames).min(axis=0)
