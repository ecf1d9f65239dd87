"""Tracking a stream of frames: start from the previous fit, detect failure, recover.

Each frame is a few Gauss-Newton iterations from the previous pose, with the temporal term
pulling towards the previous pose and its velocity. A fit that explains the points badly (mean
residual or share of far points over ``FitSettings.failure``, or a sudden jump of the mean
residual, ``FitSettings.tracking``) is a failure: the global search runs, seeded with the
previous pose too, and the better of the two is kept.
A frame without a hand raises FitError and resets the tracker (the next frame searches anew).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import numpy as np

from handviz.fitting.calibration import calibrate_scale
from handviz.fitting.energies import build_energy
from handviz.fitting.observation import observe
from handviz.fitting.results import FitError, FitResult, is_failure, make_result, residual_stats
from handviz.fitting.search import finger_restarts, global_search
from handviz.fitting.settings import FitSettings
from handviz.fitting.solvers import gauss_newton
from handviz.model import HandModel
from handviz.model.jacobians import model_data
from handviz.model.parameters import LOWER, UPPER, prepare_theta


class Tracker:
    """Fits frame after frame. ``calibrate=True`` calibrates the hand's scale on the first.

    ``initial_theta``: the pose of the frame before the first one (e.g. the last fit of the
    previous chunk of a recording): the first frame is then tracked on from it instead of
    searched globally (and not calibrated: the model keeps its scale). A mapping or a sequence
    of the 21 parameters; out of range raises ParameterError naming the parameter.
    """

    def __init__(
        self,
        model: HandModel,
        settings: FitSettings | None = None,
        *,
        calibrate: bool = False,
        initial_theta: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
    ):
        self.base_model = model
        self.model = model
        self.settings = settings or FitSettings()
        self.calibrate = calibrate
        self.frames = 0
        self.recoveries = 0
        self._history: list[np.ndarray] = []
        self._recent: float | None = None
        if initial_theta is not None:
            self._history = [prepare_theta(initial_theta)[0].copy()]

    def reset(self) -> None:
        """Forget the previous poses (and the calibration): the next frame searches globally."""
        self._history = []
        self._recent = None
        self.model = self.base_model

    @property
    def previous(self) -> np.ndarray | None:
        return self._history[-1] if self._history else None

    @property
    def recent_residual_mm(self) -> float | None:
        """The running mean of the frames' mean residuals (``FitResult.residual_mean_mm``, the
        hand's points) that the jump test compares a frame's mean with; None after a reset."""
        return self._recent

    def update(self, points: np.ndarray, depth: object = None) -> FitResult:
        """Fit the next frame; ``depth`` as in :func:`~handviz.fitting.fit_frame`."""
        started = time.perf_counter()
        s = self.settings
        try:
            obs = observe(points, depth, s)
        except FitError:
            self._history = []  # the hand is lost: search anew when it is back
            self._recent = None
            raise
        self.frames += 1
        if not self._history:
            result = self._first(points, depth, obs, started)
        else:
            result = self._track(obs, started)
        self._history = (self._history + [result.theta])[-2:]
        # the recent mean residual of the hand's points (as reported), for the jump test
        mean = result.residual_mean_mm
        w = s.tracking.recent_weight
        self._recent = mean if self._recent is None else (1.0 - w) * self._recent + w * mean
        return result

    def _first(self, points, depth, obs, started) -> FitResult:
        if self.calibrate and self.model is self.base_model:
            self.model, result = calibrate_scale(
                points, self.base_model, depth=depth, settings=self.settings
            )
            return result
        data = model_data(self.model)
        theta, cost, iters, conv = global_search(data, obs, self.settings)
        return make_result(
            data,
            theta,
            obs,
            self.settings,
            iterations=iters,
            started=started,
            solver_converged=conv,
            energy=cost,
        )

    def _track(self, obs, started) -> FitResult:
        s = self.settings
        data = model_data(self.model)
        previous = self._history[-1]
        before = self._history[-2] if len(self._history) > 1 else None
        t = s.tracking
        energy = build_energy(data, obs, s, previous, before, sample_stride=t.sample_stride)
        res = gauss_newton(
            energy, previous[None], LOWER, UPPER, s.least_squares, iterations=t.iterations
        )
        theta, cost, iters = res.thetas[0], float(res.costs[0]), res.iterations
        converged = bool(res.converged[0])
        recovered = False
        dist = residual_stats(data, theta, obs.points, s.data_to_model)
        if (dist.for_checks() > t.finger_check_mm).mean() > t.finger_check_share:
            # points the model leaves far away: often a finger left curled where it opened (or
            # the reverse); try each finger afresh, a cheap partial recovery
            plain = build_energy(data, obs, s)
            fixed, more = finger_restarts(plain, theta, s)
            iters += more
            if plain.cost(fixed[None])[0] < plain.cost(theta[None])[0]:
                theta = fixed
                dist = residual_stats(data, theta, obs.points, s.data_to_model)
        mean = float(dist.hand.mean())
        jumped = self._recent is not None and mean > max(t.jump * self._recent, t.jump_floor_mm)
        if jumped or is_failure(dist, s.failure):
            # lost: search globally (without the pull to the poses that failed), keep the better
            plain = build_energy(data, obs, s)
            found, found_cost, more, found_conv = global_search(
                data, obs, s, extra_starts=np.stack([previous, theta])
            )
            iters += more
            # a clear improvement only: a hard frame (a fist seen end-on) is not a lost hand,
            # and an almost-as-good pose elsewhere is likelier a mirror image than the truth
            if found_cost < t.recovery_gain * plain.cost(theta[None])[0]:
                theta, cost, converged, recovered = found, found_cost, found_conv, True
                self.recoveries += 1
                dist = None
        return make_result(
            data,
            theta,
            obs,
            s,
            iterations=iters,
            started=started,
            solver_converged=converged,
            energy=cost,
            recovered=recovered,
            residuals=dist,
        )
