"""The keyframe timeline: the animation being edited, the time shown, and playing it.

One :class:`Timeline` per server, as there is one pose: every tab edits and plays the same keys.
The animation itself is :class:`handviz.animation.Animation` (immutable; each edit makes a new
one): between keys the palm turns by slerp and the rest follows a shape-preserving cubic, never
outside a range. The time shown is a frame's, ``k / fps``, and its pose is the animation's
sample there. Samples are taken a block of frames at a time and kept until the keys change:
one sample alone costs as much as a block (the nearest in-range palm orientation is searched
for a batch at once), and a loop played again costs nothing.

Playing runs in a thread of its own that sleeps while paused. It shows the frame due by the
clock and skips frames it is late for, never queues them. The poses it shows go to the store
with the source :data:`PLAYING` ("animation"): a playing animation and a scrub are not edits
of the pose, while showing a key (:data:`KEY`) is.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from collections.abc import Callable, Sequence

import numpy as np

from handviz.animation import DEFAULT_FPS, Animation, AnimationError
from handviz.animation.keyframes import check_fps, key_label
from handviz.viewer.state import STREAMING

#: the store's source for poses of the animation as it plays or is scrubbed (the store's
#: streaming source: the hand follows every frame, the panels a few times a second)
PLAYING = STREAMING
#: the store's source for a key's pose shown on request (a key chosen, an animation loaded)
KEY = "animation key"
#: frames sampled at once (one second at 30 fps)
BLOCK = 30
#: the timeline is at least this long (s), and reaches a second past the last key, so that a
#: key can be added after it
MIN_SPAN_S = 2.0

#: ``show(theta, t, source)``: put the pose of time ``t`` on screen
Show = Callable[[np.ndarray, float, str], None]


class Timeline:
    """The keys (an :class:`Animation`, None before the first key), the time shown, and
    play, pause, loop. ``show`` puts each pose on screen; listeners hear of changes of the keys
    and of playing ("keys", "state"). Safe to use from any thread."""

    def __init__(self, show: Show, fps: float = DEFAULT_FPS, side: str = "right"):
        self._show = show
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._show_lock = threading.RLock()  # one pose shown at a time, in order
        self._animation: Animation | None = None
        self._fps = float(fps)
        self._side = side
        self._blocks: dict[int, np.ndarray] = {}
        self.time = 0.0
        self.playing = False
        self.loop = True
        self._frame = 0  # the frame shown, k: time = k / fps
        self._clock = (0.0, 0)  # (monotonic time, frame) playing started at
        self._listeners: list[Callable[[str], None]] = []
        self._stopped = False
        self.frames_shown = 0
        self._thread = threading.Thread(target=self._run, name="handviz-timeline", daemon=True)
        self._thread.start()

    # -- what it holds --------------------------------------------------------------------
    @property
    def animation(self) -> Animation | None:
        return self._animation

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def side(self) -> str:
        return self._side

    @property
    def duration(self) -> float:
        """Seconds from 0 to the last key (0 without keys)."""
        anim = self._animation
        return 0.0 if anim is None else anim.duration

    @property
    def span(self) -> float:
        """How far the time can be moved (s): a second past the last key, at least 2 s."""
        return max(MIN_SPAN_S, math.ceil(self.duration + 1.0))

    @property
    def last_frame(self) -> int:
        """The last frame played, ``floor(duration * fps)``."""
        return math.floor(self.duration * self._fps + 1e-9)

    def subscribe(self, listener: Callable[[str], None]) -> None:
        """``listener(what)`` after a change: "keys" (keys, fps, a file) or "state" (play,
        pause, loop)."""
        self._listeners.append(listener)

    def _tell(self, what: str) -> None:
        for listener in self._listeners:
            try:
                listener(what)
            except Exception:  # one broken view must not stop the others
                traceback.print_exc()

    # -- the keys -------------------------------------------------------------------------
    def _set(self, animation: Animation | None) -> None:
        with self._lock:
            self._animation = animation
            if animation is not None:
                self._fps, self._side = animation.fps, animation.side
            self._blocks = {}
            if self.time > self.span:
                self._frame = math.floor(self.span * self._fps + 1e-9)
                self.time = self._frame / self._fps
            stopped = self.playing and self.last_frame == 0  # nothing left to play
            if stopped:
                self.playing = False
            self._cond.notify_all()
        self._tell("keys")
        if stopped:
            self._tell("state")

    def key_index(self, t: float) -> int | None:
        """The index of the key at time ``t``, if there is one."""
        anim = self._animation
        if anim is None:
            return None
        hit = np.flatnonzero(anim.times == t)
        return int(hit[0]) if hit.size else None

    def add_key(self, theta: np.ndarray, t: float | None = None) -> int:
        """The pose as a key at ``t`` (default: the time shown), replacing a key there; returns
        its index (keys are in time order)."""
        with self._lock:
            t = self.time if t is None else float(t)
            anim = self._animation
            if anim is None:
                new = Animation([t], [theta], self._fps, self._side)
            else:
                new = anim.with_key(t, theta)
            self._set(new)
            return self.key_index(t)  # type: ignore[return-value]

    def _key(self, index: int) -> Animation:
        anim = self._animation
        if anim is None:
            raise AnimationError("there are no keys yet: add one first")
        if not 0 <= index < len(anim):
            raise AnimationError(f"no key {index + 1}: the animation has {len(anim)}", index)
        return anim

    def move_key(self, index: int, t: float) -> int:
        """Move key ``index`` to time ``t`` (not onto another key); returns its new index."""
        with self._lock:
            anim = self._key(index)
            t = float(t)
            other = self.key_index(t)
            if other is not None and other != index:
                raise AnimationError(
                    f"{key_label(other + 1, t)} is there already: two keys cannot share a time "
                    "(replace that key, or move this one elsewhere)",
                    index,
                )
            times = anim.times.copy()
            times[index] = t
            self._set(Animation(times, anim.thetas, anim.fps, anim.side))
            return self.key_index(t)  # type: ignore[return-value]

    def replace_key(self, index: int, theta: np.ndarray) -> None:
        """Key ``index`` takes the pose ``theta``, at its time."""
        with self._lock:
            anim = self._key(index)
            self._set(anim.with_key(float(anim.times[index]), theta))

    def delete_key(self, index: int) -> None:
        """Remove key ``index`` (the last one leaves an empty timeline)."""
        with self._lock:
            anim = self._key(index)
            self._set(None if len(anim) == 1 else anim.without_key(index))

    def load(self, animation: Animation) -> None:
        """Replace the keys by ``animation``'s and show its start."""
        self._set(animation)
        self.show_time(0.0, KEY)

    def set_fps(self, fps: float) -> None:
        """Another frame rate (of playing and of the exports)."""
        with self._lock:
            anim = self._animation
            if anim is None:
                self._fps = check_fps(fps)
                self._tell("keys")
                return
            self._set(anim.with_settings(fps=fps))

    # -- the poses ------------------------------------------------------------------------
    def pose_at_frame(self, k: int) -> np.ndarray | None:
        """The animation's pose at frame ``k`` (time ``k / fps``), None without keys."""
        with self._lock:
            anim, fps = self._animation, self._fps
            if anim is None:
                return None
            block = k // BLOCK
            poses = self._blocks.get(block)
        if poses is None:
            # sampled outside the lock: a block may take tens of ms; edits meanwhile drop it
            poses = anim.sample(np.arange(block * BLOCK, (block + 1) * BLOCK) / fps)
            with self._lock:
                if self._animation is anim:
                    self._blocks[block] = poses
        return poses[k - block * BLOCK].copy()

    def _frame_of(self, t: float) -> int:
        t = min(max(float(t), 0.0), self.span)
        return int(round(t * self._fps))

    def seek(self, t: float) -> float:
        """Show the frame nearest time ``t`` (a scrub); returns the time shown. Playing goes
        on from there."""
        with self._show_lock:
            with self._lock:
                k = self._frame_of(t)
                self._frame, self.time = k, k / self._fps
                self._clock = (time.monotonic(), k)
                self._cond.notify_all()
            self._show_frame(k, PLAYING)
            return k / self._fps

    def show_time(self, t: float, source: str = KEY) -> None:
        """Show the pose at exactly ``t`` (e.g. a key's time, which may lie between frames)."""
        with self._show_lock:
            with self._lock:
                anim = self._animation
                self.time = t
                self._frame = self._frame_of(t)
                self._clock = (time.monotonic(), self._frame)
            if anim is not None:
                key = self.key_index(t)
                theta = anim.thetas[key].copy() if key is not None else anim.sample(t)
                self._show(theta, t, source)

    def show_key(self, index: int) -> float:
        """Show key ``index``: its time and its pose; returns its time."""
        t = float(self._key(index).times[index])
        self.show_time(t, KEY)
        return t

    def _show_frame(self, k: int, source: str) -> None:
        theta = self.pose_at_frame(k)
        if theta is not None:
            self._show(theta, k / self._fps, source)
            self.frames_shown += 1

    # -- playing --------------------------------------------------------------------------
    def play(self) -> bool:
        """Play from the time shown (from the start when at the end); False when there is
        nothing to play (fewer than two frames)."""
        with self._lock:
            if self.last_frame == 0:
                return False
            start = self._frame if self._frame < self.last_frame else 0
            self._clock = (time.monotonic(), start)
            self._frame = start - 1 if start > 0 else -1  # the start frame is still to show
            self.playing = True
            self._cond.notify_all()
        self._tell("state")
        return True

    def pause(self) -> None:
        with self._lock:
            was, self.playing = self.playing, False
            self._cond.notify_all()
        if was:
            self._tell("state")

    def set_loop(self, loop: bool) -> None:
        with self._lock:
            self.loop = bool(loop)
        self._tell("state")

    def close(self) -> None:
        with self._lock:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)

    def _due(self) -> tuple[int | None, float]:
        """(frame to show now or None, seconds to wait), by the clock; with the lock held."""
        t0, k0 = self._clock
        now, fps, last = time.monotonic(), self._fps, self.last_frame
        k = k0 + int((now - t0) * fps)
        if k > last:
            if not self.loop:
                self.playing = False
                return last, 0.0
            # from the start again, in step with the clock (whole loops missed are skipped)
            n = last + 1
            start = t0 + (n - k0) / fps
            start += (int((now - start) * fps) // n) * n / fps
            self._clock = (start, 0)
            self._frame = -1
            return min(int((now - start) * fps), last), 0.0
        if k == self._frame:
            return None, max(t0 + (k + 1 - k0) / fps - now, 0.0)
        return k, 0.0

    def _run(self) -> None:
        while True:
            with self._lock:
                self._cond.wait_for(lambda: self._stopped or self.playing)
                if self._stopped:
                    return
                k, wait = self._due()
                ended = not self.playing
                if k == self._frame:
                    k = None  # the end, shown already
                if k is None and not ended:
                    self._cond.wait(timeout=wait)
                    continue
                if k is not None:
                    self._frame, self.time = k, k / self._fps
            if k is not None:
                try:
                    with self._show_lock:
                        self._show_frame(k, PLAYING)
                except Exception:  # a view that fails must not stop the timeline
                    traceback.print_exc()
            if ended:
                self._tell("state")


def key_labels(times: Sequence[float]) -> list[str]:
    """The keys as a list shows them: "1 · 0.000 s"."""
    return [f"{i + 1} · {t:.3f} s" for i, t in enumerate(times)]
