"""The player: a thread that shows a feed's frames on time.

It skips frames when it falls behind, never queues them. A source that fails mid-stream stops
the player with an error (``on_error``); the viewer keeps serving. While nobody watches (no tab
is open, :meth:`Player.set_watched`) it plays nothing: a seek still shows its frame.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from handviz.viewer.feeds import Feed, LiveFeed, Prepared, RecordingFeed, ViewFrame


class Player:
    """Plays a feed in a thread; ``on_frame`` gets each shown frame, ``on_error`` a failure."""

    def __init__(
        self,
        on_frame: Callable[[ViewFrame], None],
        on_error: Callable[[str, BaseException], None],
        prepare: Callable[[Any, Feed, int], Prepared | np.ndarray],
        on_state: Callable[[], None] = lambda: None,
        watched: bool = True,
    ):
        self._on_frame = on_frame
        self._on_error = on_error
        self._on_state = on_state
        self._prepare = prepare
        self._cond = threading.Condition()
        self.feed: Feed | None = None
        self.playing = False
        self.watched = watched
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
    def load(self, feed: Feed, play: bool = True) -> None:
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

    def pause_at(self, index: int) -> None:
        """Pause with frame ``index`` of a recording on screen (shown again if it moved on)."""
        with self._cond:
            self.playing = False
            if self.feed is not None and not self.feed.live and index != self.index:
                self._seek_to = int(index)
            self._cond.notify_all()
        self._on_state()

    def set_watched(self, watched: bool) -> None:
        """Whether anybody watches: while nobody does, playing shows no frames."""
        with self._cond:
            if watched and not self.watched:
                self._clock = (time.monotonic(), max(self.index, 0))  # go on from here
            self.watched = watched
            self._cond.notify_all()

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
    def _has_work(self) -> bool:
        if self.feed is None:
            return False
        return self._seek_to is not None or (self.playing and self.watched)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopped or self._has_work())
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
            seeking = self._seek_to is not None
            if seeking:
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
                        seeking = True  # the last frame is shown, though playing stopped
                if target == self.index:
                    # wait for the next frame's time (or a command)
                    t0, i0 = self._clock
                    due = t0 + (self.index + 1 - i0) / (feed.fps * self.speed)
                    self._cond.wait(timeout=max(due - time.monotonic(), 0.0))
                    return
        self._show(feed, target, feed.frame(target), feed.truth(target), seeking=seeking)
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
        self._show(feed, index, raw, None, t)

    def _still_wanted(self, feed: Feed, seeking: bool) -> bool:
        """Whether a frame read or prepared meanwhile is still to be shown: not if the feed
        was replaced, or (unless sought) if playing was paused or a seek came."""
        with self._cond:
            if self.feed is not feed:
                return False
            return seeking or (self.playing and self._seek_to is None)

    def _show(
        self, feed: Feed, index: int, raw: Any, truth, t: float | None = None, seeking=False
    ) -> None:
        if not self._still_wanted(feed, seeking):
            return
        prepared = self._prepare(raw, feed, index)
        if not isinstance(prepared, Prepared):
            prepared = Prepared(prepared)
        if t is None:
            t = float(getattr(raw, "timestamp", index / feed.fps))
        if truth is None and getattr(raw, "theta", None) is not None:
            truth = np.asarray(raw.theta, dtype=float)
        with self._cond:
            if not self._still_wanted(feed, seeking):
                return
            self.index = index
        self.frames_shown += 1
        p = prepared
        side = feed.truth_side(index)
        self._on_frame(ViewFrame(index, t, p.points, raw, truth, p.hand, p.note, side))


def _close_quietly(feed: Feed) -> None:
    try:
        feed.close()
    except Exception:
        traceback.print_exc()
