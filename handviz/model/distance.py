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
    """Signed distance (P, N) of N world points (mm) to each of P posed primitives.

    Computed in float32 for float32 points (twice as fast; plenty for colouring), else float64.
    """
    pts = np.asarray(points).reshape(-1, 3)
    dtype = np.float32 if pts.dtype == np.float32 else np.float64
    pts = pts.astype(dtype, copy=False)
    tf = primitive_transforms(primitives, frames).astype(dtype)
    rot, trans = tf[:, :3, :3], tf[:, :3, 3]
    # points in each primitive's frame: R^T (p - t), as rows (p - t) @ R (batched BLAS)
    local = (pts[None] - trans[:, None]) @ rot
    out = np.empty((len(primitives), len(pts)), dtype)
    cyl = np.array([p.kind == "cylinder" for p in primitives])
    if cyl.any():
        q = local[cyl]
        dims = np.array([p.dimensions for p in primitives if p.kind == "cylinder"], dtype)
        radial = np.hypot(q[..., 0], q[..., 1]) - dims[:, 0, None]
        axial = np.abs(q[..., 2]) - dims[:, 1, None] / 2
        outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
        out[cyl] = outside + np.minimum(np.maximum(radial, axial), 0.0)
    if (~cyl).any():
        half = np.array([p.dimensions for p in primitives if p.kind != "cylinder"], dtype) / 2
        d = np.abs(local[~cyl]) - half[:, None, :]
        outside = np.sqrt((np.maximum(d, 0.0) ** 2).sum(axis=2))
        out[~cyl] = outside + np.minimum(d.max(axis=2), 0.0)
    return out


def surface_distance(
    points: np.ndarray, primitives: list[Primitive], frames: np.ndarray
) -> np.ndarray:
    """Signed distance (N,) of world points to the posed model: the minimum over primitives."""
    pts = np.asarray(points).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    return signed_distances(pts, primitives, frames).min(axis=0)
