"""Compiled normal equations of moment-form residual rows (see
:meth:`handviz.fitting.kinematics.Rows.normal_equations` for the algebra).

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
