"""The session every tab shares: the feed being played and the frame on screen, and notices.

:class:`Session` opens recordings and live sources, holds the player and tells its listeners
(the panels) about each frame shown, each feed opened or closed, and play/pause changes. It
keeps the prepared frames of a recording, so a looping recording is segmented once. While no
tab is open the player plays nothing (``idle_without_tabs``): an idle server costs nothing.
"""

from __future__ import annotations

import dataclasses
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from handviz.depth.sources import LIVE_SOURCE_NAMES
from handviz.model.parameters import N_PARAMETERS
from handviz.pipeline.frame import hand_pixel
from handviz.viewer.backends import Backends
from handviz.viewer.feeds import (
    DEFAULT_MAX_POINTS,
    DEMO_DIR,
    Feed,
    LiveFeed,
    Prepared,
    RecordingFeed,
    ViewFrame,
    demo_recordings,
    prepare_frame,
)
from handviz.viewer.player import Player
from handviz.viewer.state import PoseStore

#: memory for the prepared frames of one recording (a demo frame: about 0.4 MB)
PREPARED_CACHE_BYTES = 256 * 2**20

FrameListener = Callable[[ViewFrame], None]
#: a feed opened (the feed, "") or closed (None, why)
FeedListener = Callable[[Feed | None, str], None]


def reason(exc: BaseException) -> str:
    """An exception as one sentence for a notice."""
    text = str(exc).strip() or type(exc).__name__
    return text if text.endswith(".") else text + "."


class Notices:
    """Error notices in the tabs; kept ones are shown again to tabs opened later."""

    def __init__(self, server: viser.ViserServer):
        self._server = server
        self._kept: list[tuple[str, str]] = []
        server.on_client_connect(self._replay)

    def notify(self, client: viser.ClientHandle | None, title: str, body: str) -> None:
        """An error notice in one tab (``client``) or in every tab (None)."""
        clients = [client] if client is not None else list(self._server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, color="red", with_close_button=True)
            except Exception:  # the tab may have closed meanwhile
                pass

    def keep(self, title: str, body: str) -> None:
        """A notice every tab sees, including tabs opened later (e.g. a recording not loaded)."""
        self._kept.append((title, body))
        self.notify(None, title, body)

    @property
    def kept(self) -> list[tuple[str, str]]:
        """(title, body) of the kept notices, oldest first."""
        return list(self._kept)

    def _replay(self, client: viser.ClientHandle) -> None:
        for title, body in self._kept:
            self.notify(client, title, body)


@dataclass(frozen=True)
class HandAt:
    """Where the user said the hand is: a pixel of a frame, and its world point (mm)."""

    pixel: tuple[float, float]
    point: np.ndarray
    frame_index: int


