"""The solvers on small known problems: bounded damped Gauss-Newton, the particle swarm, the
hybrid and its diverse selection. The problems are synthetic energies with ``linearize`` and
``cost``, which is all the solvers ask of one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from handviz.fitting.solvers import (
    HybridSettings,
    LeastSquaresSettings,
    SwarmSettings,
    gauss_newton,
    hybrid_search,
    particle_swarm,
)
from handviz.fitting.solvers import hybrid as hybrid_module
from handviz.fitting.solvers.hybrid import RIGID, select_diverse
from handviz.model.parameters import N_PARAMETERS

N = N_PARAMETERS


class Recorded:
    """Remembers every pose a solver asks about, and counts the linearisations."""

    def __init__(self):
        self.seen: list[np.ndarray] = []
        self.linearizations = 0

    def _saw(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        self.seen.append(x.copy())
        return x

    def all_seen(self) -> np.ndarray:
        return np.concatenate(self.seen)


class Linear(Recorded):
    """r(x) = A x - b."""

    def __init__(self, a: np.ndarray, b: np.ndarray):
        super().__init__()
        self.a, self.b = a, b

    def linearize(self, x):
        x = self._saw(x)
        self.linearizations += 1
        r = x @ self.a.T - self.b
        hess = np.broadcast_to(self.a.T @ self.a, (len(x),) + (self.a.shape[1],) * 2).copy()
        return r, hess, r @ self.a

    def cost(self, x):
        r = self._saw(x) @ self.a.T - self.b
        return (r * r).sum(1)


class Wells(Recorded):
    """Residuals (x - c)(x - d) / s and k (x - c) in the first K coordinates, x - c in the rest:
    the global minimum 0 at c, and a local minimum near d in each of the first K (cost 4.28 with
    |c - d| = 7, s = 4, k = 0.3): Gauss-Newton stays in the basin it starts in."""

    def __init__(self, c: np.ndarray, d: np.ndarray, k_wells: int, s: float = 4.0, k: float = 0.3):
        super().__init__()
        self.c, self.d, self.kw, self.s, self.k = c, d, k_wells, s, k

    def _residuals(self, x):
        e, kw = x - self.c, self.kw
        wells = e[:, :kw] * (x[:, :kw] - self.d[:kw]) / self.s
        return np.concatenate([wells, self.k * e[:, :kw], e[:, kw:]], axis=1)

    def linearize(self, x):
        x = self._saw(x)
        self.linearizations += 1
        m, kw, n = len(x), self.kw, x.shape[1]
        j = np.zeros((m, kw + n, n))
        i = np.arange(kw)
        j[:, i, i] = (2 * x[:, :kw] - self.c[:kw] - self.d[:kw]) / self.s
        j[:, kw + np.arange(n), np.arange(n)] = np.r_[np.full(kw, self.k), np.ones(n - kw)]
        r = self._residuals(x)
        jt = np.swapaxes(j, 1, 2)
        return r, jt @ j, (jt @ r[..., None])[..., 0]

    def cost(self, x):
        r = self._residuals(self._saw(x))
        return (r * r).sum(1)


def inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(points >= lo) and np.all(points <= hi))


@pytest.fixture
def linear_problem():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, N)) + 3 * np.eye(30, N)
    return a, rng


# -- Gauss-Newton -----------------------------------------------------------------------------


def test_gauss_newton_finds_the_minimum_inside_the_box(linear_problem):
    a, rng = linear_problem
    truth = rng.uniform(-5, 5, N)
    lo, hi = np.full(N, -10.0), np.full(N, 10.0)
    problem = Linear(a, a @ truth)
    starts = rng.uniform(lo, hi, size=(5, N))
    res = gauss_newton(problem, starts, lo, hi, iterations=100)
    np.testing.assert_allclose(res.thetas, np.tile(truth, (5, 1)), atol=1e-8)
    assert res.converged.all() and res.costs.max() < 1e-14
    # the iterations counted are those performed: one linearisation each, after the first
    assert res.iterations < 100 and problem.linearizations == res.iterations + 1


def test_gauss_newton_stops_on_the_bound_and_never_leaves_the_box(linear_problem):
    a, rng = linear_problem
    truth = rng.uniform(-5, 5, N)
    truth[[0, 4, 9]] = [14.0, -13.0, 20.0]  # the minimum lies outside the box
    lo, hi = np.full(N, -10.0), np.full(N, 10.0)
    b = a @ truth
    problem = Linear(a, b)
    tight = LeastSquaresSettings(tolerance=1e-12)  # the cost does not fall to 0 here
    res = gauss_newton(problem, rng.uniform(lo, hi, size=(4, N)), lo, hi, tight, iterations=200)
    expected = lsq_linear(a, b, bounds=(lo, hi), tol=1e-12).x  # SciPy's bounded least squares
    np.testing.assert_allclose(res.thetas, np.tile(expected, (4, 1)), atol=1e-6)
    at_hi, at_lo = np.isclose(expected, hi), np.isclose(expected, lo)
    assert at_hi.sum() + at_lo.sum() > 0
    # exactly on the bound, and no pose it evaluated on the way lay outside the box
    np.testing.assert_array_equal(
        res.thetas[:, at_hi], np.broadcast_to(hi[at_hi], (4, at_hi.sum()))
    )
    np.testing.assert_array_equal(
        res.thetas[:, at_lo], np.broadcast_to(lo[at_lo], (4, at_lo.sum()))
    )
    assert inside(problem.all_seen(), lo, hi)


def test_gauss_newton_holds_the_fixed_parameters_exactly(linear_problem):
    a, rng = linear_problem
    truth = rng.uniform(-5, 5, N)
    lo, hi = np.full(N, -10.0), np.full(N, 10.0)
    b = a @ truth
    problem = Linear(a, b)
    start = rng.uniform(lo, hi, size=(3, N))
    tight = LeastSquaresSettings(tolerance=1e-12)
    res = gauss_newton(problem, start, lo, hi, tight, iterations=100, free=RIGID)
    np.testing.assert_array_equal(res.thetas[:, ~RIGID], start[:, ~RIGID])
    assert not np.allclose(res.thetas[:, RIGID], start[:, RIGID])
    # the free ones reach the minimum with the others where they are
    for theta, s in zip(res.thetas, start, strict=True):
        rest = b - a[:, ~RIGID] @ s[~RIGID]
        best = np.linalg.lstsq(a[:, RIGID], rest, rcond=None)[0]
        np.testing.assert_allclose(theta[RIGID], best, atol=1e-7)
    assert inside(problem.all_seen(), lo, hi)


def test_gauss_newton_settings_are_its_own():
    with pytest.raises(ValueError, match="LeastSquaresSettings.lambda_up"):
        LeastSquaresSettings(lambda_up=0.5)
    # the budget of a run without one given
    a = np.eye(N)
    problem = Linear(a, np.full(N, 1.0))
    lo, hi = np.full(N, -10.0), np.full(N, 10.0)
    res = gauss_newton(problem, np.zeros((1, N)), lo, hi, LeastSquaresSettings(iterations=1))
    assert res.iterations == 1 and problem.linearizations == 2


# -- particle swarm ---------------------------------------------------------------------------


def rastrigin(centre: np.ndarray):
    """Many local minima, one global minimum (0) at ``centre``."""

    def cost(x: np.ndarray) -> np.ndarray:
        seen.append(np.array(x))
        e = x - centre
        return 10 * e.shape[1] + (e * e - 10 * np.cos(2 * np.pi * e)).sum(1)

    seen: list[np.ndarray] = []
    return cost, seen


def test_swarm_finds_the_global_minimum_and_keeps_to_the_box():
    centre = np.array([1.3, -2.1])
    lo, hi = np.array([-3.0, -4.0]), np.array([4.0, 2.5])
    cost, seen = rastrigin(centre)
    rng = np.random.default_rng(1)
    start = rng.uniform(lo, hi, size=(30, 2))
    found = particle_swarm(cost, start, lo, hi, rng, SwarmSettings(generations=60))
    np.testing.assert_allclose(found.best, centre, atol=0.02)
    assert found.best_cost < 0.05 < cost(start).min()
    assert found.generations == 60 and found.particles.shape == start.shape
    assert inside(np.concatenate(seen), lo, hi)
    # each particle's best is where it was evaluated at that cost
    np.testing.assert_allclose(cost(found.particles), found.costs)


def test_swarm_minimum_on_the_edge_of_the_box():
    # the global minimum lies outside: the swarm ends on the nearest edge, never beyond
    centre = np.array([5.0, 0.0])
    lo, hi = np.array([-3.0, -3.0]), np.array([3.0, 3.0])
    cost, seen = rastrigin(centre)
    rng = np.random.default_rng(2)
    found = particle_swarm(cost, rng.uniform(lo, hi, size=(30, 2)), lo, hi, rng)
    assert inside(np.concatenate(seen), lo, hi)
    assert found.best[0] == pytest.approx(3.0, abs=0.05)


# -- the hybrid -------------------------------------------------------------------------------


def wells_problem(seed: int, k_wells: int = 10):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-2, 2, N)
    d = c.copy()
    d[:k_wells] += np.where(rng.random(k_wells) < 0.5, -7.0, 7.0)
    lo, hi = np.full(N, -10.0), np.full(N, 10.0)
    return Wells(c, d, k_wells), rng.uniform(lo, hi, size=(40, N)), lo, hi


@pytest.mark.parametrize("seed", [1, 2])
def test_the_hybrid_beats_its_starts(seed):
    problem, starts, lo, hi = wells_problem(seed)
    # Gauss-Newton alone, from every start and for long, ends in local minima
    local = gauss_newton(problem, starts, lo, hi, iterations=60)
    assert local.costs.min() > 4.0
    problem.seen.clear()
    found = hybrid_search(
        problem,
        starts,
        lo,
        hi,
        np.random.default_rng(0),
        HybridSettings(rigid_keep=30, screen_keep=20),
        SwarmSettings(particles=12, generations=8),
    )
    assert found.cost < 1e-8 and found.cost == pytest.approx(problem.cost(found.theta[None])[0])
    np.testing.assert_allclose(found.theta, problem.c, atol=1e-4)
    assert inside(problem.all_seen(), lo, hi)
    assert found.candidates.shape == (12, N) and found.candidate_costs.min() == found.cost


def test_the_hybrid_counts_the_iterations_it_performs(monkeypatch):
    problem, starts, lo, hi = wells_problem(1)
    performed = []
    real = hybrid_module.gauss_newton

    def counting(*args, **kwargs):
        res = real(*args, **kwargs)
        performed.append(res.iterations)
        return res

    monkeypatch.setattr(hybrid_module, "gauss_newton", counting)
    s, swarm = HybridSettings(), SwarmSettings(particles=12, generations=8)
    found = hybrid_search(problem, starts, lo, hi, np.random.default_rng(0), s, swarm)
    planned = s.rigid_iterations + s.screen_iterations + s.start_iterations
    planned += (swarm.generations + 1) * s.steps_per_generation
    assert len(performed) == 3 + swarm.generations + 1
    assert found.iterations == sum(performed) < planned  # converged particles stop early


def test_the_screening_keeps_the_best_and_the_marked_starts():
    # a quadratic bowl: the rigid round moves only the wrist's six parameters, so each survivor
    # is known by its other 15, which it keeps
    rng = np.random.default_rng(5)
    c = rng.uniform(-2, 2, N)
    problem = Wells(c, c, 0)
    lo, hi = np.full(N, -10.0), np.full(N, 10.0)
    starts = rng.uniform(lo, hi, size=(10, N))
    fingers = ((starts - c)[:, ~RIGID] ** 2).sum(1)
    marked = np.zeros(10, bool)
    marked[np.argsort(fingers)[-2:]] = True  # the two worst go on whatever their cost
    settings = HybridSettings(rigid_keep=3, screen_iterations=0, start_iterations=0)
    found = hybrid_search(
        problem,
        starts,
        lo,
        hi,
        np.random.default_rng(0),
        settings,
        SwarmSettings(particles=10, generations=0),
        keep=marked,
    )
    best_unmarked = np.flatnonzero(~marked)[np.argmin(fingers[~marked])]
    expected = {*np.flatnonzero(marked), best_unmarked}  # max(rigid_keep, marked) of them
    survivors = {
        int(np.flatnonzero((starts[:, ~RIGID] == x[~RIGID]).all(1))[0]) for x in found.candidates
    }
    assert survivors == expected and len(found.candidates) == 3
    np.testing.assert_allclose(found.candidates[:, RIGID], np.tile(c[RIGID], (3, 1)), atol=1e-3)


# -- diverse selection ------------------------------------------------------------------------


def test_select_diverse_keeps_candidates_apart():
    features = np.array([[0.0], [0.1], [5.0], [5.2], [9.0], [0.2]])
    costs = np.array([1.0, 0.5, 3.0, 2.0, 4.0, 0.6])
    # by cost: 1 (0.1), 5 (0.2, too near 1), 0 (too near), 3 (5.2), 2 (too near 3), 4 (9.0)
    np.testing.assert_array_equal(select_diverse(costs, features, 3, 1.0), [1, 3, 4])
    # fewer distinct ones than asked: topped up with the best of the rest
    np.testing.assert_array_equal(select_diverse(costs, features, 5, 1.0), [1, 3, 4, 5, 0])
    # no distance asked: simply the cheapest
    np.testing.assert_array_equal(select_diverse(costs, features, 3, 0.0), [1, 5, 0])


def test_select_diverse_on_random_candidates():
    rng = np.random.default_rng(3)
    features, costs = rng.normal(size=(200, 3)), rng.random(200)
    pick = select_diverse(costs, features, 12, 1.0)
    assert len(set(pick.tolist())) == 12 and pick[0] == np.argmin(costs)
    chosen = features[pick]
    gaps = np.linalg.norm(chosen[:, None] - chosen[None], axis=-1)[np.triu_indices(12, 1)]
    assert gaps.min() >= 1.0
    # each chosen one is the cheapest of those far enough from the ones chosen before it
    for k in range(1, 12):
        far = np.linalg.norm(features[:, None] - chosen[None, :k], axis=-1).min(1) >= 1.0
        assert costs[pick[k]] == costs[far].min()
