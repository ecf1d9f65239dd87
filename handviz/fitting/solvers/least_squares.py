"""Damped Gauss-Newton (Levenberg-Marquardt) inside the parameter box, batched over poses.

Each iteration solves (J^T J + lambda (diag J^T J + eps)) delta = -J^T r for every pose at once,
keeps the parameters that sit on a bound and are pushed outwards fixed, clips the step into the
box and accepts it if the energy fell (then lambda shrinks) or rejects it (lambda grows). One
energy evaluation with Jacobians per iteration: the one at the trial pose is reused when the step
is accepted. Joint limits are hard: every pose the solver returns lies inside the box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_LAMBDA0 = 1e-3
_LAMBDA_MIN, _LAMBDA_MAX = 1e-7, 1e7


@dataclass
class SolverResult:
    thetas: np.ndarray  # (M, 21)
    costs: np.ndarray  # (M,)
    iterations: int
    converged: np.ndarray  # (M,) bool


def gauss_newton(
    energy,
    thetas: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    iterations: int = 10,
    tolerance: float = 1e-4,
    free: np.ndarray | None = None,
) -> SolverResult:
    """Minimise ``energy`` from each row of ``thetas`` (M, 21), inside [lower, upper].

    ``lower``/``upper`` are (21,) or (M, 21); ``free`` (21,) bool leaves the others fixed.
    ``energy.linearize(thetas)`` returns residuals (M, R), J^T J (M, 21, 21) and J^T r (M, 21).
    """
    theta = np.clip(np.atleast_2d(np.asarray(thetas, dtype=float)), lower, upper)
    m, n = theta.shape
    fixed = np.zeros(n, bool) if free is None else ~np.asarray(free, bool)
    r, hess, grad = energy.linearize(theta)
    cost = (r * r).sum(1)
    lam = np.full(m, _LAMBDA0)
    converged = np.zeros(m, bool)
    eye = np.eye(n)
    done = 0
    for it in range(iterations):
        done = it + 1
        at_lower = (theta <= lower) & (grad > 0)
        at_upper = (theta >= upper) & (grad < 0)
        hold = at_lower | at_upper | fixed  # (M, n)
        diag = np.diagonal(hess, axis1=1, axis2=2)
        damp = lam[:, None] * (diag + 1e-6 * diag.max(1, keepdims=True) + 1e-9)
        a = hess + eye * damp[:, :, None]
        # held parameters: zero their rows and columns, unit diagonal, zero gradient
        keep = ~hold
        a = a * (keep[:, :, None] & keep[:, None, :]) + eye * hold[:, :, None]
        g = np.where(hold, 0.0, grad)
        step = -np.linalg.solve(a, g[..., None])[..., 0]
        trial = np.clip(theta + step, lower, upper)
        r_t, hess_t, grad_t = energy.linearize(trial)
        cost_t = (r_t * r_t).sum(1)
        better = cost_t < cost
        small = better & (cost - cost_t <= tolerance * np.maximum(cost, 1e-12))
        stuck = ~better & (lam >= _LAMBDA_MAX)
        converged |= small | stuck
        theta = np.where(better[:, None], trial, theta)
        hess = np.where(better[:, None, None], hess_t, hess)
        grad = np.where(better[:, None], grad_t, grad)
        cost = np.where(better, cost_t, cost)
        lam = np.clip(np.where(better, lam / 3.0, lam * 4.0), _LAMBDA_MIN, _LAMBDA_MAX)
        if converged.all():
            break
    return SolverResult(theta, cost, done, converged)
