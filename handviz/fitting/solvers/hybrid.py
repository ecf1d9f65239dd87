"""The hybrid: particle swarm whose particles take Gauss-Newton steps (Qian et al. 2014's idea).

The swarm explores the pose space from many starts; the steps descend each particle into its
basin at once, so a few generations of a small swarm suffice. A final Gauss-Newton run polishes
the best particle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handviz.fitting.solvers.least_squares import gauss_newton
from handviz.fitting.solvers.swarm import particle_swarm
from handviz.model.parameters import N_PARAMETERS, ORIENTATION

#: the global (wrist) parameters; the rigid first stage moves only these
RIGID = np.arange(N_PARAMETERS) < ORIENTATION.stop


def select_diverse(
    costs: np.ndarray, features: np.ndarray, count: int, min_distance: float
) -> np.ndarray:
    """Indices of up to ``count`` low-cost candidates at least ``min_distance`` apart (greedy),
    topped up with the best of the rest: the swarm then covers distinct basins."""
    order = np.argsort(costs)
    chosen: list[int] = []
    for i in order:
        if len(chosen) == count:
            break
        if (
            not chosen
            or np.min(np.linalg.norm(features[chosen] - features[i], axis=1)) >= min_distance
        ):
            chosen.append(int(i))
    rest = [int(i) for i in order if i not in set(chosen)]
    return np.array(chosen + rest[: count - len(chosen)])


@dataclass
class HybridResult:
    theta: np.ndarray
    cost: float
    iterations: int
    converged: bool
    #: (N, 21) every particle's best pose, and (N,) its cost: the runners-up, for a caller
    #: that refines more than the winner
    candidates: np.ndarray | None = None
    candidate_costs: np.ndarray | None = None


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
    rigid_iterations: int = 2,
    start_iterations: int = 4,
    refine_iterations: int = 25,
    tolerance: float = 1e-4,
    features: Callable[[np.ndarray], np.ndarray] | None = None,
    min_distance: float = 0.0,
    rigid_energy=None,
    keep_after_rigid: int | None = None,
) -> HybridResult:
    """Search from ``starts`` (N, 21) inside the finite box [lower, upper].

    Every start is first aligned rigidly (``rigid_iterations``) and then in all parameters
    (``start_iterations``); the swarm is the best ``particles`` of them, chosen at least
    ``min_distance`` apart in ``features`` (e.g. the global rotation) when given. With
    ``rigid_energy`` the rigid stage uses that (cheaper) energy and only the best
    ``keep_after_rigid`` starts go on.
    """
    iterations = 0
    x = np.atleast_2d(starts)
    costs = None
    if rigid_iterations:
        # a cheaper energy (fewer points) may align the many starts; the best go on
        coarse = rigid_energy or energy
        res = gauss_newton(coarse, x, lower, upper, rigid_iterations, tolerance, free=RIGID)
        x, costs = res.thetas, res.costs
        iterations += res.iterations
        if keep_after_rigid is not None and len(x) > keep_after_rigid:
            x = x[np.argsort(costs)[:keep_after_rigid]]
            costs = None
    if start_iterations:
        res = gauss_newton(energy, x, lower, upper, start_iterations, tolerance)
        x, costs = res.thetas, res.costs
        iterations += res.iterations
    if costs is None:
        costs = energy.cost(x)
    if features is not None and min_distance > 0:
        x = x[select_diverse(costs, features(x), particles, min_distance)]
    else:
        x = x[np.argsort(costs)[:particles]]

    def local_step(swarm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = gauss_newton(energy, swarm, lower, upper, steps_per_generation, tolerance)
        return res.thetas, res.costs

    if generations:
        swarm = particle_swarm(
            energy.cost, x, lower, upper, generations, rng, local_step=local_step
        )
        x, costs = swarm.particles, swarm.costs
        iterations += (generations + 1) * steps_per_generation
    else:
        costs = energy.cost(x)
    best = x[int(np.argmin(costs))]
    if not refine_iterations:
        return HybridResult(best, float(costs.min()), iterations, False, x, costs)
    final = gauss_newton(energy, best[None], lower, upper, refine_iterations, tolerance)
    iterations += final.iterations
    converged = bool(final.converged[0])
    return HybridResult(final.thetas[0], float(final.costs[0]), iterations, converged, x, costs)
