"""The hybrid: particle swarm whose particles take Gauss-Newton steps (Qian et al. 2014's idea).

Many starts are screened by successive halving: every start a rigid step or two on a coarse
(cheaper) energy, the better part a few steps in all parameters there, the best of those a few
steps on the full energy; the right basin, with its fingers still wrong, often ranks poorly after
the rigid steps alone, so each round keeps many. The swarm is the best distinct survivors; the
steps descend each particle into its basin at once, so a few generations of a small swarm
suffice. The caller polishes what it returns (every particle's best, for a caller that refines
more than the winner).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handviz.fitting.knobs import Knobs
from handviz.fitting.solvers.least_squares import LeastSquares, LeastSquaresSettings, gauss_newton
from handviz.fitting.solvers.swarm import SwarmSettings, particle_swarm
from handviz.model.parameters import N_PARAMETERS, ORIENTATION

#: the global (wrist) parameters; the rigid first stage moves only these
RIGID = np.arange(N_PARAMETERS) < ORIENTATION.stop


@dataclass(frozen=True)
class HybridSettings(Knobs):
    """The hybrid's stages: the screening of the starts, and the steps of the particles."""

    #: every start takes this many rigid iterations on the coarse energy ...
    rigid_iterations: int = 2
    #: ... and this many of them go on (of about 260 orientation hypotheses x finger sets: the
    #: rigid cost, with the fingers still wrong, ranks the right basin poorly, so keep many)
    rigid_keep: int = 160
    #: then this many iterations in all parameters on the coarse energy, and the best
    #: screen_keep go on
    screen_iterations: int = 3
    screen_keep: int = 64
    #: then this many in all parameters on the full energy; the swarm is the best of them
    start_iterations: int = 4
    #: Gauss-Newton iterations each particle takes in each generation of the swarm
    steps_per_generation: int = 4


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
    theta: np.ndarray  # (21,) the best pose found
    cost: float
    #: Gauss-Newton iterations performed, over all stages and generations
    iterations: int
    #: (N, 21) every particle's best pose, and (N,) its cost: the runners-up, for a caller
    #: that refines more than the winner
    candidates: np.ndarray
    candidate_costs: np.ndarray


def hybrid_search(
    energy: LeastSquares,
    starts: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    settings: HybridSettings | None = None,
    swarm: SwarmSettings | None = None,
    least_squares: LeastSquaresSettings | None = None,
    *,
    coarse_energy: LeastSquares | None = None,
    keep: np.ndarray | None = None,
    features: Callable[[np.ndarray], np.ndarray] | None = None,
    min_distance: float = 0.0,
) -> HybridResult:
    """Search from ``starts`` (N, 21) inside the finite box [lower, upper].

    The screening runs on ``coarse_energy`` (``energy`` if None); ``keep`` (N,) bool marks starts
    that pass the rigid round whatever their cost. The swarm is the best ``swarm.particles``
    survivors, chosen at least ``min_distance`` apart in ``features`` (e.g. the global
    rotation) when given.
    """
    s = settings or HybridSettings()
    swarm = swarm or SwarmSettings()
    coarse = coarse_energy or energy
    iterations = 0

    def descend(problem, x, n, free=None) -> tuple[np.ndarray, np.ndarray]:
        nonlocal iterations
        res = gauss_newton(problem, x, lower, upper, least_squares, iterations=n, free=free)
        iterations += res.iterations
        return res.thetas, res.costs

    x = np.atleast_2d(starts)
    if s.rigid_iterations:
        x, costs = descend(coarse, x, s.rigid_iterations, RIGID)
        kept = np.zeros(len(x), bool) if keep is None else np.asarray(keep, bool)
        ranked = np.argsort(np.where(kept, -np.inf, costs))
        x = x[ranked[: max(s.rigid_keep, int(kept.sum()))]]
    if s.screen_iterations:
        x, costs = descend(coarse, x, s.screen_iterations)
        x = x[np.argsort(costs)[: s.screen_keep]]
    if s.start_iterations:
        x, costs = descend(energy, x, s.start_iterations)
    else:
        costs = energy.cost(x)
    if features is not None and min_distance > 0:
        x = x[select_diverse(costs, features(x), swarm.particles, min_distance)]
    else:
        x = x[np.argsort(costs)[: swarm.particles]]

    if swarm.generations:
        found = particle_swarm(
            energy.cost,
            x,
            lower,
            upper,
            rng,
            swarm,
            local_step=lambda p: descend(energy, p, s.steps_per_generation),
        )
        x, costs = found.particles, found.costs
    else:
        costs = energy.cost(x)
    best = int(np.argmin(costs))
    return HybridResult(x[best], float(costs[best]), iterations, x, costs)
