"""The playback panel: a recording or a live source, played into the scene.

Two kinds of feed: a recording (seekable: len, [i], fps, optional ground-truth theta) and a
live source (frames as they come). A :class:`Player` thread shows frames on time: it skips
frames when it falls behind, never queues them. A source that fails mid-stream stops the
player with an error notice; the viewer keeps serving.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from handviz.fitting.observation import SegmentedDepth
from handviz.pipeline import segmented_depth

DEFAULT_MAX_POINTS = 20_000


@dataclass(frozen=True)
class Prepared:
    """A frame's points: thinned for drawing, and what the fitter gets."""

    points: np.ndarray  # (N, 3) world mm, drawn
    fit_points: np.ndarray  # (P, 3) world mm: the hand's points (every one) for the fitter
    fit_depth: SegmentedDepth | None
    note: str = ""  # e.g. why no hand was found


@dataclass(frozen=True)
class ViewFrame:
    """One frame as the viewer uses it."""

    index: int
    time_s: float
    points: np.ndarray  # (N, 3) world mm: what is drawn
    raw: Any  # the source's frame object (a DepthFrame)
    theta_truth: np.ndarray | None  # ground truth of this frame, if the recording has it
    fit_points: np.ndarray | None = None  # what a fit uses (default: ``points``)
    fit_depth: SegmentedDepth | None = None
    note: str = ""


class RecordingFeed:
    """A seekable recording: ``len(rec)``, ``rec[i]``, ``rec.fps``, optional ``rec.theta``."""

    live = False

    def __init__(self, recording: Any, name: str):
        self.recording = recording
        self.name = name
        self.n_frames = len(recording)
        self.fps = float(getattr(recording, "fps", 30.0) or 30.0)
        theta = getattr(recording, "theta", None)
        self.theta = None if theta is None else np.asarray(theta, dtype=float)
        self.intrinsics = getattr(recording, "intrinsics", None)

    def frame(self, i: int) -> Any:
        return self.recording[i]

    def truth(self, i: int) -> np.ndarray | None:
        return None if self.theta is None else self.theta[i]

    def close(self) -> None:
        close = getattr(self.recording, "close", None)
        if callable(close):
            close()


def _reader(source: Any) -> Callable[[], Any]:
    """The call that returns a live source's next frame (blocking)."""
    for name in ("read", "next_frame", "get_frame"):
        fn = getattr(source, name, None)
        if callable(fn):
            return fn
    iterator = iter(source)
    return lambda: next(iterator)


class LiveFeed:
    """A live source: frames as they come; ends on StopIteration, fails on any other error."""

    live = True

    def __init__(self, source: Any, name: str):
        self.source = source
        self.name = name
        self.n_frames = 0
        self.fps = float(getattr(source, "fps", 30.0) or 30.0)
        self.intrinsics = getattr(source, "intrinsics", None)
        self._read = _reader(source)
        self._count = 0
        self._t0: float | None = None

    def read(self) -> tuple[int, float, Any]:
        try:
            raw = self._read()
        except StopIteration:
            # handviz.depth's sources end a failed stream with StopIteration and keep the reason
            error = getattr(self.source, "error", None)
            if error is not None:
                raise error from None
            raise
        if raw is None:
            raise StopIteration
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        index = int(getattr(raw, "index", self._count))
        self._count += 1
        return index, float(getattr(raw, "timestamp", now - self._t0)), raw

    def close(self) -> None:
        for name in ("close", "stop"):
            fn = getattr(self.source, name, None)
            if callable(fn):
                fn()
                return


def thin(points: np.ndarray, max_points: int) -> np.ndarray:
    """Every k-th point, at most ``max_points`` (0: all): a still scene does not flicker."""
    if max_points > 0 and len(points) > max_points:
        points = points[:: int(np.ceil(len(points) / max_points))]
    return points


def all_points(raw: Any) -> np.ndarray:
    """Every world point (mm) of a frame: a DepthFrame's back-projection, or an array."""
    if isinstance(raw, np.ndarray):
        return raw.reshape(-1, 3)
    pts = raw.points
    return np.asarray(pts() if callable(pts) else pts).reshape(-1, 3)


def prepare_frame(
    raw: Any,
    segment_hand: Callable[[Any], Any] | None,
    hand_only: bool,
    max_points: int,
) -> Prepared:
    """Cut the hand out where asked and possible; thin the points for drawing.

    The fitter gets every point of the hand and the segmented depth image (as
    ``handviz fit`` gives them); without segmentation it gets the frame's points.
    """
    if hand_only and segment_hand is not None and hasattr(raw, "depth"):
        try:
            seg = segment_hand(raw)
        except Exception as exc:  # no hand in this frame: show it whole, say why
            pts = all_points(raw)
            return Prepared(thin(pts, max_points), np.zeros((0, 3)), None, f"no hand found: {exc}")
        hand = np.asarray(seg.points).reshape(-1, 3)
        depth = segmented_depth(seg, raw.intrinsics)
        return Prepared(thin(hand, max_points), hand, depth)
    pts = all_points(raw)
    return Prepared(thin(pts, max_points), pts, None)


