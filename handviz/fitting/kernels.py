"""Compiled normal equations of moment-form residual rows (see
:meth:`handviz.fitting.rows.Rows.add_normal_equations` for the algebra).

Row i of the Jacobian is ``q_i @ T_s`` with T_s the (6, 21) table of its segment s, so
``J^T J = sum_s T_s^T (sum_i q_i q_i^T) T_s`` and ``J^T r = sum_s T_s^T (sum_i q_i r_i)``.
One loop gathers the 6 x 6 sums per pose and segment and multiplies them out; in NumPy the same
is a dozen array passes (27 products a row, a one-hot matmul, two batched products), which cost
more than the fitting's arithmetic. Imported on first use.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def normal_loop(
    q: np.ndarray,  # (M, R, 6) moment rows
    r: np.ndarray,  # (M, R) residuals
    segments: np.ndarray,  # (M, R) segment of each row
    tables: np.ndarray,  # (M, S, 6, 21) Jacobian tables
    hess: np.ndarray,  # out (M, 21, 21), added to
    grad: np.ndarray,  # out (M, 21), added to
) -> None:
    n_poses, n_rows = r.shape
    n_seg, n_par = tables.shape[1], tables.shape[3]
    c = np.empty((n_seg, 6, 6))
    b = np.empty((n_seg, 6))
    used = np.empty(n_seg, dtype=np.bool_)
    tc = np.empty((n_par, 6))
    for m in range(n_poses):
        c[:] = 0.0
        b[:] = 0.0
        used[:] = False
        for i in range(n_rows):
            qi = q[m, i]
            if (
                qi[0] == 0.0
                and qi[1] == 0.0
                and qi[2] == 0.0
                and qi[3] == 0.0
                and qi[4] == 0.0
                and qi[5] == 0.0
            ):
                continue  # an inactive sample adds nothing
            s = segments[m, i]
            used[s] = True
            ri = r[m, i]
            for a in range(6):
                b[s, a] += qi[a] * ri
                for e in range(a, 6):
                    c[s, a, e] += qi[a] * qi[e]
        for s in range(n_seg):
            if not used[s]:
                continue
            for a in range(6):
                for e in range(a):
                    c[s, a, e] = c[s, e, a]
            t = tables[m, s]
            # tc = T^T C (21 x 6), then hess += tc T, grad += T^T b
            for j in range(n_par):
                for e in range(6):
                    acc = 0.0
                    for a in range(6):
                        acc += t[a, j] * c[s, a, e]
                    tc[j, e] = acc
            for j in range(n_par):
                g = 0.0
                for a in range(6):
                    g += t[a, j] * b[s, a]
                grad[m, j] += g
                for k in range(j, n_par):
                    acc = 0.0
                    for e in range(6):
                        acc += tc[j, e] * t[e, k]
                    hess[m, j, k] += acc
        for j in range(n_par):
            for k in range(j):
                hess[m, j, k] = hess[m, k, j]


@numba.njit(cache=True, inline="always")
def _huber(r, delta):
    """The Huber-rescaled residual and its slope (handviz.fitting.energies.robust.huber)."""
    a = abs(r)
    if a <= delta:
        return r, 1.0
    root = np.sqrt(max(2.0 * delta * a - delta * delta, 1e-300))
    return (root if r > 0 else -root), delta / root


@numba.njit(cache=True, nogil=True)
def model_to_data_loop(
    transforms: np.ndarray,  # (M, K, 4, 4) posed primitive frames
    local: np.ndarray,  # (S, 3) surface samples in their primitive's frame
    normals: np.ndarray,  # (S, 3) their outward normals, same frame
    primitive: np.ndarray,  # (S,) which primitive carries each
    camera: np.ndarray,  # (6,) fx, fy, cx, cy, u0, v0 of the crop
    mask: np.ndarray,  # (h, w) bool hand pixels
    nearest: np.ndarray,  # (2, h, w) row, column of the nearest hand pixel
    depth: np.ndarray,  # (h, w) nearest observed hand surface, 0 where none
    scene: np.ndarray,  # (h, w) the whole frame's depth, or (0, 0)
    margin: float,
    hidden: float,
    delta: float,
    scale: float,
    r_out: np.ndarray,  # out (M, 2S) scaled residuals
    q_out: np.ndarray,  # out (M, 2S, 6) moment rows, or (0, 0, 6)
    with_jacobian: bool,
) -> None:
    """The two residuals of every camera-facing sample (see ModelToData), Huber-rescaled and
    scaled, with their moment rows ``[p x n, n]`` times the slope."""
    fx, fy, cx, cy, u0, v0 = camera[0], camera[1], camera[2], camera[3], camera[4], camera[5]
    h, w = mask.shape
    n = local.shape[0]
    has_scene = scene.shape[0] > 0
    for m in range(transforms.shape[0]):
        for s in range(n):
            t = transforms[m, primitive[s]]
            lx, ly, lz = local[s, 0], local[s, 1], local[s, 2]
            px = t[0, 0] * lx + t[0, 1] * ly + t[0, 2] * lz + t[0, 3]
            py = t[1, 0] * lx + t[1, 1] * ly + t[1, 2] * lz + t[1, 3]
            pz = t[2, 0] * lx + t[2, 1] * ly + t[2, 2] * lz + t[2, 3]
            nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
            wx = t[0, 0] * nx + t[0, 1] * ny + t[0, 2] * nz
            wy = t[1, 0] * nx + t[1, 1] * ny + t[1, 2] * nz
            wz = t[2, 0] * nx + t[2, 1] * ny + t[2, 2] * nz
            r1, r2 = 0.0, 0.0
            d1x, d1y, d1z, d2y, d2z = 0.0, 0.0, 0.0, 0.0, 0.0
            if wx * px + wy * py + wz * pz < 0.0:  # facing the camera at the world origin
                # pixel centres are integers in the image (u = fx X / Z + cx); in the crop they
                # are shifted by half a pixel, so that floor gives the pixel a point falls in
                z = max(-pz, 1e-3)
                u = fx * px / z + (cx + 0.5 - u0)
                v = fy * -py / z + (cy + 0.5 - v0)
                col = min(max(int(np.floor(u)), 0), w - 1)
                row = min(max(int(np.floor(v)), 0), h - 1)
                inside = u >= 0 and u < w and v >= 0 and v < h
                on_hand = inside and mask[row, col]
                off = not on_hand
                if off and has_scene and inside:
                    seen = scene[row, col]
                    if seen > 0 and seen < z + hidden:
                        off = False  # a surface the segmentation left out, or in front
                if off:
                    a = (nearest[1, row, col] + u0 - cx) / fx
                    b = (nearest[0, row, col] + v0 - cy) / fy
                    r1 = px - a * z
                    r2 = -py - b * z
                    d1x, d1z = 1.0, a
                    d2y, d2z = -1.0, b
                elif on_hand:
                    limit = depth[row, col] - margin
                    if depth[row, col] > 0 and z < limit:  # in space seen empty
                        r1 = z - limit
                        d1z = -1.0
            r1, k1 = _huber(r1, delta)
            r2, k2 = _huber(r2, delta)
            r_out[m, s] = r1 * scale
            r_out[m, n + s] = r2 * scale
            if with_jacobian:
                k1 *= scale
                k2 *= scale
                q = q_out[m, s]
                q[0] = (py * d1z - pz * d1y) * k1
                q[1] = (pz * d1x - px * d1z) * k1
                q[2] = (px * d1y - py * d1x) * k1
                q[3], q[4], q[5] = d1x * k1, d1y * k1, d1z * k1
                q = q_out[m, n + s]
                q[0] = (py * d2z - pz * d2y) * k2
                q[1] = (-px * d2z) * k2
                q[2] = (px * d2y) * k2
                q[3], q[4], q[5] = 0.0, d2y * k2, d2z * k2
