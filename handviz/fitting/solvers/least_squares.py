"""Damped Gauss-Newton (Levenberg-Marquardt) inside the parameter box, batched over poses.

Each iteration solves (J^T J + lambda (diag J^T J + eps)) delta = -J^T r for every pose at once,
keeps the parameters that sit on a bound and are pushed outwards fixed, clips the step into the
box and accepts it if the energy fell (then lambda shrinks) or rejects it (lambda grows). One
energy evaluation with Jacobians per iteration: the one at the trial pose is reused when the step
is accepted. Joint limits are hard: every pose the solver returns lies inside the box.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from handviz.fitting.knobs import Knobs


class LeastSquares(Protocol):
    """What the solvers minimise: a sum of squared residuals over a batch of M poses."""

    def linearize(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals (M, R), J^T J (M, N, N) and J^T r (M, N)."""
        ...

    def cost(self, thetas: np.ndarray) -> np.ndarray:
        """(M,) the sum of squared residuals of each pose."""
        ...


@dataclass(frozen=True)
class LeastSquaresSettings(Knobs):
    """The damped Gauss-Newton solver's knobs."""

    #: iterations of a run when the caller gives no other budget (a refinement)
    iterations: int = 25
    #: a pose has converged when an accepted step lowers its cost by less than this fraction
    tolerance: float = 1e-4
    #: the damping lambda: its start and its bounds
    lambda_start: float = 1e-3
    lambda_min: float = 1e-7
    lambda_max: float = 1e7
    #: an accepted step divides lambda by lambda_down, a rejected one multiplies it by lambda_up
    lambda_down: float = 3.0
    lambda_up: float = 4.0

    def check(self) -> None:
        if not 0 < self.lambda_min <= self.lambda_start <= self.lambda_max:
            self.fail("lambda_start", "needs 0 < lambda_min <= lambda_start <= lambda_max")
        for name in ("lambda_down", "lambda_up"):
            if getattr(self, name) <= 1:
                self.fail(name, f"must exceed 1, got {getattr(self, name)}")


@dataclass
class SolverResult:
    thetas: np.ndarray  # (M, 21)
    costs: np.ndarray  # (M,)
    iterations: int
    converged: np.ndarray  # (M,) bool


def gauss_newton(
    energy: LeastSquares,
    thetas: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    settings: LeastSquaresSettings | None = None,
    *,
    iterations: int | None = None,
    free: np.ndarray | None = None,
) -> SolverResult:
    """Minimise ``energy`` from each row of ``thetas`` (M, 21), inside [lower, upper].

    ``lower``/``upper`` are (21,) or (M, 21); ``free`` (21,) bool leaves the others fixed.
    ``iterations``: at most this many (``settings.iterations`` if None); ``iterations`` of the
    result counts those performed (all poses take the same steps; it stops when all converged).
    ``energy.linearize(thetas)`` returns residuals (M, R), J^T J (M, 21, 21) and J^T r (M, 21).
    """
    s = settings or LeastSquaresSettings()
    iterations = s.iterations if iterations is None else iterations
    theta = np.clip(np.atleast_2d(np.asarray(thetas, dtype=float)), lower, upper)
    m, n = theta.shape
    fixed = np.zeros(n, bool) if free is None else ~np.asarray(free, bool)
    r, hess, grad = energy.linearize(theta)
    cost = (r * r).sum(1)
    lam = np.full(m, s.lambda_start)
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
        small = better & (cost - cost_t <= s.tolerance * np.maximum(cost, 1e-12))
        stuck = ~better & (lam >= s.lambda_max)
        converged |= small | stuck
        theta = np.where(better[:, None], trial, theta)
        hess = np.where(better[:, None, None], hess_t, hess)
        grad = np.where(better[:, None], grad_t, grad)
        cost = np.where(better, cost_t, cost)
        lam = np.where(better, lam / s.lambda_down, lam * s.lambda_up)
        lam = np.clip(lam, s.lambda_min, s.lambda_max)
        if converged.all():
            break
    return SolverResult(theta, cost, done, converged)
