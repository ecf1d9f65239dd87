"""The hybrid: particle swarm whose particles take Gauss-Newton steps (Qian et al. 2014's idea).

The swarm explores the pose space from many starts; the steps descend each particle into its
basin at once, so a few generations of a small swarm suffice. A final Gauss-Newton run polishes
the best particle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.fitting.solvers.least_squares import gauss_newton
from handviz.fitting.solvers.swarm import particle_swarm

#: the global (wrist) parameters; the rigid first stage moves only these
RIGID = np.arange(21) < 6


@dataclass
class HybridResult:
    theta: np.ndarray
    cost: float
    iterations: int
    converged: bool


def hybrid_search(
    energy,
    starts: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    *,
    particles: int = 32,
    generations: int = 12,
    steps_per_generation: int = 2,
    rigid_iterations: int = 4,
    refine_iterations: int = 25,
    tolerance: float = 1e-4,
) -> HybridResult:
    """Search from ``starts`` (N, 21) inside the finite box [lower, upper]."""
    iterations = 0
    x = np.atleast_2d(starts)
    if rigid_iterations:
        # align every start rigidly first; then keep the best as the swarm
        res = gauss_newton(energy, x, lower, upper, rigid_iterations, tolerance, free=RIGID)
        x, costs = res.thetas, res.costs
        iterations += res.iterations
    else:
        costs = energy.cost(x)
    order = np.argsort(costs)[:particles]
    x = x[order]

    def local_step(swarm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = gauss_newton(energy, swarm, lower, upper, steps_per_generation, tolerance)
        return res.thetas, res.costs

    if generations:
        swarm = particle_swarm(
            energy.cost, x, lower, upper, generations, rng, local_step=local_step
        )
        best = swarm.best
        iterations += (generations + 1) * steps_per_generation
    else:
        best = x[0]
    final = gauss_newton(energy, best[None], lower, upper, refine_iterations, tolerance)
    iterations += final.iterations
    converged = bool(final.converged[0])
    return HybridResult(final.thetas[0], float(final.costs[0]), iterations, converged)