def frame_points(raw, segment_hand, hand_only: bool, max_points: int) -> np.ndarray:
    """The drawn points of a frame (see :func:`prepare_frame`)."""
    return prepare_frame(raw, segment_hand, hand_only, max_points).points


class Player:
    """Plays a feed in a thread; ``on_frame`` gets each shown frame, ``on_error`` a failure."""

    def __init__(
        self,
        on_frame: Callable[[ViewFrame], None],
        on_error: Callable[[str, BaseException], None],
        prepare: Callable[[Any], Prepared | np.ndarray],
        on_state: Callable[[], None] = lambda: None,
    ):
        self._on_frame = on_frame
        self._on_error = on_error
        self._on_state = on_state
        self._prepare = prepare
        self._cond = threading.Condition()
        self.feed: RecordingFeed | LiveFeed | None = None
        self.playing = False
        self.loop = True
        self.speed = 1.0
        self.index = -1  # the frame on screen
        self._seek_to: int | None = None
        self._clock: tuple[float, int] = (0.0, 0)  # (monotonic time, index) playing started at
        self._stopped = False
        self.frames_shown = 0
        self._thread = threading.Thread(target=self._run, name="handviz-player", daemon=True)
        self._thread.start()

    # -- commands (any thread) --------------------------------------------------------------
    def load(self, feed: RecordingFeed | LiveFeed, play: bool = True) -> None:
        with self._cond:
            old, self.feed = self.feed, feed
            self.index = -1
            self.playing = play
            self._seek_to = None if feed.live else 0
            self._clock = (time.monotonic(), 0)
            self._cond.notify_all()
        if old is not None and old is not feed:
            _close_quietly(old)

    def unload(self) -> None:
        with self._cond:
            old, self.feed = self.feed, None
            self.playing = False
            self._cond.notify_all()
        if old is not None:
            _close_quietly(old)

    def play(self) -> None:
        with self._cond:
            if self.feed is None:
                return
            if not self.feed.live and self.index >= self.feed.n_frames - 1 and not self.loop:
                self._seek_to = 0  # at the end: play from the start
            self.playing = True
            self._clock = (time.monotonic(), max(self.index, 0))
            self._cond.notify_all()
        self._on_state()

    def pause(self) -> None:
        with self._cond:
            self.playing = False
            self._cond.notify_all()
        self._on_state()

    def seek(self, index: int) -> None:
        with self._cond:
            if self.feed is None or self.feed.live:
                return
            index = int(min(max(index, 0), self.feed.n_frames - 1))
            if index == self.index and self._seek_to is None:
                return
            self._seek_to = index
            self._clock = (time.monotonic(), index)
            self._cond.notify_all()

    def set_speed(self, speed: float) -> None:
        with self._cond:
            # restart the clock from the frame on screen so the change takes effect smoothly
            self._clock = (time.monotonic(), max(self.index, 0))
            self.speed = max(float(speed), 0.01)

    def refresh(self) -> None:
        """Show the current frame again (e.g. with other point options)."""
        with self._cond:
            if self.feed is not None and not self.feed.live and self.index >= 0:
                self._seek_to = self.index
                self._cond.notify_all()

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(timeout=3.0)
        if self.feed is not None:
            _close_quietly(self.feed)

    # -- the thread -----------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(
                    lambda: (
                        self._stopped
                        or (self.feed is not None and (self.playing or self._seek_to is not None))
                    )
                )
                if self._stopped:
                    return
                feed = self.feed
            try:
                if feed.live:
                    self._step_live(feed)
                else:
                    self._step_recording(feed)
            except Exception as exc:  # a failing source must not take the viewer down
                traceback.print_exc()
                with self._cond:
                    if self.feed is feed:
                        self.playing = False
                        self.feed = None
                _close_quietly(feed)
                self._on_error(feed.name, exc)
                self._on_state()

    def _step_recording(self, feed: RecordingFeed) -> None:
        with self._cond:
            if self._seek_to is not None:
                target, self._seek_to = self._seek_to, None
            else:
                t0, i0 = self._clock
                target = i0 + int((time.monotonic() - t0) * feed.fps * self.speed)
                if target >= feed.n_frames:
                    if self.loop:
                        target = 0
                        self._clock = (time.monotonic(), 0)
                    else:
                        target = feed.n_frames - 1
                        self.playing = False
                if target == self.index:
                    # wait for the next frame's time (or a command)
                    t0, i0 = self._clock
                    due = t0 + (self.index + 1 - i0) / (feed.fps * self.speed)
                    self._cond.wait(timeout=max(due - time.monotonic(), 0.0))
                    return
        self._show(feed, target, feed.frame(target), feed.truth(target))
        if not self.playing:
            self._on_state()

    def _step_live(self, feed: LiveFeed) -> None:
        try:
            index, t, raw = feed.read()
        except StopIteration:
            with self._cond:
                if self.feed is feed:
                    self.playing = False
            self._on_state()
            return
        with self._cond:
            if self.feed is not feed or not self.playing:
                return  # paused or replaced while we waited: drop the frame
        self._show(feed, index, raw, None, t)

    def _show(self, feed, index: int, raw: Any, truth, t: float | None = None) -> None:
        prepared = self._prepare(raw)
        if not isinstance(prepared, Prepared):
            prepared = Prepared(prepared, prepared, None)
        if t is None:
            t = float(getattr(raw, "timestamp", index / feed.fps))
        if truth is None and getattr(raw, "theta", None) is not None:
            truth = np.asarray(raw.theta, dtype=float)
        with self._cond:
            if self.feed is not feed:
                return
            self.index = index
        self.frames_shown += 1
        self._on_frame(
            ViewFrame(
                index,
                t,
                prepared.points,
                raw,
                truth,
                prepared.fit_points,
                prepared.fit_depth,
                prepared.note,
            )
        )


