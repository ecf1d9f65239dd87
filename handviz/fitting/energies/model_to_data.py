"""Model-to-data: the model must not stand where the sensor saw empty space or a surface behind.

Fixed samples on the primitives' surfaces are posed, and those facing the camera are projected
into the segmented depth image (:class:`~handviz.fitting.observation.ImageEvidence`):

- a sample outside the hand's silhouette is pulled, in the image plane, towards the nearest hand
  pixel: residuals ``X - (u* - cx) Z / fx`` and ``Y - (v* - cy) Z / fy``, the offset in mm at the
  sample's depth (htrack's silhouette term, with the distance transform's nearest pixel u*, v*);
- a sample on the silhouette but nearer to the camera than the observed surface, by more than a
  margin, stands in space the sensor saw empty: residual ``Z - (Z_observed - margin)``.

A sample behind the observed surface is hidden by it, which is allowed. So is a sample off the
silhouette where the whole frame (``ImageEvidence.scene``) shows a surface less than
``hidden_mm`` behind it or in front of it: the sensor did not see empty space there, but the
forearm, a palm the segmentation cut short, or something in front of the hand. Both residuals go
through a Huber loss so that far-off starts of the global search do not swamp the data term.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handviz.fitting.knobs import Knobs
from handviz.fitting.rows import Rows
from handviz.model.jacobians import ModelData, PoseBatch

if TYPE_CHECKING:
    from handviz.fitting.observation import ImageEvidence


@dataclass(frozen=True)
class ModelToDataSettings(Knobs):
    """The model-to-data term."""

    #: weight against data-to-model (each is a mean over its samples)
    weight: float = 0.5
    #: a model surface in front of the observed one by more than this is in free space (mm)
    free_space_margin_mm: float = 4.0
    #: Huber threshold of both residuals (mm)
    huber_mm: float = 10.0
    #: off the silhouette, a surface of the whole frame less than this behind a sample hides it
    #: (mm)
    hidden_mm: float = 25.0
    #: spacing of the surface samples (mm)
    spacing_mm: float = 11.0

    def check(self) -> None:
        if self.spacing_mm <= 0:
            self.fail("spacing_mm", f"must be positive, got {self.spacing_mm}")


def surface_samples(
    data: ModelData, spacing_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local points (S, 3), outward normals (S, 3) and primitive index (S,) of surface samples
    about ``spacing_mm`` apart.

    Cylinders: rings around the side, and the cap at the tip end (+z) of distal phalanges; boxes:
    a grid on every face but the ones where fingers or the wrist attach. Cached per model.
    """
    key = ("surface_samples", spacing_mm)
    if key not in data.cache:
        data.cache[key] = _surface_samples(data, spacing_mm)
    return data.cache[key]


def _surface_samples(data: ModelData, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    prims = data.primitives
    pts, nrm, idx = [], [], []
    for k, name in enumerate(prims.names):
        if prims.box[k]:
            ext = prims.dims[k]
            for axis in range(3):
                for side in (-1.0, 1.0):
                    if axis == 1:
                        continue  # the wrist end and the finger end are covered by neighbours
                    u, w = [a for a in range(3) if a != axis]
                    nu = max(int(round(ext[u] / spacing)), 1)
                    nw = max(int(round(ext[w] / spacing)), 1)
                    gu = ((np.arange(nu) + 0.5) / nu - 0.5) * ext[u]
                    gw = ((np.arange(nw) + 0.5) / nw - 0.5) * ext[w]
                    grid = np.zeros((nu * nw, 3))
                    grid[:, u] = np.repeat(gu, nw)
                    grid[:, w] = np.tile(gw, nu)
                    grid[:, axis] = side * ext[axis] / 2
                    n = np.zeros(3)
                    n[axis] = side
                    pts.append(grid)
                    nrm.append(np.broadcast_to(n, grid.shape))
                    idx.append(np.full(len(grid), k))
        else:
            radius, height = prims.dims[k, :2]
            around = 8
            along = max(int(round(height / spacing)), 2)
            phi = 2 * np.pi * np.arange(around) / around
            z = ((np.arange(along) + 0.5) / along - 0.5) * height
            ring = np.stack([np.cos(phi), np.sin(phi), np.zeros(around)], axis=-1)
            side = np.repeat(ring[None], along, axis=0)
            p = side * radius
            p[..., 2] = z[:, None]
            pts.append(p.reshape(-1, 3))
            nrm.append(side.reshape(-1, 3))
            idx.append(np.full(around * along, k))
            if name.endswith("distal"):
                cap = np.concatenate([[[0.0, 0.0]], 0.6 * radius * ring[::2, :2]])
                cap = np.concatenate([cap, np.full((len(cap), 1), height / 2)], axis=1)
                pts.append(cap)
                nrm.append(np.broadcast_to([0.0, 0.0, 1.0], cap.shape))
                idx.append(np.full(len(cap), k))
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(idx)


class ModelToData:
    """sum_s huber(r_s) / S over the camera-facing surface samples."""

    name = "model_to_data"

    def __init__(
        self,
        data: ModelData,
        image: ImageEvidence,
        settings: ModelToDataSettings | None = None,
        stride: int = 1,
    ):
        s = settings or ModelToDataSettings()
        self.image = image
        self.hidden_mm = s.hidden_mm
        local, normals, primitive = surface_samples(data, s.spacing_mm)
        # a coarser sampling (every stride-th sample of each primitive) for the global search
        keep = np.concatenate(
            [np.flatnonzero(primitive == k)[::stride] for k in np.unique(primitive)]
        )
        self.local, self.normals, self.primitive = local[keep], normals[keep], primitive[keep]
        self.segment = data.primitives.segment[self.primitive]
        self.margin = s.free_space_margin_mm
        self.huber_mm = s.huber_mm
        self.scale = np.sqrt(s.weight / len(self.local))
        self._segments2 = np.concatenate([self.segment, self.segment])
        # what the compiled loop reads
        self._local = np.ascontiguousarray(self.local, dtype=float)
        self._normals = np.ascontiguousarray(self.normals, dtype=float)
        self._camera = np.array([image.fx, image.fy, image.cx, image.cy, image.u0, image.v0], float)
        self._scene = np.zeros((0, 0)) if image.scene is None else image.scene

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        """Compiled: :func:`handviz.fitting.kernels.model_to_data_loop`."""
        from handviz.fitting.kernels import model_to_data_loop

        img = self.image
        m, n = batch.size, len(self.local)
        r = np.empty((m, 2 * n))
        q = np.empty((m, 2 * n, 6) if jacobian else (0, 0, 6))
        model_to_data_loop(
            np.ascontiguousarray(batch.transforms),
            self._local,
            self._normals,
            self.primitive,
            self._camera,
            img.mask,
            img.nearest,
            img.depth,
            self._scene,
            self.margin,
            self.hidden_mm,
            self.huber_mm,
            float(self.scale),
            r,
            q,
            jacobian,
        )
        return Rows(r, q, self._segments2) if jacobian else Rows(r)
