"""Fits as the viewer runs them: jobs, one worker thread, and what a runner must do.

Fits run in one worker thread, one at a time. "Fit this frame" while a fit runs is refused
(no pile of fits); tracking hands the worker the newest frame and drops the older waiting one.
The worker hands each job to a runner (:class:`FitRunner`): the real one fits in a process of
its own (:class:`handviz.viewer.fitproc.ProcessFitRunner`); tests inject stand-ins.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from handviz.model import HandModel
from handviz.model.parameters import clamp_theta, theta_from_mapping
from handviz.viewer.state import LatestWorker


@dataclass(frozen=True)
class FitJob:
    """One fit to run: a frame's points (and segmented depth image) with an optional start,
    by a hand of ``side``; a "fit" from a start may keep some joints near ``targets`` (world
    mm: "Refine from here")."""

    kind: Literal["fit", "track"]  # one frame on request, or every new frame while playing
    frame_index: int
    points: np.ndarray
    depth: Any
    init: np.ndarray | None
    #: track only: the viewer counts new tracks (tracking switched on, a new source)
    track_id: int = 0
    #: the ground truth of the fitted frame, when the feed has it
    truth: np.ndarray | None = None
    truth_side: str = "right"  # the side of the hand the ground truth is of
    side: str = "right"  # the side of the hand fitted
    targets: Mapping[str, np.ndarray] | None = None


@dataclass(frozen=True)
class RunnerEvent:
    """What a runner tells the viewer about its process: ``"ready"`` (it takes fits now) or
    ``"stopped"`` (it died; a new one is being started). ``lost`` is the job it was fitting."""

    kind: Literal["ready", "stopped"]
    detail: str = ""
    lost: FitJob | None = None


class FitRunner(Protocol):
    """Runs one fit at a time for the worker."""

    def start(self) -> None:
        """Get ready for fits without waiting (e.g. start a process); harmless if ready."""

    def __call__(self, job: FitJob) -> Any:
        """Fit ``job`` (waiting until ready); the result has ``theta`` and residuals."""

    def close(self) -> None:
        """Stop for good."""


#: Makes a runner for the model; it reports its events to the callable.
RunnerFactory = Callable[[HandModel, Callable[[RunnerEvent], None]], FitRunner]


class FitProcessLost(RuntimeError):
    """The process running a fit stopped before it answered; ``reported``: the runner's
    "stopped" event already named this job as lost."""

    def __init__(self, message: str, reported: bool = False):
        super().__init__(message)
        self.reported = reported


class TrackContinuity:
    """Whether a track job continues the tracker or starts a new one.

    A new one when tracking is switched on or a new source opens. Frames skipped while a fit
    ran, a seek or a loop go on from the tracker's last pose: the tracker detects a lost hand
    and recovers by global search by itself (a fresh tracker would always search globally).
    """

    def __init__(self):
        self._last: tuple[int, int] | None = None  # (track_id, frame index) tracked last

    def reset_for(self, job: FitJob) -> bool:
        last, self._last = self._last, (job.track_id, job.frame_index)
        return last is None or last[0] != job.track_id

    def forget(self) -> None:
        self._last = None


class FitWorker(LatestWorker):
    """The fit panel's worker: tracking jobs replace a waiting one; a "fit" job is refused
    ("busy") while anything runs or waits, and nothing replaces a waiting fit."""

    def __init__(
        self,
        run: Callable[[FitJob], Any],
        on_done: Callable[[FitJob, Any, float], None],
        on_fail: Callable[[FitJob, BaseException], None],
    ):
        super().__init__(run, "handviz-fit", on_done, on_fail, stop_timeout=5.0)

    def _admit(self, job: FitJob) -> bool:
        waiting = self._waiting()
        if waiting is not None and waiting.kind == "fit":
            return False
        return not (job.kind == "fit" and (self._running or waiting is not None))

    def idle(self, timeout: float = 30.0) -> bool:
        return super().idle(timeout)


def result_theta(result: Any) -> np.ndarray:
    """A fit result's pose as a 21-array inside the ranges (solvers may overshoot by 1e-12)."""
    theta = result.theta
    if isinstance(theta, dict):
        theta = theta_from_mapping(theta)
    clamped, _ = clamp_theta(np.asarray(theta, dtype=float))
    return clamped
