"""The one pose every tab sees, its undo history, and a latest-wins background runner.

Browser callbacks run on viser's thread pool and can overlap, so the pose lives behind a lock.
Listeners run in the thread that changed the pose, outside that lock, in registration order,
one change at a time. A pose that changes every frame by itself (source :data:`STREAMING`: an
animation playing or scrubbed) reaches the hand every frame, but a listener that subscribed
with ``streaming_every_s`` (widgets, handles, views) at most that often, and with the latest
pose after the last one skipped.

The history (:class:`History`): every change of the pose or the side is one step of one undo
history that all tabs share, unless the writer says otherwise:

- ``step=False``: not a step (an animation playing, the viewer placing the hand on a new
  recording). Undo then goes back to the state before the last step; redo comes back to the
  state undo left.
- ``gesture=key``: a change that continues the step of the change before it if that one had
  the same key (one drag of a slider, one drag of a handle, one run of tracking: many
  messages, one step). A change with another key or none, and any undo or redo, ends the
  gesture.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from handviz.model.hand import SIDES
from handviz.model.parameters import INDEX, PARAMETER_NAMES, prepare_theta

Listener = Callable[[np.ndarray, str], None]
SideListener = Callable[[str], None]
#: steps the history keeps (each 21 numbers and a side)
HISTORY_STEPS = 1000
#: the source of a pose that changes every frame by itself: an animation playing or scrubbed
STREAMING = "animation"
#: how often the panels follow a streaming pose (s): every frame, their 60-odd messages were
#: most of a playing server's work; at 4 a second they still were the larger part of its
#: messages (the hand's four a frame are the rest)
PANELS_EVERY_S = 0.5


@dataclass(frozen=True)
class Snapshot:
    """What one step of the history gives back: the 21 values and the hand's side."""

    theta: np.ndarray
    side: str


class History:
    """Undo and redo stacks of snapshots; each step keeps the state before it."""

    def __init__(self, limit: int = HISTORY_STEPS):
        self._undo: deque[Snapshot] = deque(maxlen=limit)
        self._redo: list[Snapshot] = []
        self._gesture: Hashable | None = None

    @property
    def undo_steps(self) -> int:
        return len(self._undo)

    @property
    def redo_steps(self) -> int:
        return len(self._redo)

    def record(self, before: Snapshot, gesture: Hashable | None) -> None:
        """A change from ``before``: a new step, unless it continues the open gesture."""
        if gesture is not None and gesture == self._gesture:
            return
        self._undo.append(before)
        self._redo.clear()
        self._gesture = gesture

    def undo(self, current: Snapshot) -> Snapshot | None:
        """The state before the last step (``current`` goes onto the redo stack), or None."""
        self._gesture = None
        if not self._undo:
            return None
        self._redo.append(current)
        return self._undo.pop()

    def redo(self, current: Snapshot) -> Snapshot | None:
        """The state the last undo left, or None."""
        self._gesture = None
        if not self._redo:
            return None
        self._undo.append(current)
        return self._redo.pop()


