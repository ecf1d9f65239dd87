"""The fitting panel: fit this frame, track while playing, distance colours, ground truth.

Fits run in one worker thread, one at a time. "Fit this frame" while a fit runs is refused with
a message (no pile of fits); tracking hands the worker the newest frame and drops the older
waiting one. The result goes into the shared pose, so it moves the sliders for everyone and a
person can inspect and correct it.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from handviz.model.parameters import clamp_theta
from handviz.viewer.fitproc import pack_depth, read_message, write_message
from handviz.viewer.state import LatestWorker

SCALE_GRADIENT = "linear-gradient(90deg, rgb(40,170,80), rgb(240,200,40), rgb(220,40,40))"


@dataclass(frozen=True)
class FitJob:
    """One fit to run: a frame's points (and segmented depth image) with an optional start."""

    kind: str  # "fit" (one frame, on request) or "track" (every new frame while playing)
    frame_index: int
    points: np.ndarray
    depth: Any
    init: np.ndarray | None
    #: track only: the viewer counts new tracks (tracking switched on, a new source)
    track_id: int = 0


class _TrackContinuity:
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


class ThreadFitRunner:
    """Runs fits with the injected backend in the calling (worker) thread."""

    def __init__(self, fit_frame: Callable[..., Any], tracker_factory, model):
        self._fit_frame = fit_frame
        self._tracker_factory = tracker_factory
        self._model = model
        self._tracker = None
        self._continuity = _TrackContinuity()

    def __call__(self, job: FitJob) -> Any:
        if job.kind == "track" and self._tracker_factory is not None:
            if self._continuity.reset_for(job) or self._tracker is None:
                self._tracker = self._tracker_factory(self._model)
            return self._tracker.update(job.points, job.depth)
        return self._fit_frame(job.points, self._model, depth=job.depth, init=job.init)

    def close(self) -> None:
        pass


class ProcessFitRunner:
    """Runs fits with handviz.fitting in a process of its own (``handviz.viewer.fitproc``).

    A fit is seconds of numpy and Python; in a thread it would take the interpreter lock from
    the viewer's event loop and slow every slider. The process keeps the tracker between frames
    and is started again if it dies.
    """

    def __init__(self, model):
        self._geometry = model.geometry.model_dump_json()
        self._lock = threading.Lock()
        self._proc: subprocess.Popen | None = None
        self._continuity = _TrackContinuity()
        self._closed = False

    def start(self) -> None:
        """Start the process now (its imports take a second or two)."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the viewer is stopping")
            if self._proc is not None and self._proc.poll() is None:
                return
            self._proc = subprocess.Popen(
                [sys.executable, "-c", "from handviz.viewer.fitproc import main; main()"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
            )
            self._continuity.forget()
            write_message(self._proc.stdin, self._geometry)

    def __call__(self, job: FitJob) -> Any:
        self.start()
        depth = pack_depth(job.depth)
        reset = job.kind == "track" and self._continuity.reset_for(job)
        proc = self._proc
        try:
            write_message(proc.stdin, (job.kind, job.points, depth, job.init, reset))
            ok, payload = read_message(proc.stdout)
        except (EOFError, OSError) as exc:
            self.close(final=False)  # the next fit starts a new process
            raise RuntimeError(f"the fitting process stopped ({exc})") from None
        if not ok:
            raise RuntimeError(payload)
        return payload

    def close(self, final: bool = True) -> None:
        """Stop the process; ``final``: for good (the viewer stops), else a fit restarts it."""
        with self._lock:
            proc, self._proc = self._proc, None
            self._closed = self._closed or final
        if proc is None:
            return
        try:
            write_message(proc.stdin, None)
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.terminate()  # a fit still running when the viewer stops
            proc.wait(timeout=2.0)
        proc.stdout.close()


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
        from handviz.model.parameters import theta_from_mapping

        theta = theta_from_mapping(theta)
    clamped, _ = clamp_theta(np.asarray(theta, dtype=float))
    return clamped


def status_text(job: FitJob, result: Any, wall_ms: float) -> str:
    what = "Tracked" if job.kind == "track" else "Fitted"
    mean = getattr(result, "residual_mean_mm", float("nan"))
    median = getattr(result, "residual_median_mm", float("nan"))
    ms = getattr(result, "time_ms", wall_ms)
    conv = "converged" if getattr(result, "converged", False) else "not converged"
    return (
        f"{what} frame {job.frame_index}: residual mean **{mean:.2f} mm**, "
        f"median {median:.2f} mm · {ms:.0f} ms · {conv} · {len(job.points):,} points"
    )


def legend_html(scale_mm: float) -> str:
    return (
        '<div style="font-size:0.8em;margin:0 0.5em">'
        "distance of each point to the model surface"
        f'<div style="height:10px;border-radius:3px;background:{SCALE_GRADIENT}"></div>'
        '<div style="display:flex;justify-content:space-between">'
        f"<span>0 mm</span><span>{scale_mm / 2:g} mm</span><span>≥ {scale_mm:g} mm</span>"
        "</div></div>"
    )


class FittingPanel:
    """Buttons, status line, colouring and ground-truth controls."""

    def __init__(self, gui: viser.GuiApi, available: bool, note: str | None):
        if note:
            self.note = gui.add_markdown(f"_{note}_")
        self.fit = gui.add_button("Fit this frame", icon=viser.Icon.TARGET, disabled=not available)
        self.from_current = gui.add_checkbox(
            "Start from the current pose",
            False,
            hint="Off: global search from nothing. On: refine the pose the sliders show",
        )
        self.track = gui.add_checkbox(
            "Track while playing", False, disabled=not available, hint="Fit every new frame"
        )
        self.status = gui.add_markdown("No fit yet." if available else "Fitting not available.")
        with gui.add_folder("Points coloured by distance"):
            self.colour = gui.add_checkbox("Colour by distance", True)
            self.scale = gui.add_slider(
                "Scale (mm)", min=2.0, max=50.0, step=1.0, initial_value=20.0
            )
            self.legend = gui.add_html(legend_html(self.scale.value))
            self.distance_text = gui.add_markdown("")
        with gui.add_folder("Ground truth"):
            self.truth = gui.add_checkbox("Show ground truth (ghost)", True)
            self.truth_text = gui.add_markdown("_This source has no ground truth._")
        self.scale.on_update(lambda e: setattr(self.legend, "content", legend_html(e.target.value)))
