"""The fitting panel: fit this frame, track while playing, and the fit against ground truth.

Fits run in the fitting process, one at a time (:mod:`handviz.viewer.fitjobs`,
:mod:`handviz.viewer.fitproc`). The result goes into the shared pose, so it moves the sliders
for everyone and a person can inspect and correct it. The panel says which frame was fitted,
compares that frame's ground truth with the fitted pose, and, while tracking, how far behind
the playback the fits are and how many frames they skipped.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from handviz.model import HandModel
from handviz.model.fingers import FINGERTIPS, JOINT_NAMES
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.feeds import Feed, ViewFrame
from handviz.viewer.fitjobs import FitJob, FitProcessLost, FitWorker, RunnerEvent, result_theta
from handviz.viewer.pointing import HandPointer
from handviz.viewer.session import reason
from handviz.viewer.state import PANELS_EVERY_S
from handviz.viewer.verdict import verdict_badge

_TIPS = [JOINT_NAMES.index(tip) for tip in FINGERTIPS]


def status_text(job: FitJob, result: Any, wall_ms: float) -> str:
    what = "Tracked" if job.kind == "track" else "Fitted"
    mean = getattr(result, "residual_mean_mm", float("nan"))
    median = getattr(result, "residual_median_mm", float("nan"))
    ms = getattr(result, "time_ms", wall_ms)
    conv = "converged" if getattr(result, "converged", False) else "not converged"
    kept = f" · kept near where you put them: {', '.join(job.targets)}" if job.targets else ""
    return (
        f"{what} frame {job.frame_index}: residual mean **{mean:.2f} mm**, "
        f"median {median:.2f} mm · {ms:.0f} ms · {conv} · {len(job.points):,} points{kept}"
    )


@dataclass(frozen=True)
class Fitted:
    """The fit the pose shows: of which frame, with that frame's ground truth."""

    frame_index: int
    truth: np.ndarray | None
    theta: np.ndarray
    truth_side: str = "right"


class TrackingStats:
    """While tracking: frames shown and fitted, and the rates of both over a few seconds."""

    WINDOW_S = 3.0

    def __init__(self):
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self.skipped = 0
            self._shown: deque[float] = deque()
            self._fitted: deque[float] = deque()
            self._skips: deque[float] = deque()

    def _add(self, times: deque[float]) -> None:
        now = time.monotonic()
        times.append(now)
        while times and times[0] < now - self.WINDOW_S:
            times.popleft()

    def shown(self, outcome: str) -> None:
        """A frame was shown and handed to the worker (``outcome`` of the submit)."""
        with self._lock:
            self._add(self._shown)
            if outcome in ("replaced", "busy"):  # a waiting frame was dropped, or this one
                self.skipped += 1
                self._add(self._skips)

    def fitted(self) -> None:
        with self._lock:
            self._add(self._fitted)

    def rates(self) -> tuple[float, float, int]:
        """(frames shown per second, fits per second, frames skipped) over the window."""
        with self._lock:
            now = time.monotonic()
            recent = [t for t in self._skips if t >= now - self.WINDOW_S]
            return len(self._shown) / self.WINDOW_S, len(self._fitted) / self.WINDOW_S, len(recent)