class PoseStore:
    """The shared 21-vector (seed order, degrees and mm) and the hand's side, with change
    listeners and one undo history (see the module's docstring).

    ``source`` names who changed it ("slider", "fit", "preset", "file", "undo", "side", ...):
    listeners use it, e.g. the sliders do not echo a change that came from themselves.
    """

    def __init__(
        self,
        theta: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
        side: str = "right",
        history_steps: int = HISTORY_STEPS,
    ):
        self._lock = threading.RLock()
        self._notify_lock = threading.RLock()  # a listener may change the pose again
        self._theta = np.zeros(len(PARAMETER_NAMES))
        self._side = _checked_side(side)
        self._version = 0
        self._listeners: list[Listener] = []
        self._side_listeners: list[SideListener] = []
        self.history = History(history_steps)
        if theta is not None:
            self._theta, _ = prepare_theta(theta)

    @property
    def theta(self) -> np.ndarray:
        with self._lock:
            return self._theta.copy()

    @property
    def side(self) -> str:
        """The hand's side: "right" or "left" (a left hand is the right one's mirror image)."""
        return self._side

    @property
    def version(self) -> int:
        """Counts the changes; tells a listener whether it is still looking at the latest pose."""
        return self._version

    def value(self, name: str) -> float:
        with self._lock:
            return float(self._theta[INDEX[name]])

    def subscribe(self, listener: Listener, streaming_every_s: float | None = None) -> None:
        """``listener(theta, source)`` after every change (of the side too); with
        ``streaming_every_s``, changes from :data:`STREAMING` at most that often (the last
        one always heard)."""
        if streaming_every_s is not None:
            listener = _Throttled(listener, streaming_every_s, lambda: self.theta)
        self._listeners.append(listener)

    def on_side(self, listener: SideListener) -> None:
        """``listener(side)`` when the side changes, before the pose's listeners hear of it."""
        self._side_listeners.append(listener)

    def set(
        self,
        theta: Mapping[str, float] | Sequence[float] | np.ndarray,
        source: str = "api",
        *,
        gesture: Hashable | None = None,
        step: bool = True,
        side: str | None = None,
    ) -> bool:
        """Replace the pose (checked against the ranges: ParameterError names a bad value),
        and with ``side`` the side too, as one change.

        ``gesture`` and ``step``: how the change enters the history (module docstring).
        Returns whether anything changed.
        """
        arr, _ = prepare_theta(theta)
        side = None if side is None else _checked_side(side)
        with self._lock:
            told = self._apply(arr, side, gesture, step)
        return self._tell(told, source)

    def set_values(
        self,
        values: Mapping[str, float],
        source: str = "api",
        *,
        gesture: Hashable | None = None,
        step: bool = True,
    ) -> bool:
        """Change some parameters, keep the others (at once: writers of other parameters in
        other threads never undo the change)."""
        with self._lock:
            arr = self._theta.copy()
            for name, v in values.items():
                if name not in INDEX:
                    raise KeyError(f"unknown parameter {name!r}")
                arr[INDEX[name]] = float(v)
            arr, _ = prepare_theta(arr)
            told = self._apply(arr, None, gesture, step)
        return self._tell(told, source)

    def set_side(self, side: str, source: str = "side") -> bool:
        """Draw, fit and solve for a right or a left hand from now on (one step); the pose's
        values stay. Returns whether it changed."""
        side = _checked_side(side)
        with self._lock:
            told = self._apply(None, side, None, True)
        return self._tell(told, source)

    def undo(self) -> bool:
        """Go back one step (exactly the values before it); False if there is none."""
        return self._travel(self.history.undo, "undo")

    def redo(self) -> bool:
        """Go forward again after an undo; False if there is nothing to redo."""
        return self._travel(self.history.redo, "redo")

    def _travel(self, move: Callable[[Snapshot], Snapshot | None], source: str) -> bool:
        with self._lock:
            target = move(Snapshot(self._theta.copy(), self._side))
            told = None
            if target is not None:
                told = target.side != self._side
                self._theta, self._side = target.theta.copy(), target.side
                self._version += 1
        return self._tell(told, source)

    def _apply(
        self, theta: np.ndarray | None, side: str | None, gesture: Hashable | None, step: bool
    ) -> bool | None:
        """Make the change (with the lock held): None if nothing changed, else whether the
        side did."""
        theta = self._theta if theta is None else theta
        side = self._side if side is None else side
        side_changed = side != self._side
        if not side_changed and np.array_equal(theta, self._theta):
            return None
        if step:
            self.history.record(Snapshot(self._theta.copy(), self._side), gesture)
        self._theta, self._side = theta, side
        self._version += 1
        return side_changed

    def _tell(self, side_changed: bool | None, source: str) -> bool:
        if side_changed is None:
            return False
        self._notify(source, side_changed)
        return True

    def _notify(self, source: str, side_changed: bool) -> None:
        # one change told at a time, and with the pose as it is now: when two threads change
        # it at once, the last listeners hear of is the last change
        with self._notify_lock:
            with self._lock:
                theta, side = self._theta.copy(), self._side
            if side_changed:
                for side_listener in self._side_listeners:
                    _call(side_listener, side)
            for listener in self._listeners:
                _call(listener, theta.copy(), source)


