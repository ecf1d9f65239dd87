"""Fitting one frame: from an initial pose (Gauss-Newton) or from nothing (the global search,
:mod:`handviz.fitting.search`)."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import numpy as np

from handviz.fitting.energies import build_energy
from handviz.fitting.energies.joint_targets import joint_targets
from handviz.fitting.observation import check_points, observe
from handviz.fitting.results import FitError, FitResult, make_result, most_trusted
from handviz.fitting.search import global_search
from handviz.fitting.settings import FitSettings
from handviz.fitting.sides import mirror_depth, mirror_points, mirror_result, mirror_theta
from handviz.fitting.solvers import gauss_newton
from handviz.model import HandModel
from handviz.model.jacobians import model_data
from handviz.model.parameters import LOWER, UPPER, ParameterError, prepare_theta


def as_initial_pose(init: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """An initial pose as a 21-array, clamped into the ranges (a start needs not be valid)."""
    try:
        theta, _ = prepare_theta(init, clamp=True)
    except ParameterError as exc:
        raise FitError(f"initial pose: {exc}") from None
    return theta


def fit_frame(
    points: np.ndarray,
    model: HandModel,
    *,
    depth: object = None,
    init: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
    settings: FitSettings | None = None,
    sides: Sequence[str] | None = None,
    targets: Mapping[str, Sequence[float]] | None = None,
) -> FitResult:
    """Fit the 21 parameters to one frame's points (P, 3), world mm, with a hand of the model's
    side (a left hand as the right hand's mirror image, :mod:`handviz.fitting.sides`).

    ``depth``: the segmented depth image with intrinsics (for the model-to-data term); without
    it the term uses an image made from the points. ``init``: a starting pose (mapping or 21
    values); None searches globally. ``sides``: the hands it may be, e.g. ("right", "left"):
    each is fitted and the more trusted fit returned (by its quality verdict, then its energy;
    a side in doubt is said, :func:`~handviz.fitting.results.most_trusted`).
    ``targets``: joint name -> world position (mm) that the fit from ``init`` keeps the joint
    near (the joint-target term: a person's correction holds where the data is ambiguous, the
    data decides the rest); they need ``init``.
    Raises FitError for an empty or tiny point cloud, or bad targets.
    """
    if targets and init is None:
        raise FitError("joint targets need an initial pose (init): they refine a pose")
    if sides is not None and len(sides) > 1:
        options = {"depth": depth, "init": init, "settings": settings, "targets": targets}
        fits = [fit_frame(points, model.with_side(side), **options) for side in sides]
        return most_trusted(fits, (settings or FitSettings()).quality.side_margin)
    if model.is_left:  # the right hand's fit of the mirrored frame (handviz.fitting.sides)
        start = None if init is None else mirror_theta(as_initial_pose(init))
        names, where = joint_targets(targets or {})
        right = fit_frame(
            mirror_points(check_points(points, 1)),
            model.with_side("right"),
            depth=mirror_depth(depth),
            init=start,
            settings=settings,
            targets=dict(zip(names, mirror_points(where), strict=True)),
        )
        return mirror_result(right, "left")
    started = time.perf_counter()
    settings = settings or FitSettings()
    data = model_data(model)
    obs = observe(points, depth, settings)
    if init is not None:
        theta0 = as_initial_pose(init)
        energy = build_energy(data, obs, settings, targets=targets)
        res = gauss_newton(energy, theta0[None], LOWER, UPPER, settings.least_squares)
        theta, cost, iters, conv = res.thetas[0], res.costs[0], res.iterations, res.converged[0]
    else:
        arm_axis = getattr(depth, "arm_axis", None)
        theta, cost, iters, conv = global_search(data, obs, settings, arm_axis=arm_axis)
    return make_result(
        data,
        theta,
        obs,
        settings,
        iterations=iters,
        started=started,
        solver_converged=bool(conv),
        energy=float(cost),
    )
