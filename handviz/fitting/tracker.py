"""Tracking a stream of frames: start from the previous fit, detect failure, recover.

Each frame is a few Gauss-Newton iterations from the previous pose, with the temporal term
pulling towards the previous pose and its velocity. A fit that explains the points badly (mean
residual or share of far points over ``FitSettings.failure``, or a sudden jump of the mean
residual, ``FitSettings.tracking``) is a failure: the global search runs, seeded with the
previous pose too, and the better of the two is kept.
A fit whose quality verdict is not "ok" (:mod:`handviz.fitting.quality`) also searches anew,
at most every ``TrackingSettings.doubtful_retry_frames`` frames, and keeps the fit that is more
to be trusted. A frame without a hand raises FitError and resets the tracker (the next frame
searches anew). A left hand is tracked as the right hand's mirror image; with ``sides=("right",
"left")`` the first frame (and the first after every reset) is fitted with both and the more
trusted is tracked on.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from handviz.fitting.calibration import calibrate_scale
from handviz.fitting.energies import build_energy
from handviz.fitting.observation import check_points, observe
from handviz.fitting.results import (
    FitError,
    FitResult,
    is_failure,
    make_result,
    most_trusted,
    residual_stats,
    trust,
)
from handviz.fitting.search import finger_restarts, global_search
from handviz.fitting.settings import FitSettings
from handviz.fitting.sides import mirror_depth, mirror_points, mirror_result, mirror_theta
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

    ``sides``: the hands it may be, ("right", "left") to let the first frame decide; default the
    model's own side.
    """

    def __init__(
        self,
        model: HandModel,
        settings: FitSettings | None = None,
        *,
        calibrate: bool = False,
        initial_theta: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
        sides: Sequence[str] | None = None,
    ):
        self.sides = tuple(sides) if sides else (model.side,)
        for side in self.sides:
            if side not in ("right", "left"):
                raise ValueError(f"sides are 'right' and 'left', got {side!r}")
        self.side = self.sides[0]
        # the right hand's model: a left hand is tracked as the mirror image of the frames
        self.base_model = model.with_side("right")
        self.model = self.base_model
        self.settings = settings or FitSettings()
        self.calibrate = calibrate
        self.frames = 0
        self.recoveries = 0
        self._history: list[np.ndarray] = []  # of the right hand in the (mirrored) frames
        self._recent: float | None = None
        self._last_search = 0  # the frame the global search last ran on
        if initial_theta is not None:
            theta = prepare_theta(initial_theta)[0].copy()
            self._history = [mirror_theta(theta) if self.side == "left" else theta]

    def reset(self) -> None:
        """Forget the previous poses (and the calibration): the next frame searches globally."""
        self._history = []
        self._recent = None
        self.model = self.base_model

    @property
    def previous(self) -> np.ndarray | None:
        """The last pose fitted (of the side tracked), or None."""
        if not self._history:
            return None
        return mirror_theta(self._history[-1]) if self.side == "left" else self._history[-1]

    @property
    def recent_residual_mm(self) -> float | None:
        """The running mean of the frames' mean residuals (``FitResult.residual_mean_mm``, the
        hand's points) that the jump test compares a frame's mean with; None after a reset."""
        return self._recent

    def update(self, points: np.ndarray, depth: object = None) -> FitResult:
        """Fit the next frame; ``depth`` as in :func:`~handviz.fitting.fit_frame`."""
        if self._history or len(self.sides) == 1:
            return self._update_side(points, depth)
        # which hand: each side tried on this frame, the more trusted tracked on
        tried = []
        for side in self.sides:
            self.side = side
            result = self._update_side(points, depth)
            tried.append((result, self._state()))
            self._restore(before=True)
        result = most_trusted([r for r, _ in tried], self.settings.quality.side_margin)
        self._restore(next(state for r, state in tried if r.side == result.side))
        return result

    def _state(self) -> tuple:
        return (self.side, list(self._history), self._recent, self.model, self.recoveries)

    def _restore(self, state: tuple | None = None, before: bool = False) -> None:
        if before:  # as before the first frame of a new hand
            self._history, self._recent, self.model = [], None, self.base_model
            self.frames -= 1
            return
        self.side, self._history, self._recent, self.model, self.recoveries = state
        self.frames += 1

    def _update_side(self, points: np.ndarray, depth: object) -> FitResult:
        """One frame with the side tracked now (a left hand as the mirrored right hand)."""
        if self.side == "left":
            result = self._update(mirror_points(check_points(points, 1)), mirror_depth(depth))
            return mirror_result(result, "left")
        return self._update(points, depth)

    def _update(self, points: np.ndarray, depth: object) -> FitResult:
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
        self._last_search = self.frames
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
            self._last_search = self.frames
            if found_cost < t.recovery_gain * plain.cost(theta[None])[0]:
                theta, cost, converged, recovered = found, found_cost, found_conv, True
                self.recoveries += 1
                dist = None
        result = make_result(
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
        if result.verdict == "ok" or self.frames - self._last_search < t.doubtful_retry_frames:
            return result
        # a doubtful fit: search anew (not every frame), keep the fit more to be trusted
        self._last_search = self.frames
        found, found_cost, more, found_conv = global_search(
            data, obs, s, extra_starts=np.stack([previous, theta])
        )
        other = make_result(
            data,
            found,
            obs,
            s,
            iterations=iters + more,
            started=started,
            solver_converged=found_conv,
            energy=found_cost,
            recovered=True,
        )
        if trust(other) < trust(result):
            self.recoveries += 1
            return other
        return replace(result, iterations=iters + more)