class FitPanel(Panel):
    """Buttons, status lines and the ground-truth comparison."""

    title = "Fit"
    help = (
        "Fits the model to the frame's hand points (a global search, about half a second), or "
        "tracks every frame while playing. **Try:** press *Fit this frame*, then compare the "
        "model with the blue wireframe ghost (the frame's ground truth)."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        gui = ctx.gui
        #: a new track starts with tracking switched on, a new source or the other side
        self._track_id = 0
        self._fitted: Fitted | None = None
        self.stats = TrackingStats()
        #: frames the playback was ahead of the last tracked frame when its fit came back
        self.behind: int | None = None
        self.fit = gui.add_button("Fit this frame", icon=viser.Icon.TARGET)
        self.from_current = gui.add_checkbox(
            "Start from the current pose",
            False,
            hint="Off: global search from nothing. On: refine the pose the sliders show",
        )
        self.refine = gui.add_button(
            "Refine from here",
            icon=viser.Icon.ADJUSTMENTS,
            hint=(
                "A local fit of the frame on screen from the pose shown; the joints you "
                "dragged stay near where you put them unless the points say otherwise"
            ),
        )
        self.track = gui.add_checkbox("Track while playing", False, hint="Fit every new frame")
        self.status = gui.add_markdown("No fit yet.")
        #: how far to trust the fit shown: its verdict, coloured, and the reason in words
        self.verdict = gui.add_html("")
        self.tracking = gui.add_markdown("")
        self.pointer = HandPointer(ctx)  # "the hand is here": a click on the points
        with gui.add_folder("Ground truth"):
            self.truth = gui.add_checkbox("Show ground truth (ghost)", True)
            self.truth_text = gui.add_markdown("_This source has no ground truth._")

        self.runner = ctx.backends.fit_runner(ctx.model, self._runner_event)
        self.worker = FitWorker(self.runner, self._fit_done, self._fit_failed)
        self.fit.on_click(lambda event: self.fit_current(event.client))
        self.refine.on_click(lambda event: self.fit_current(event.client, refine=True))
        self.track.on_update(self._on_track_toggle)
        self.truth.on_update(lambda e: self._show_truth())
        ctx.session.on_frame(self._frame_shown)
        ctx.session.on_feed(self._feed_changed)
        ctx.on_model(self._model_changed)
        ctx.store.subscribe(self._pose_changed, PANELS_EVERY_S)
        # the fitting process starts (and warms up) when the first tab opens, not before:
        # an idle server costs nothing
        ctx.server.on_client_connect(lambda client: self._start_runner())

    def close(self) -> None:
        self.worker.stop()
        self.runner.close()

    def _start_runner(self) -> None:
        try:
            self.runner.start()
        except RuntimeError:
            pass  # the viewer is stopping

    # -- fitting ----------------------------------------------------------------------------
    def fit_current(self, client: viser.ClientHandle | None = None, refine: bool = False) -> str:
        """Fit the frame on screen in the worker: "started", "busy", "no frame" or "no points".

        A recording that plays pauses on that frame: the fit is seen against its own points.
        ``refine``: a local fit from the pose shown, with the dragged joints as soft targets
        where they are now ("Refine from here").
        """
        session = self.ctx.session
        frame = session.current
        if frame is None:
            self.ctx.notify(client, "Nothing to fit", "Open a recording or a source first.")
            return "no frame"
        if frame.no_hand:
            self.status.content = f"Frame {frame.index}: {frame.note}."
            return "no points"
        if self.worker.busy:
            self.status.content = "A fit is already running; wait for it to finish."
            return "busy"
        if self.ctx.player.playing:
            session.pause_at(frame)
        theta = self.ctx.store.theta
        init = theta if self.from_current.value or refine else None
        targets = self.ctx.placed.targets(self.ctx.model, theta) if refine else None
        job = self._job("fit", frame, init, targets)
        outcome = self.worker.submit(job)
        if outcome == "busy":
            self.status.content = "A fit is already running; wait for it to finish."
        else:
            kept = f", keeping {', '.join(targets)} near where you put them" if targets else ""
            what = "Refining" if refine else "Fitting"
            self.status.content = f"{what} frame {frame.index} ({len(job.points):,} points){kept}…"
        return outcome

    def _job(
        self,
        kind: str,
        frame: ViewFrame,
        init: np.ndarray | None,
        targets: dict[str, np.ndarray] | None = None,
    ) -> FitJob:
        points, depth = frame.fit_input()
        return FitJob(
            kind,
            frame.index,
            points,
            depth,
            init,
            track_id=self._track_id,
            truth=frame.theta_truth,
            truth_side=frame.truth_side,
            side=self.ctx.store.side,
            targets=targets or None,
        )

    def _on_track_toggle(self, event: viser.GuiEvent) -> None:
        self._track_id += 1
        self.stats.reset()
        self.tracking.content = ""
        frame = self.ctx.session.current
        if event.target.value and frame is not None and not self.ctx.player.playing:
            self.worker.submit(self._job("track", frame, None))

    def _feed_changed(self, feed: Feed | None, message: str) -> None:
        self._track_id += 1
        self.stats.reset()

    def _model_changed(self, model: HandModel) -> None:
        self._track_id += 1  # the other hand: tracking starts again

    def _frame_shown(self, frame: ViewFrame) -> None:
        self._show_truth()
        if self.track.value and not frame.no_hand:
            self.stats.shown(self.worker.submit(self._job("track", frame, None)))

    def _fit_done(self, job: FitJob, result: Any, wall_ms: float) -> None:
        theta = result_theta(result)
        self._fitted = Fitted(job.frame_index, job.truth, theta, job.truth_side)
        # a fit is one step; so is a whole run of tracking (one undo goes back before it)
        gesture = ("track", job.track_id) if job.kind == "track" else None
        self.ctx.store.set(theta, "fit", gesture=gesture)
        self.status.content = status_text(job, result, wall_ms)
        self.verdict.content = verdict_badge(result, job.frame_index)
        if job.kind == "track":
            self.stats.fitted()
            self.tracking.content = self._tracking_text(job)
        self._truth_text()

    def _tracking_text(self, job: FitJob) -> str:
        session = self.ctx.session
        frame, feed = session.current, session.feed
        behind = 0 if frame is None else frame.index - job.frame_index
        if behind < 0 and feed is not None and not feed.live:
            behind += feed.n_frames  # the recording looped since
        self.behind = behind
        shown, fits, skipped = self.stats.rates()
        lag = f"**{behind} frame{'s' if behind != 1 else ''} behind** the playback"
        text = f"Tracking: fitted frame {job.frame_index}, {lag}"
        if frame is not None:
            text += f" (frame {frame.index} on screen)"
        if skipped:
            return text + (
                f". **Fitting cannot keep up** with the playback: {self.stats.skipped} frames "
                f"skipped so far ({fits:.0f} fits/s for {shown:.0f} frames/s)."
            )
        return text + f". Fitting keeps up ({fits:.0f} fits/s)."

    def _fit_failed(self, job: FitJob, exc: BaseException) -> None:
        if isinstance(exc, FitProcessLost) and exc.reported:
            return  # the runner's "stopped" event told every tab
        self.status.content = f"Fit of frame {job.frame_index} failed: {reason(exc)}"
        self.verdict.content = ""
        if job.kind == "fit" or isinstance(exc, FitProcessLost):
            self.ctx.notify(None, f"Fit of frame {job.frame_index} failed", reason(exc))

    def _runner_event(self, event: RunnerEvent) -> None:
        if event.kind == "ready":
            if self.status.content.endswith("starting…"):
                self.status.content += " **A new fitting process is ready.**"
            return
        self._track_id += 1  # the new process has no tracker: tracking starts again
        if "before it was ready" in event.detail:
            title, body = (
                "Fitting not available",
                (
                    f"The fitting process stopped ({event.detail}); see the server's output. "
                    "The next fit tries again."
                ),
            )
            self.status.content = f"_{body}_"
        elif event.lost is not None:
            n = event.lost.frame_index
            title = f"Fit of frame {n} lost"
            body = (
                f"The fitting process stopped ({event.detail}) during the fit of frame {n}: "
                "that fit is lost. A new process is starting; it is ready in a few seconds."
            )
            self.status.content = f"Fit of frame {n} **lost**: the fitting process stopped. " + (
                "A new one is starting…"
            )
        else:
            title = "The fitting process stopped"
            body = (
                f"It stopped ({event.detail}) between fits. A new process is starting; it is "
                "ready in a few seconds."
            )
            last = self._fitted
            shown = f" The pose shown is the fit of frame {last.frame_index}." if last else ""
            self.status.content = (
                f"The fitting process stopped ({event.detail}).{shown} A new one is starting…"
            )
        self.ctx.notify(None, title, body)

    # -- ground truth -----------------------------------------------------------------------
    def _pose_changed(self, theta: np.ndarray, source: str) -> None:
        if source != "fit":
            self._fitted = None  # a pose edited by hand is no fit of any frame
        if self.ctx.session.current is not None:
            self._truth_text()

    def _show_truth(self) -> None:
        frame = self.ctx.session.current
        truth = None if frame is None else frame.theta_truth
        show = truth is not None and self.truth.value
        self.ctx.scene.show_ghost(truth if show else None, frame.truth_side if show else "right")
        self._truth_text()

    def _truth_text(self) -> None:
        """The pose against ground truth: a fit's against the fitted frame's, a pose set by
        hand against the frame on screen's."""
        fitted, frame = self._fitted, self.ctx.session.current
        if fitted is not None:
            index, truth, side = fitted.frame_index, fitted.truth, fitted.truth_side
            what = "Fitted pose"
        elif frame is not None:
            index, truth, side = frame.index, frame.theta_truth, frame.truth_side
            what = "Pose"
        else:
            return
        if truth is None:
            self.truth_text.content = f"_Frame {index} has no ground truth._"
            return
        model = self.ctx.model
        err = np.linalg.norm(
            model.with_side(side).forward(truth, clamp=True).joint_array
            - model.forward(self.ctx.store.theta).joint_array,
            axis=1,
        )
        self.truth_text.content = (
            f"{what} vs ground truth of frame {index}: mean joint error "
            f"**{err.mean():.1f} mm**, fingertips {err[_TIPS].mean():.1f} mm"
        )
