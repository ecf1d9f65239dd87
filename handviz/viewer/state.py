"""The one pose every tab sees, and a latest-wins background runner.

Browser callbacks run on viser's thread pool and can overlap, so the pose lives behind a lock.
Listeners run in the thread that changed the pose, outside that lock, in registration order,
one change at a time.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from handviz.model.parameters import INDEX, PARAMETER_NAMES, prepare_theta

Listener = Callable[[np.ndarray, str], None]


class PoseStore:
    """The shared 21-vector (seed order, degrees and mm) with change listeners.

    ``source`` names who changed it ("slider", "fit", "preset", "file", ...): listeners use it,
    e.g. the sliders do not echo a change that came from themselves.
    """

    def __init__(self, theta: Mapping[str, float] | Sequence[float] | np.ndarray | None = None):
        self._lock = threading.RLock()
        self._notify_lock = threading.RLock()  # a listener may change the pose again
        self._theta = np.zeros(len(PARAMETER_NAMES))
        self._version = 0
        self._listeners: list[Listener] = []
        if theta is not None:
            self._theta, _ = prepare_theta(theta)

    @property
    def theta(self) -> np.ndarray:
        with self._lock:
            return self._theta.copy()

    @property
    def version(self) -> int:
        """Counts the changes; tells a listener whether it is still looking at the latest pose."""
        return self._version

    def value(self, name: str) -> float:
        with self._lock:
            return float(self._theta[INDEX[name]])

    def subscribe(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def set(
        self, theta: Mapping[str, float] | Sequence[float] | np.ndarray, source: str = "api"
    ) -> bool:
        """Replace the pose (checked against the ranges: ParameterError names a bad value).

        Returns whether anything changed.
        """
        arr, _ = prepare_theta(theta)
        with self._lock:
            if np.array_equal(arr, self._theta):
                return False
            self._theta = arr
            self._version += 1
        self._notify(source)
        return True

    def set_values(self, values: Mapping[str, float], source: str = "api") -> bool:
        """Change some parameters, keep the others (at once: writers of other parameters in
        other threads never undo the change)."""
        with self._lock:
            arr = self._theta.copy()
            for name, v in values.items():
                if name not in INDEX:
                    raise KeyError(f"unknown parameter {name!r}")
                arr[INDEX[name]] = float(v)
            arr, _ = prepare_theta(arr)
            if np.array_equal(arr, self._theta):
                return False
            self._theta = arr
            self._version += 1
        self._notify(source)
        return True

    def _notify(self, source: str) -> None:
        # one change told at a time, and with the pose as it is now: when two threads change
        # it at once, the last listeners hear of is the last change
        with self._notify_lock:
            theta = self.theta
            for listener in self._listeners:
                try:
                    listener(theta.copy(), source)
                except Exception:  # one broken view must not stop the others
                    traceback.print_exc()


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