class _Throttled:
    """A listener that hears of :data:`STREAMING` changes at most every ``every_s``: one too
    soon is skipped, and the latest pose is told once the time has come.

    The catching up is one thread that lives while changes stream (a timer thread per catch-up
    cost more than the panels it throttles) and ends after :attr:`IDLE_S` without any."""

    IDLE_S = 2.0

    def __init__(self, listener: Listener, every_s: float, latest: Callable[[], np.ndarray]):
        self._listener, self._every_s, self._latest = listener, every_s, latest
        self._cond = threading.Condition()
        self._last = 0.0  # time.monotonic() of the last call
        self._owed: str | None = None  # the source of a skipped change not yet told
        self._thread: threading.Thread | None = None

    def __call__(self, theta: np.ndarray, source: str) -> None:
        with self._cond:
            if source == STREAMING and self._last + self._every_s > time.monotonic():
                owed_already, self._owed = self._owed is not None, source
                if self._thread is None:
                    self._thread = threading.Thread(
                        target=self._catch_up, name="handviz-throttle", daemon=True
                    )
                    self._thread.start()
                elif not owed_already:  # (waking it at every change would cost a switch)
                    self._cond.notify()
                return
            self._last, self._owed = time.monotonic(), None
        self._listener(theta, source)

    def _catch_up(self) -> None:
        with self._cond:
            while True:
                if self._owed is None and not self._cond.wait_for(
                    lambda: self._owed is not None, timeout=self.IDLE_S
                ):
                    self._thread = None
                    return
                wait = self._last + self._every_s - time.monotonic()
                if wait > 0:
                    self._cond.wait(timeout=wait)
                    continue
                source, self._owed, self._last = self._owed, None, time.monotonic()
                self._cond.release()
                try:
                    _call(self._listener, self._latest(), source)
                finally:
                    self._cond.acquire()


def _call(listener: Callable, *args: Any) -> None:
    try:
        listener(*args)
    except Exception:  # one broken view must not stop the others
        traceback.print_exc()


def _checked_side(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return side


class LatestWorker:
    """One background thread running ``run(job)``: at most one job running and one waiting.

    For work that may come faster than it runs (recolouring 20k points while a slider moves,
    tracking while a recording plays): a new job takes the place of the waiting one, so the
    worker is never more than one job behind and always does the newest. Subclasses refuse
    jobs in :meth:`_admit` (the fit panel refuses a second "fit this frame").
    """

    def __init__(
        self,
        run: Callable[[Any], Any],
        name: str,
        on_done: Callable[[Any, Any, float], None] | None = None,
        on_fail: Callable[[Any, BaseException], None] | None = None,
        stop_timeout: float = 2.0,
    ):
        self._run = run
        self._on_done = on_done
        self._on_fail = on_fail
        self._stop_timeout = stop_timeout
        self._cond = threading.Condition()
        self._pending: tuple[Any] | None = None  # a 1-tuple, so that None is a valid job
        self._running = False
        self._stopped = False
        self.completed = 0
        self.dropped = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._running or self._pending is not None

    def submit(self, job: Any = None) -> str:
        """Hand over a job: "started", "waiting" (behind the running one), "replaced" (it took
        the place of a waiting job, which is dropped) or "busy" (refused)."""
        with self._cond:
            if self._stopped or not self._admit(job):
                return "busy"
            if self._pending is not None:
                self.dropped += 1
                outcome = "replaced"
            else:
                outcome = "waiting" if self._running else "started"
            self._pending = (job,)
            self._cond.notify_all()
            return outcome

    def _admit(self, job: Any) -> bool:
        """Whether ``job`` may run or wait (called with the lock held); all jobs here."""
        return True

    def _waiting(self) -> Any | None:
        return None if self._pending is None else self._pending[0]

    def idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing is pending or running (for tests and benchmarks)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and not self._running, timeout)

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._pending = None
            self._cond.notify_all()
        self._thread.join(timeout=self._stop_timeout)

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._stopped)
                if self._stopped:
                    return
                (job,), self._pending = self._pending, None
                self._running = True
            t0 = time.perf_counter()
            try:
                result = self._run(job)
                self.completed += 1
                if self._on_done is not None:
                    self._on_done(job, result, (time.perf_counter() - t0) * 1000.0)
            except Exception as exc:
                traceback.print_exc()
                if self._on_fail is not None:
                    try:
                        self._on_fail(job, exc)
                    except Exception:
                        traceback.print_exc()
            finally:
                with self._cond:  # only now is the worker free: the result has been applied
                    self._running = False
                    self._cond.notify_all()
