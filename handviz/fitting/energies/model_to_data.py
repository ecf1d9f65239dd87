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

import numpy as np

from handviz.fitting.energies.robust import huber
from handviz.fitting.kinematics import ModelData, PoseBatch, Rows, moments
from handviz.fitting.observation import ImageEvidence

#: spacing of the surface samples (mm)
_SPACING = 11.0


def surface_samples(data: ModelData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local points (S, 3), outward normals (S, 3) and primitive index (S,) of surface samples.

    Cylinders: rings around the side, and the cap at the tip end (+z) of distal phalanges; boxes:
    a grid on every face but the ones where fingers or the wrist attach. Cached per model.
    """
    if "surface_samples" not in data.cache:
        data.cache["surface_samples"] = _surface_samples(data)
    return data.cache["surface_samples"]


def _surface_samples(data: ModelData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
                    nu = max(int(round(ext[u] / _SPACING)), 1)
                    nw = max(int(round(ext[w] / _SPACING)), 1)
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
            along = max(int(round(height / _SPACING)), 2)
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
        weight: float = 0.5,
        margin_mm: float = 4.0,
        huber_mm: float = 10.0,
        stride: int = 1,
        hidden_mm: float = 25.0,
    ):
        self.image = image
        self.hidden_mm = hidden_mm
        local, normals, primitive = surface_samples(data)
        # a coarser sampling (every stride-th sample of each primitive) for the global search
        keep = np.concatenate(
            [np.flatnonzero(primitive == k)[::stride] for k in np.unique(primitive)]
        )
        self.local, self.normals, self.primitive = local[keep], normals[keep], primitive[keep]
        self.segment = data.primitives.segment[self.primitive]
        self.margin = margin_mm
        self.huber_mm = huber_mm
        self.scale = np.sqrt(weight / len(self.local))
        self._segments2 = np.concatenate([self.segment, self.segment])
        # samples grouped by primitive, padded to one length: one small matmul per primitive
        counts = np.bincount(self.primitive, minlength=len(data.primitives.names))
        width = counts.max()
        slot = (
            np.arange(len(self.primitive))
            - np.concatenate([[0], np.cumsum(counts)[:-1]])[self.primitive]
        )
        padded = np.zeros((len(counts), 4, width))
        padded_n = np.zeros((len(counts), 3, width))
        padded[self.primitive, :3, slot] = self.local
        padded[self.primitive, 3, slot] = 1.0
        padded_n[self.primitive, :, slot] = self.normals
        self._padded, self._padded_n = padded, padded_n
        self._flat = self.primitive * width + slot  # where each sample sits in (K * width)

    def posed_samples(self, batch: PoseBatch) -> tuple[np.ndarray, np.ndarray]:
        """World sample points and normals (M, S, 3)."""
        tf = batch.transforms[:, :, :3, :]  # (M, K, 3, 4)
        m = tf.shape[0]
        pts = np.swapaxes(tf @ self._padded, 2, 3).reshape(m, -1, 3)[:, self._flat]
        nrm = np.swapaxes(tf[..., :3] @ self._padded_n, 2, 3).reshape(m, -1, 3)[:, self._flat]
        return pts, nrm

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        img = self.image
        pts, nrm = self.posed_samples(batch)
        facing = (nrm * pts).sum(-1) < 0.0  # the camera is the world origin
        u, v, z_cam = img.project(pts)
        h, w = img.mask.shape
        col = np.clip(np.floor(u).astype(int), 0, w - 1)
        row = np.clip(np.floor(v).astype(int), 0, h - 1)
        inside_crop = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        on_hand = img.mask[row, col] & inside_crop
        off = facing & ~on_hand
        if img.scene is not None:
            seen = img.scene[row, col]
            off &= ~(inside_crop & (seen > 0) & (seen < z_cam + self.hidden_mm))
        # the nearest hand pixel's centre, in full-image pixels, as a ray direction
        a = (img.nearest[1, row, col] + img.u0 - img.cx) / img.fx
        b = (img.nearest[0, row, col] + img.v0 - img.cy) / img.fy
        x_cam, y_cam = pts[..., 0], -pts[..., 1]
        observed = img.depth[row, col]
        limit = observed - self.margin
        in_front = facing & on_hand & (observed > 0) & (z_cam < limit)
        # a sample is off the silhouette, or in front of the surface, or neither: two rows each
        r_first = np.where(off, x_cam - a * z_cam, np.where(in_front, z_cam - limit, 0.0))
        r_second = np.where(off, y_cam - b * z_cam, 0.0)
        r, slope = huber(np.concatenate([r_first, r_second], axis=1), self.huber_mm)
        if not jacobian:
            return Rows(r * self.scale)
        # derivatives with respect to the world point (camera = (x, -y, -z) of the world)
        offf, front = off.astype(float), in_front.astype(float)
        m, n = off.shape
        directions = np.zeros((m, 2 * n, 3))
        directions[:, :n, 0] = offf
        directions[:, :n, 2] = a * offf - front
        directions[:, n:, 1] = -offf
        directions[:, n:, 2] = b * offf
        q = moments(np.concatenate([pts, pts], axis=1), directions)
        q *= (slope * self.scale)[..., None]
        return Rows(r * self.scale, q, self._segments2)
