"""Residual rows of the energy terms and their normal equations.

A term's Jacobian rows are either in moment form, against the segments' Jacobian tables
(:mod:`handviz.model.jacobians`), or given directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.model.jacobians import rows_from_moments
from handviz.model.parameters import N_PARAMETERS


@dataclass
class Rows:
    """Residuals of one energy term and their linearisation.

    Either in moment form: row i of the Jacobian is ``q[i] @ tables[segments[i]]`` (points moved
    rigidly by a segment); or ``direct`` Jacobian rows (M, R, N_PARAMETERS).
    """

    r: np.ndarray  # (M, R)
    q: np.ndarray | None = None  # (M, R, 6)
    segments: np.ndarray | None = None  # (R,) or (M, R)
    direct: np.ndarray | None = None  # (M, R, N_PARAMETERS)

    def jacobian(self, tables: np.ndarray) -> np.ndarray:
        if self.direct is not None:
            return np.broadcast_to(self.direct, self.r.shape + (N_PARAMETERS,))
        return rows_from_moments(tables, self.segments, self.q)

    def add_normal_equations(self, tables: np.ndarray, hess: np.ndarray, grad: np.ndarray):
        """Add this term's J^T J to ``hess`` (M, N, N) and J^T r to ``grad`` (M, N) without
        forming J.

        Rows on one segment share its table T, so J^T J = sum_s T_s^T (sum_i q_i q_i^T) T_s:
        the per-row work is the 6x6 outer product (compiled: :mod:`handviz.fitting.kernels`).
        """
        if self.direct is not None:
            j = np.broadcast_to(self.direct, self.r.shape + (N_PARAMETERS,))
            jt = np.swapaxes(j, 1, 2)
            hess += jt @ j
            grad += (jt @ self.r[..., None])[..., 0]
            return
        from handviz.fitting.kernels import normal_loop

        segments = np.broadcast_to(self.segments, self.r.shape)
        normal_loop(
            np.ascontiguousarray(self.q),
            np.ascontiguousarray(self.r),
            np.ascontiguousarray(segments),
            tables,
            hess,
            grad,
        )
