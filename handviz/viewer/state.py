"""The one pose every tab sees, and a latest-wins background runner.

Browser callbacks run on viser's thread pool and can overlap, so the pose lives behind a lock.
Listeners run in the thread that changed the pose, outside the lock, in registration order.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable, Mapping, Sequence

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
        self._notify(arr, source)
        return True

    def set_values(self, values: Mapping[str, float], source: str = "api") -> bool:
        """Change some parameters, keep the others."""
        with self._lock:
            arr = self._theta.copy()
            for name, v in values.items():
                if name not in INDEX:
                    raise KeyError(f"unknown parameter {name!r}")
                arr[INDEX[name]] = float(v)
        return self.set(arr, source)

    def _notify(self, theta: np.ndarray, source: str) -> None:
        for listener in self._listeners:
            try:
                listener(theta.copy(), source)
            except Exception:  # one broken view must not stop the others
                traceback.print_exc()


class LatestRunner:
    """Runs ``fn(arg)`` in one background thread; a new request replaces a pending one.

    For work that may be slower than the requests come (recolouring 20k points while a slider
    moves): at most one run at a time and at most one waiting, always the newest.
    """

    def __init__(self, fn: Callable[[object], None], name: str = "latest-runner"):
        self._fn = fn
        self._cond = threading.Condition()
        self._pending: tuple[object] | None = None
        self._busy = False
        self._stopped = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def request(self, arg: object = None) -> None:
        with self._cond:
            self._pending = (arg,)
            self._cond.notify()

    def idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing is pending or running (for tests and benchmarks)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and not self._busy, timeout)

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._stopped)
                if self._stopped:
                    return
                (arg,) = self._pending
                self._pending = None
                self._busy = True
            try:
                self._fn(arg)
            except Exception:
                traceback.print_exc()
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
