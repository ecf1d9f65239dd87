"""Calibration of the hand's uniform scale on one frame.

The scale changes every primitive and every joint offset, so it is searched outside the solver:
a golden-section search over ``FitSettings.calibration.scale_range``, each scale refitted by
Gauss-Newton from the best pose so far and judged by the energy (data-to-model and model-to-data
together: a hand too large stands in free space, one too small leaves points unexplained).
"""

from __future__ import annotations

import time

import numpy as np

from handviz.fitting.energies import build_energy
from handviz.fitting.frame import as_initial_pose
from handviz.fitting.observation import observe
from handviz.fitting.results import FitResult, make_result
from handviz.fitting.search import global_search
from handviz.fitting.settings import FitSettings
from handviz.fitting.solvers import gauss_newton
from handviz.model import HandModel
from handviz.model.jacobians import model_data
from handviz.model.parameters import LOWER, UPPER

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def calibrate_scale(
    points: np.ndarray,
    model: HandModel,
    *,
    depth: object = None,
    init: object = None,
    settings: FitSettings | None = None,
) -> tuple[HandModel, FitResult]:
    """The model scaled to fit this frame best, and the fit at that scale.

    The scale is relative to ``model``'s own; the returned model's ``geometry.scale`` is the
    product. ``init`` as in :func:`~handviz.fitting.fit_frame` (None: global search first).
    """
    started = time.perf_counter()
    settings = settings or FitSettings()
    obs = observe(points, depth, settings)
    base = model.geometry.scale
    iterations = 0
    if init is None:
        data = model_data(model)
        theta, _, iterations, _ = global_search(data, obs, settings)
    else:
        theta = as_initial_pose(init)
    cache: dict[float, tuple[float, np.ndarray, bool]] = {}

    def fitted(factor: float) -> tuple[float, np.ndarray, bool]:
        nonlocal theta, iterations
        if factor not in cache:
            scaled = model.with_scale(base * factor)
            energy = build_energy(model_data(scaled), obs, settings)
            res = gauss_newton(energy, theta[None], LOWER, UPPER, settings.least_squares)
            iterations += res.iterations
            cache[factor] = (float(res.costs[0]), res.thetas[0], bool(res.converged[0]))
        return cache[factor]

    lo, hi = settings.calibration.scale_range
    a, b = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    if lo < 1.0 < hi:  # the pose found at the model's own scale seeds both sides
        theta = fitted(1.0)[1]
    for _ in range(settings.calibration.steps):
        if fitted(a)[0] < fitted(b)[0]:
            hi, b = b, a
            a = hi - _GOLDEN * (hi - lo)
        else:
            lo, a = a, b
            b = lo + _GOLDEN * (hi - lo)
        best = min(cache, key=lambda f: cache[f][0])
        theta = cache[best][1]
    best = min(cache, key=lambda f: cache[f][0])
    cost, theta, converged = cache[best]
    scaled = model.with_scale(base * best)
    result = make_result(
        model_data(scaled),
        theta,
        obs,
        settings,
        iterations=iterations,
        started=started,
        solver_converged=converged,
        energy=cost,
    )
    return scaled, result
