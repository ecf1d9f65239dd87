"""Solvers: bounded damped Gauss-Newton, particle swarm, and their hybrid."""

from handviz.fitting.solvers.hybrid import HybridResult, HybridSettings, hybrid_search
from handviz.fitting.solvers.least_squares import (
    LeastSquares,
    LeastSquaresSettings,
    SolverResult,
    gauss_newton,
)
from handviz.fitting.solvers.swarm import SwarmResult, SwarmSettings, particle_swarm

__all__ = [
    "HybridResult",
    "HybridSettings",
    "LeastSquares",
    "LeastSquaresSettings",
    "SolverResult",
    "SwarmResult",
    "SwarmSettings",
    "gauss_newton",
    "hybrid_search",
    "particle_swarm",
]
