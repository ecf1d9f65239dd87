"""Particle swarm over the bounded 21-dimensional pose space, vectorised over particles.

The constriction form of Clerc and Kennedy (chi = 0.7298, c1 = c2 = 2.05: SwarmSettings), the
variant FORTH's tracker uses (Oikonomidis et al. 2011). All particles are evaluated in one call
of the energy, positions are clipped into the box and velocities bounded by a fraction of the
box. An optional ``local_step`` moves each particle downhill before its evaluation: that is the
hybrid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handviz.fitting.knobs import Knobs


@dataclass(frozen=True)
class SwarmSettings(Knobs):
    """The particle swarm's size, length and constriction constants."""

    #: particles of the swarm (the hybrid's best distinct starts)
    particles: int = 24
    generations: int = 4
    #: constriction factor and the pulls towards each particle's best and the swarm's best
    chi: float = 0.7298
    c1: float = 2.05
    c2: float = 2.05
    #: velocities are bounded by this fraction of the box
    max_speed: float = 0.2

    def check(self) -> None:
        if self.particles < 1:
            self.fail("particles", f"must be at least 1, got {self.particles}")


@dataclass
class SwarmResult:
    best: np.ndarray  # (21,)
    best_cost: float
    particles: np.ndarray  # (N, 21) each particle's best position
    costs: np.ndarray  # (N,) and its cost
    generations: int


def particle_swarm(
    cost: Callable[[np.ndarray], np.ndarray],
    particles: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    settings: SwarmSettings | None = None,
    local_step: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> SwarmResult:
    """Minimise ``cost`` ((N, D) -> (N,)) from the initial ``particles`` (N, D) for
    ``settings.generations`` (their number here is the rows of ``particles``).

    ``lower``/``upper`` (D,) must be finite. ``local_step(x) -> (x', cost(x'))`` is applied to the
    particles each generation when given (particle swarm with local descent steps).
    """
    s = settings or SwarmSettings()
    x = np.clip(np.asarray(particles, dtype=float), lower, upper)
    span = upper - lower
    vmax = s.max_speed * span
    v = rng.uniform(-0.5, 0.5, size=x.shape) * vmax
    best_x = x.copy()
    best_c = np.full(len(x), np.inf)

    def evaluate(x: np.ndarray) -> np.ndarray:
        """Cost the particles (after their local steps, if any); keep each one's best."""
        if local_step is not None:
            x, c = local_step(x)
        else:
            c = cost(x)
        improved = c < best_c
        best_x[improved] = x[improved]
        best_c[improved] = c[improved]
        return x

    for _ in range(s.generations):
        x = evaluate(x)
        g = best_x[np.argmin(best_c)]
        r1, r2 = rng.random(x.shape), rng.random(x.shape)
        v = s.chi * (v + s.c1 * r1 * (best_x - x) + s.c2 * r2 * (g - x))
        v = np.clip(v, -vmax, vmax)
        x = np.clip(x + v, lower, upper)
    evaluate(x)  # the last move is evaluated too, so no generation's step is wasted
    k = int(np.argmin(best_c))
    return SwarmResult(best_x[k].copy(), float(best_c[k]), best_x, best_c, s.generations)
