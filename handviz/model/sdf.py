"""Exact signed distances of the observation model's primitives, vectorised.

In its own frame a capped cylinder is centred on the origin with its axis along z (flat caps at
z = +-height/2), a box is centred on the origin with edges along the axes (the conventions of
:class:`handviz.model.geometry.Primitive` and of trimesh). Distances are negative inside.
Each function also returns the unit gradient of the distance (the outward normal of the nearest
surface point, seen from the query point), which fitting needs for its Jacobians.

:class:`PrimitiveSet` stacks a model's primitives so that many points are measured against all
of them, for many poses at once, without a Python loop over primitives.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from handviz.model.geometry import SEGMENT_NAMES, Primitive

_TINY = 1e-12


def box_distance(p: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """Signed distance only (no gradient) of local points (..., 3) to a box; see :func:`box_sdf`."""
    q = np.abs(p) - 0.5 * np.asarray(extents)
    outside = np.maximum(q, 0.0)
    return np.sqrt((outside * outside).sum(-1)) + np.minimum(q.max(-1), 0.0)


def cylinder_distance(
    p: np.ndarray, radius: np.ndarray | float, height: np.ndarray | float
) -> np.ndarray:
    """Signed distance only of local points to a capped cylinder; see :func:`cylinder_sdf`."""
    d_rad = np.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2) - radius
    d_ax = np.abs(p[..., 2]) - 0.5 * np.asarray(height)
    o_rad = np.maximum(d_rad, 0.0)
    o_ax = np.maximum(d_ax, 0.0)
    return np.sqrt(o_rad * o_rad + o_ax * o_ax) + np.minimum(np.maximum(d_rad, d_ax), 0.0)


def box_sdf(p: np.ndarray, extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (...,) and unit gradient (..., 3) of local points ``p`` (..., 3) to a box.

    ``extents`` (3,) or broadcastable to ``p``: the edge lengths.
    """
    sign = np.where(p < 0.0, -1.0, 1.0)
    q = np.abs(p) - 0.5 * np.asarray(extents)
    outside = np.maximum(q, 0.0)
    d_out = np.sqrt((outside * outside).sum(-1))
    q_max = q.max(-1)
    inside = q_max < 0.0
    d = np.where(inside, q_max, d_out)
    # outside: the direction from the nearest surface point; inside: the nearest face's normal
    grad = outside / np.maximum(d_out, _TINY)[..., None]
    face = np.argmax(q, axis=-1)[..., None]
    inside_grad = (np.arange(3) == face).astype(float)
    grad = np.where(inside[..., None], inside_grad, grad) * sign
    return d, grad


