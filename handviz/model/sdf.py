"""Exact signed distances of the observation model's primitives.

In its own frame a capped cylinder is centred on the origin with its axis along z (flat caps at
z = +-height/2), a box is centred on the origin with edges along the axes (the conventions of
:class:`handviz.model.geometry.Primitive` and of trimesh). Distances are negative inside. With
the distance comes its unit gradient (the outward normal of the nearest surface point, seen from
the query point), which fitting needs for its Jacobians.

:class:`PrimitiveSet` stacks a model's primitives so that many points are measured against all
of them, for many poses at once; the formulas are compiled (:mod:`handviz.model.sdf_kernels`),
their only implementation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from handviz.model.geometry import SEGMENT_NAMES, Primitive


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


def signed_distance(
    points: np.ndarray, primitives: Sequence[Primitive], frames: np.ndarray
) -> np.ndarray:
    """Signed distance (P,) of world points to the union of the posed primitives.

    ``frames`` (15, 4, 4): the segment frames of one pose (``HandModel.forward(t).frame_array``).
    Outside the union this is exact; inside it is the deepest primitive's (negative) distance.
    """
    prims = PrimitiveSet.from_primitives(primitives)
    transforms = prims.world_transforms(np.asarray(frames, float)[None])
    return prims.nearest(np.asarray(points, float).reshape(-1, 3), transforms)[0][0]