class Session:
    """The feed, the frame on screen and the home pose, shared by every tab."""

    def __init__(
        self,
        server: viser.ViserServer,
        store: PoseStore,
        backends: Backends,
        notices: Notices,
        demo_dir: Path = DEMO_DIR,
        idle_without_tabs: bool = True,
    ):
        self._store = store
        self._backends = backends
        self._notices = notices
        self.demo_dir = demo_dir
        self.feed: Feed | None = None
        self.current: ViewFrame | None = None
        #: where the hand starts (and Reset puts it): the feed's hand, fingers straight
        self.home = np.zeros(N_PARAMETERS)
        #: how frames are prepared (the View panel's options)
        self.hand_only = True
        self.max_points = DEFAULT_MAX_POINTS
        #: where the user said the hand is (the Fit tab): frames are cut around it
        self.hand_at: HandAt | None = None
        self._frame_listeners: list[FrameListener] = []
        self._feed_listeners: list[FeedListener] = []
        self._state_listeners: list[Callable[[], None]] = []
        self._cache_lock = threading.Lock()
        self._cache: dict[tuple[int, bool, int], Prepared] = {}
        self._cache_feed: Feed | None = None
        self._cache_bytes = 0
        self.player = Player(
            on_frame=self._frame_arrived,
            on_error=self._source_failed,
            prepare=self.prepare,
            on_state=self._state_changed,
            watched=not idle_without_tabs,
        )
        self._tabs: set[int] = set()
        self._tabs_lock = threading.Lock()
        if idle_without_tabs:
            server.on_client_connect(lambda client: self._watch(client.client_id, True))
            server.on_client_disconnect(lambda client: self._watch(client.client_id, False))

    def _watch(self, client_id: int, connected: bool) -> None:
        with self._tabs_lock:
            (self._tabs.add if connected else self._tabs.discard)(client_id)
            self.player.set_watched(bool(self._tabs))

    # -- listeners ------------------------------------------------------------------------
    def on_frame(self, listener: FrameListener) -> None:
        """``listener(frame)`` for each frame shown, in the player's thread."""
        self._frame_listeners.append(listener)

    def on_feed(self, listener: FeedListener) -> None:
        self._feed_listeners.append(listener)

    def on_state(self, listener: Callable[[], None]) -> None:
        """``listener()`` when playing starts or stops."""
        self._state_listeners.append(listener)

    def _tell(self, listeners: list, *args) -> None:
        for listener in listeners:
            try:
                listener(*args)
            except Exception:  # one broken panel must not stop the others
                traceback.print_exc()

    # -- sources --------------------------------------------------------------------------
    def source_choices(self) -> list[str]:
        return [p.name for p in demo_recordings(self.demo_dir)] + list(LIVE_SOURCE_NAMES)

    def open(self, choice: str, play: bool = True) -> bool:
        """Open a demo recording (by file name), a live source by name, or a recording path."""
        if choice in LIVE_SOURCE_NAMES:
            return self.open_source(choice)
        path = Path(choice)
        if not path.exists() and (self.demo_dir / choice).exists():
            path = self.demo_dir / choice
        return self.open_recording(path, play)

    def open_recording(self, path: str | Path, play: bool = True) -> bool:
        """Show a recording from its first frame, playing or paused; False (and a notice every
        tab sees) if it does not load."""
        try:
            recording = self._backends.open_recording(str(path))
        except Exception as exc:
            self._notices.keep(f"Recording not loaded: {path}", reason(exc))
            return False
        self.load_feed(RecordingFeed(recording, Path(path).name, Path(path)), play)
        return True

    def open_source(self, name: str) -> bool:
        try:
            source = self._backends.open_source(name)
        except Exception as exc:
            self._notices.keep(f"Source {name!r} not opened", reason(exc))
            return False
        self.load_feed(LiveFeed(source, name))
        return True

    def load_feed(self, feed: Feed, play: bool = True) -> None:
        """Show a feed (recording or live); recordings start at frame 0."""
        with self._cache_lock:
            self._cache, self._cache_feed, self._cache_bytes = {}, feed, 0
        self.feed = feed
        self.hand_at = None  # another scene
        self._home_from(feed)
        self._tell(self._feed_listeners, feed, "")
        self.player.load(feed, play=play)

    def _home_from(self, feed: Feed) -> None:
        """Put the hand where the feed's hand is (if nobody has posed it yet)."""
        if feed.live:
            return
        try:
            truth = feed.truth(0)
            if truth is not None:
                wrist = np.asarray(truth[:3], dtype=float)
            else:
                points = self.prepare(feed.frame(0), feed, 0).points
                if len(points) == 0:
                    return
                wrist = np.median(points, axis=0) - np.array([0.0, 90.0, 0.0])
        except Exception:
            traceback.print_exc()
            return
        self.home = np.zeros(N_PARAMETERS)
        self.home[:3] = wrist
        if not self._store.theta[3:].any():  # nobody has posed the hand yet
            self._store.set(self.home, "home", step=False)  # not an edit

    # -- frames ---------------------------------------------------------------------------
    def prepare(self, raw: Any, feed: Feed, index: int) -> Prepared:
        """A frame cut and thinned as the View panel asks (the hand at the point the user
        gave, if any); a recording's are kept."""
        at = self.hand_at
        key = (index, self.hand_only, self.max_points, None if at is None else at.pixel)
        if not feed.live:
            with self._cache_lock:
                kept = self._cache.get(key) if feed is self._cache_feed else None
            if kept is not None:
                return kept
        prepared = prepare_frame(raw, self._backends.segment_hand, key[1], key[2], key[3])
        if not feed.live:
            with self._cache_lock:
                if feed is self._cache_feed and (
                    self._cache_bytes + prepared.nbytes <= PREPARED_CACHE_BYTES
                ):
                    self._cache[key] = prepared
                    self._cache_bytes += prepared.nbytes
        return prepared

    def refresh(self) -> None:
        """Show the frame on screen again (other point options)."""
        self.player.refresh()

    def pause_at(self, frame: ViewFrame) -> None:
        """Pause with ``frame`` on screen (a recording goes back to it if it moved on)."""
        self.player.pause_at(frame.index)

    def point_at(self, pixel: tuple[float, float], point: np.ndarray) -> ViewFrame:
        """The hand is at ``pixel`` (its world ``point``) of the frame on screen: that frame is
        cut around it and shown again at once (so the next fit gets that hand), and each new
        frame looks for the hand where the last one found it. A ValueError, and nothing
        changed, when there is no frame with a depth image or no hand at that pixel."""
        frame, feed = self.current, self.feed
        if frame is None or feed is None:
            raise ValueError("there is no frame on screen: open a recording or a source first")
        if not hasattr(frame.raw, "depth"):
            raise ValueError(
                "this source's frames are points without a depth image: there is nothing to "
                "cut around a point"
            )
        before = self.hand_at
        self.hand_at = HandAt(tuple(float(c) for c in pixel), np.asarray(point), frame.index)
        shown = self._show_again(frame, feed)
        if shown.hand is None:
            self.hand_at = before
            self._show_again(frame, feed)
            raise ValueError(shown.note)
        return shown

    def clear_hand_at(self) -> None:
        """Forget the point: the segmentation finds the hand by itself again."""
        self.hand_at = None
        frame, feed = self.current, self.feed
        if frame is not None and feed is not None:
            self._show_again(frame, feed)

    def _show_again(self, frame: ViewFrame, feed: Feed) -> ViewFrame:
        p = self.prepare(frame.raw, feed, frame.index)
        shown = dataclasses.replace(frame, points=p.points, hand=p.hand, note=p.note)
        self._frame_arrived(shown)
        return shown

    def _frame_arrived(self, frame: ViewFrame) -> None:
        at = self.hand_at
        if at is not None and frame.hand is not None and frame.index != at.frame_index:
            # a new frame: look for the hand next where it is in this one
            intr = frame.raw.intrinsics
            centre = frame.hand.points.mean(axis=0)
            self.hand_at = HandAt(hand_pixel(frame.hand, intr), centre, frame.index)
        self.current = frame
        self._tell(self._frame_listeners, frame)

    def _source_failed(self, name: str, exc: BaseException) -> None:
        self._notices.notify(
            None, f"Source {name!r} stopped", reason(exc) + " The viewer keeps serving."
        )
        self.feed = None
        self._tell(self._feed_listeners, None, f"**{name}** stopped: {reason(exc)}")

    def _state_changed(self) -> None:
        self._tell(self._state_listeners)

    def close(self) -> None:
        self.player.stop()