def cylinder_sdf(
    p: np.ndarray, radius: np.ndarray | float, height: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (...,) and unit gradient (..., 3) of local points to a capped cylinder.

    The axis is z, the caps flat at z = +-height/2; ``radius`` and ``height`` broadcast to
    ``p[..., 0]``.
    """
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    rho = np.sqrt(x * x + y * y)
    d_rad = rho - radius
    d_ax = np.abs(z) - 0.5 * np.asarray(height)
    o_rad = np.maximum(d_rad, 0.0)
    o_ax = np.maximum(d_ax, 0.0)
    d_out = np.sqrt(o_rad * o_rad + o_ax * o_ax)
    inside = (d_rad < 0.0) & (d_ax < 0.0)
    d = np.where(inside, np.maximum(d_rad, d_ax), d_out)
    # radial unit vector; on the axis itself any radial direction will do
    on_axis = rho < _TINY
    inv_rho = 1.0 / np.where(on_axis, 1.0, rho)
    ux = np.where(on_axis, 1.0, x * inv_rho)
    uy = np.where(on_axis, 0.0, y * inv_rho)
    sz = np.where(z < 0.0, -1.0, 1.0)
    inv_out = 1.0 / np.maximum(d_out, _TINY)
    w_rad = np.where(inside, (d_rad >= d_ax).astype(float), o_rad * inv_out)
    w_ax = np.where(inside, (d_rad < d_ax).astype(float), o_ax * inv_out)
    grad = np.stack([w_rad * ux, w_rad * uy, w_ax * sz], axis=-1)
    return d, grad


@dataclass(frozen=True)
class PrimitiveSet:
    """A model's primitives stacked: the boxes first, then the cylinders (the model's order)."""

    names: tuple[str, ...]
    #: (K,) index into SEGMENT_NAMES of the segment carrying each primitive
    segment: np.ndarray
    #: (K, 4, 4) rest transforms (primitive frame -> segment rest coordinates)
    rest: np.ndarray
    box: np.ndarray  # (K,) bool
    #: (K, 3) box extents; cylinders: (radius, height, 0)
    dims: np.ndarray

    @classmethod
    def from_primitives(cls, primitives: Sequence[Primitive]) -> PrimitiveSet:
        order = sorted(range(len(primitives)), key=lambda i: primitives[i].kind != "box")
        prims = [primitives[i] for i in order]
        dims = np.zeros((len(prims), 3))
        for k, p in enumerate(prims):
            dims[k, : len(p.dimensions)] = p.dimensions
        return cls(
            names=tuple(p.name for p in prims),
            segment=np.array([SEGMENT_NAMES.index(p.segment) for p in prims]),
            rest=np.stack([p.rest_transform for p in prims]),
            box=np.array([p.kind == "box" for p in prims]),
            dims=dims,
        )

    @property
    def n_boxes(self) -> int:
        return int(self.box.sum())

    def world_transforms(self, frames: np.ndarray) -> np.ndarray:
        """Posed primitive frames (..., K, 4, 4) from segment frames (..., 15, 4, 4)."""
        return frames[..., self.segment, :, :] @ self.rest

    def local_points(self, points: np.ndarray, transforms: np.ndarray) -> np.ndarray:
        """Points (..., P, 3) in every primitive's frame: (..., P, K, 3).

        ``transforms`` (..., K, 4, 4) are the posed primitive frames.
        """
        rot = transforms[..., :3, :3]  # (..., K, 3, 3)
        trans = transforms[..., :3, 3]  # (..., K, 3)
        # R^T (p - t) for each primitive, written as row vectors: (p - t) R
        diff = points[..., :, None, :] - trans[..., None, :, :]  # (..., P, K, 3)
        # a batched matmul over primitives (K before P) is several times faster than einsum
        return np.swapaxes(np.swapaxes(diff, -2, -3) @ rot, -2, -3)

    def nearest(
        self, points: np.ndarray, transforms: np.ndarray, normals: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """For world points (P, 3) and M posed models (M, K, 4, 4): the signed distance (M, P)
        to the nearest primitive, its index (M, P) and, with ``normals``, that primitive's
        world unit gradient (M, P, 3). Compiled (:mod:`handviz.model.sdf_kernels`)."""
        from handviz.model.sdf_kernels import nearest_loop

        pts = np.ascontiguousarray(points, dtype=float)
        tf = np.ascontiguousarray(transforms, dtype=float)
        m, p = tf.shape[0], pts.shape[0]
        d = np.empty((m, p))
        k = np.empty((m, p), dtype=np.intp)
        g = np.empty((m, p, 3) if normals else (0, 0, 3))
        nearest_loop(pts, tf, self.dims, self.box, d, k, g, normals)
        return d, k, (g if normals else None)

    def signed_distances(
        self, points: np.ndarray, transforms: np.ndarray, gradient: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Distances (..., P, K) of world points to every posed primitive, and optionally the
        unit gradients (..., P, K, 3) in world coordinates."""
        local = self.local_points(points, transforms)
        nb = self.n_boxes
        d_box, g_box = box_sdf(local[..., :nb, :], self.dims[:nb])
        d_cyl, g_cyl = cylinder_sdf(local[..., nb:, :], self.dims[nb:, 0], self.dims[nb:, 1])
        d = np.concatenate([d_box, d_cyl], axis=-1)
        if not gradient:
            return d, None
        g_local = np.concatenate([g_box, g_cyl], axis=-2)
        g_world = np.einsum("...kij,...pkj->...pki", transforms[..., :3, :3], g_local)
        return d, g_world


def signed_distance(
    points: np.ndarray, primitives: Sequence[Primitive], frames: np.ndarray
) -> np.ndarray:
    """Signed distance (P,) of world points to the union of the posed primitives.

    ``frames`` (15, 4, 4): the segment frames of one pose (``HandModel.forward(t).frame_array``).
    Outside the union this is exact; inside it is the deepest primitive's (negative) distance.
    """
    prims = PrimitiveSet.from_primitives(primitives)
    d, _ = prims.signed_distances(np.asarray(points, float), prims.world_transforms(frames))
    return d.min(axis=-1)
