"""Compiled nearest-surface queries: each point's signed distance to the posed model, the
primitive that gives it and that surface's outward normal, for M poses in one loop.

A box of edges e: with q = |p| - e / 2, the distance is |max(q, 0)| outside and max(q) inside.
A capped cylinder of radius r and height h along z: with d_rad = |p_xy| - r and
d_ax = |p_z| - h / 2, it is |max((d_rad, d_ax), 0)| outside and max(d_rad, d_ax) inside. The
gradient is the unit vector from the nearest surface point outside, the nearest face's normal
inside (the tests hold both to meshes of the primitives and to finite differences).
Compiled by numba because fitting asks this for hundreds of poses at a time: in NumPy every
point is measured against all 16 primitives through arrays of shape (M, 16, P, 3), a dozen
passes over memory, where one loop keeps a point in registers. Imported on first use, like
:mod:`handviz.model.fk_kernels`.
"""

from __future__ import annotations

import numba
import numpy as np

_TINY = 1e-12


@numba.njit(cache=True, inline="always")
def _box(px, py, pz, ex, ey, ez):
    """Signed distance and local unit gradient of a point to a box of edges ex, ey, ez."""
    qx, qy, qz = abs(px) - 0.5 * ex, abs(py) - 0.5 * ey, abs(pz) - 0.5 * ez
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    d_out = np.sqrt(ox * ox + oy * oy + oz * oz)
    q_max = max(qx, qy, qz)
    if q_max < 0.0:  # inside: the nearest face's normal (the first of equal ones)
        gx, gy, gz = 0.0, 0.0, 0.0
        if qx >= qy and qx >= qz:
            gx = 1.0
        elif qy >= qz:
            gy = 1.0
        else:
            gz = 1.0
        d = q_max
    else:
        inv = 1.0 / max(d_out, _TINY)
        gx, gy, gz = ox * inv, oy * inv, oz * inv
        d = d_out
    if px < 0.0:
        gx = -gx
    if py < 0.0:
        gy = -gy
    if pz < 0.0:
        gz = -gz
    return d, gx, gy, gz


@numba.njit(cache=True, inline="always")
def _cylinder(px, py, pz, radius, height):
    """Signed distance and local unit gradient of a point to a capped cylinder along z."""
    rho = np.sqrt(px * px + py * py)
    d_rad = rho - radius
    d_ax = abs(pz) - 0.5 * height
    o_rad, o_ax = max(d_rad, 0.0), max(d_ax, 0.0)
    d_out = np.sqrt(o_rad * o_rad + o_ax * o_ax)
    if rho < _TINY:  # on the axis any radial direction will do
        ux, uy = 1.0, 0.0
    else:
        ux, uy = px / rho, py / rho
    sz = -1.0 if pz < 0.0 else 1.0
    if d_rad < 0.0 and d_ax < 0.0:
        d = max(d_rad, d_ax)
        w_rad = 1.0 if d_rad >= d_ax else 0.0
        w_ax = 1.0 - w_rad
    else:
        d = d_out
        inv = 1.0 / max(d_out, _TINY)
        w_rad, w_ax = o_rad * inv, o_ax * inv
    return d, w_rad * ux, w_rad * uy, w_ax * sz


@numba.njit(cache=True, nogil=True)
def nearest_loop(
    points: np.ndarray,  # (P, 3) world
    transforms: np.ndarray,  # (M, K, 4, 4) posed primitive frames
    dims: np.ndarray,  # (K, 3) box extents, or (radius, height, 0)
    is_box: np.ndarray,  # (K,) bool
    distance: np.ndarray,  # out (M, P): signed distance to the nearest primitive
    nearest: np.ndarray,  # out (M, P): its index
    normal: np.ndarray,  # out (M, P, 3): its world unit gradient (if with_normal)
    with_normal: bool,
) -> None:
    n_poses, n_prims = transforms.shape[0], transforms.shape[1]
    for m in range(n_poses):
        tf = transforms[m]
        for i in range(points.shape[0]):
            wx, wy, wz = points[i, 0], points[i, 1], points[i, 2]
            best, best_k = np.inf, 0
            bx, by, bz = 0.0, 0.0, 0.0
            for k in range(n_prims):
                t = tf[k]
                dx, dy, dz = wx - t[0, 3], wy - t[1, 3], wz - t[2, 3]
                # R^T (p - t): the point in the primitive's frame
                lx = t[0, 0] * dx + t[1, 0] * dy + t[2, 0] * dz
                ly = t[0, 1] * dx + t[1, 1] * dy + t[2, 1] * dz
                lz = t[0, 2] * dx + t[1, 2] * dy + t[2, 2] * dz
                if is_box[k]:
                    d, gx, gy, gz = _box(lx, ly, lz, dims[k, 0], dims[k, 1], dims[k, 2])
                else:
                    d, gx, gy, gz = _cylinder(lx, ly, lz, dims[k, 0], dims[k, 1])
                if d < best:
                    best, best_k, bx, by, bz = d, k, gx, gy, gz
            distance[m, i] = best
            nearest[m, i] = best_k
            if with_normal:
                t = tf[best_k]
                normal[m, i, 0] = t[0, 0] * bx + t[0, 1] * by + t[0, 2] * bz
                normal[m, i, 1] = t[1, 0] * bx + t[1, 1] * by + t[1, 2] * bz
                normal[m, i, 2] = t[2, 0] * bx + t[2, 1] * by + t[2, 2] * bz