def _close_quietly(feed) -> None:
    try:
        feed.close()
    except Exception:
        traceback.print_exc()


class PlaybackPanel:
    """Source, play and pause, scrubber, speed, loop, and what is on screen."""

    def __init__(
        self,
        gui: viser.GuiApi,
        open_choice: Callable[[str], None],
        choices: list[str],
        depth_note: str | None,
    ):
        self._open_choice = open_choice
        self.player: Player | None = None
        if depth_note:
            self.note = gui.add_markdown(f"_{depth_note}_")
        options = choices or ["(none)"]
        self.source = gui.add_dropdown("Source", options=options, initial_value=options[0])
        self.path = gui.add_text("Recording path", "", hint="A recording file; then Open")
        self.open = gui.add_button("Open", disabled=depth_note is not None)
        self.open.on_click(self._on_open)
        with gui.add_folder(None):
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, disabled=True)
        self.frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0, disabled=True)
        self.speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.05, initial_value=1.0)
        self.loop = gui.add_checkbox("Loop", True)
        self.status = gui.add_markdown("No frames yet.")
        self.play.on_click(lambda e: self.player and self.player.play())
        self.pause.on_click(lambda e: self.player and self.player.pause())
        self.frame.on_update(self._on_scrub)
        self.speed.on_update(lambda e: self.player and self.player.set_speed(e.target.value))
        self.loop.on_update(self._on_loop)

    def attach(self, player: Player) -> None:
        self.player = player
        player.loop = bool(self.loop.value)
        player.speed = float(self.speed.value)

    def _on_open(self, event) -> None:
        choice = self.path.value.strip() or self.source.value
        self._open_choice(choice)

    def _on_scrub(self, event) -> None:
        if event.client is None or self.player is None:
            return  # the player moved the scrubber
        self.player.seek(int(event.target.value))

    def _on_loop(self, event) -> None:
        if self.player is not None:
            self.player.loop = bool(event.target.value)

    def feed_loaded(self, feed) -> None:
        live = feed.live
        self.play.disabled = self.pause.disabled = False
        self.frame.disabled = live
        if not live:
            self.frame.max = max(feed.n_frames - 1, 1)
        self.frame.value = 0
        self.status.content = f"Opened **{feed.name}**" + (
            " (live)" if live else f": {feed.n_frames} frames at {feed.fps:g} fps"
        )

    def feed_closed(self, message: str) -> None:
        self.play.disabled = self.pause.disabled = True
        self.frame.disabled = True
        self.status.content = message

    def frame_shown(self, feed, frame: ViewFrame, playing: bool) -> None:
        if not feed.live and self.frame.value != frame.index:
            self.frame.value = frame.index
        total = "" if feed.live else f" / {feed.n_frames - 1}"
        state = "playing" if playing else "paused"
        note = f" · _{frame.note}_" if frame.note else ""
        self.status.content = (
            f"**{feed.name}**: frame {frame.index}{total} · {frame.time_s:.3f} s · "
            f"{len(frame.points):,} points shown · {state}{note}"
        )
