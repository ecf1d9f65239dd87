"""Robust losses as rescaled residuals, so that a sum of squares is the robust cost.

For a loss rho, the residual r becomes sign(r) sqrt(2 rho(r)); its derivative is
rho'(r) / sqrt(2 rho(r)), which multiplies the residual's Jacobian row. Gauss-Newton on the
rescaled residuals then descends the robust cost itself (no separate reweighting loop).
"""

from __future__ import annotations

import numpy as np


def huber(r: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Huber-rescaled residuals and d(rescaled)/dr: quadratic within ``delta``, linear beyond."""
    a = np.abs(r)
    far = a > delta
    root = np.sqrt(np.maximum(2.0 * delta * a - delta * delta, 1e-300))
    scaled = np.where(far, np.sign(r) * root, r)
    slope = np.where(far, delta / root, 1.0)
    return scaled, slope
