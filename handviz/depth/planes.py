"""Large supporting planes (a table top, a floor, a wall) in a coarse depth grid.

A hand or forearm lying on a table meets it without a depth jump, so the surfaces that
:mod:`handviz.depth.segmentation` splits at jumps merge them into one thick "body". Taking the
dominant planes out first, as real depth pipelines do, leaves the arm its own surface.

RANSAC, vectorised, on a sparse sub-grid of about 600 points: a fixed set of plane hypotheses,
each through three points far apart in the image (so a large plane, filling a fair share of the
image, yields many all-inlier triplets), all scored at once by the seen area within twice the
tolerance. The best one's large connected pieces (a plane slicing through curved things meets
them in thin stripes) are refitted by least squares, and kept only if it is much larger than a
hand: seen area, and extent in both directions within the plane, so that a palm, a flat hand or
a box never is one. Then the whole grid is compared with it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import ndimage as ndi

from handviz.depth.camera import Intrinsics

_CROSS = ndi.generate_binary_structure(2, 1)
_SQUARE = ndi.generate_binary_structure(2, 2)


@lru_cache(maxsize=8)
def _pattern(n_hypotheses: int, seed: int) -> np.ndarray:
    """The hypotheses' triplets, as fractions in [0, 1) (3, n): drawn once, the same for every
    frame (seeded; drawing them anew each frame costs more than all the rest)."""
    return np.random.default_rng(seed).random((3, n_hypotheses))


def _fit(pts: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """The least-squares plane (unit normal n, offset c: n . x = c) through points, and the
    points' standard deviations along the principal directions, smallest first."""
    centre = pts.mean(axis=0)
    q = pts - centre
    var, vecs = np.linalg.eigh(q.T @ q / len(q))
    normal = vecs[:, 0]
    return normal, float(normal @ centre), np.sqrt(np.maximum(var, 0.0))


def supporting_planes(
    d: np.ndarray,
    valid: np.ndarray,
    intr: Intrinsics,
    stride: int,
    tolerance_mm: float = 5.0,
    tolerance_mm_per_m2: float = 4.0,
    min_area_mm2: float = 100_000.0,
    min_extent_mm: float = 250.0,
    max_planes: int = 2,
    min_piece_share: float = 0.25,
    n_hypotheses: int = 64,
    seed: int = 0,
) -> np.ndarray:
    """The pixels of ``d`` (a coarse depth grid, every ``stride``-th pixel of an image with
    intrinsics ``intr``; ``valid`` its usable readings) that lie on a large plane.

    A pixel lies on a plane if its distance to it is within ``tolerance_mm`` plus
    ``tolerance_mm_per_m2`` times its depth in m squared (the sensor's noise grows so), and it
    is near one of the plane's connected pieces of at least ``min_piece_share`` times
    ``min_area_mm2``. A plane counts if those pieces' seen area exceeds ``min_area_mm2`` and
    they spread over at least ``min_extent_mm`` (twice the standard
    deviation) in both directions within the plane. Up to ``max_planes`` planes, largest
    first. Seeded: the same grid gives the same pixels.
    """
    out = np.zeros(d.shape, dtype=bool)
    h, w = d.shape
    # the sub-grid finds and fits the planes; the whole grid is only compared with them
    sub = max(int(np.sqrt(h * w / 600)), 1)
    sub_rows, sub_cols = np.nonzero(valid[sub // 2 :: sub, sub // 2 :: sub])
    k = len(sub_rows)
    if max_planes < 1 or k < 32:
        return out
    sub_shape = valid[sub // 2 :: sub, sub // 2 :: sub].shape
    x_per_z = (np.arange(w) * stride - intr.cx) / intr.fx
    y_per_z = (np.arange(h) * stride - intr.cy) / intr.fy
    rows, cols = sub_rows * sub + sub // 2, sub_cols * sub + sub // 2
    z = d[rows, cols].astype(np.float64)
    pts = np.stack([x_per_z[cols] * z, y_per_z[rows] * z, z], axis=1)
    area = z * z * (stride * stride * sub * sub / (intr.fx * intr.fy))  # each stands for sub^2
    tol = tolerance_mm + tolerance_mm_per_m2 * (z / 1000.0) ** 2
    # triplets: a point, one a little further in row order and one an eighth to a third of
    # the points further (rows of the image below): far apart in the image, but often on the
    # same plane when it fills a fair share of it
    fa, fb, fc = _pattern(n_hypotheses, seed)
    a = (fa * k).astype(np.intp)
    b = (a + k // 8 + (fb * (k // 3 - k // 8)).astype(np.intp)) % k
    c = (a + k // 32 + 1 + (fc * (k // 32)).astype(np.intp)) % k
    u, v = pts[b] - pts[a], pts[c] - pts[a]
    normal = u[:, [1, 2, 0]] * v[:, [2, 0, 1]] - u[:, [2, 0, 1]] * v[:, [1, 2, 0]]
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-9)[:, None]
    offset = np.einsum("ij,ij->i", normal, pts[a])
    # each hypothesis' points within twice the tolerance (a triplet's noise tilts its plane);
    # the next plane is the best hypothesis among the points no plane has taken yet
    near = (np.abs(pts @ normal.T - offset) <= 2 * tol[:, None]).astype(np.float64)
    weight = area.copy()
    grid_tol = None
    found = 0
    for _ in range(2 * max_planes):  # a rejected plane leaves room for one more try
        best = int(np.argmax(weight @ near))
        n, off = normal[best], float(offset[best])
        inl = (weight > 0) & (np.abs(pts @ n - off) <= 2 * tol)
        if area[inl].sum() < min_area_mm2:
            break  # the largest plane left is too small: so is every other
        weight[inl] = 0.0
        img = np.zeros(sub_shape, dtype=bool)
        img[sub_rows[inl], sub_cols[inl]] = True
        pieces, n_pieces = ndi.label(img, structure=_CROSS)
        at = pieces[sub_rows, sub_cols]
        sizes = np.bincount(at, weights=area * inl, minlength=n_pieces + 1)
        # its large pieces: the table left and right of an arm lying across it (a plane
        # slicing through curved things meets them in thin stripes, which are no surface)
        large = sizes >= min_piece_share * min_area_mm2
        large[0] = False
        if sizes[large].sum() < min_area_mm2:
            continue
        n, off, spread = _fit(pts[large[at]])  # least squares on them
        if 2 * spread[1] < min_extent_mm:
            continue  # large, but a strip: no table, floor or wall
        if grid_tol is None:
            grid_tol = np.float32(tolerance_mm) + np.float32(tolerance_mm_per_m2 * 1e-6) * d * d
        along = np.add.outer((n[1] * y_per_z).astype(np.float32), n[0] * x_per_z + n[2])
        # on the whole grid: within the tolerance, and within a sub-grid cell of the pieces
        cells = ndi.binary_dilation(large[pieces], structure=_SQUARE)
        cells = cells[np.minimum(np.arange(h) // sub, sub_shape[0] - 1)[:, None],
                      np.minimum(np.arange(w) // sub, sub_shape[1] - 1)]  # fmt: skip
        out |= valid & cells & (np.abs(along * d - np.float32(off)) <= grid_tol)
        found += 1
        if found == max_planes:
            break
    return out
