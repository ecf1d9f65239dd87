"""Solvers: bounded damped Gauss-Newton, particle swarm, and their hybrid."""

from handviz.fitting.solvers.hybrid import HybridResult, hybrid_search
from handviz.fitting.solvers.least_squares import SolverResult, gauss_newton
from handviz.fitting.solvers.swarm import SwarmResult, particle_swarm

__all__ = [
    "HybridResult",
    "SolverResult",
    "SwarmResult",
    "gauss_newton",
    "hybrid_search",
    "particle_swarm",
]
