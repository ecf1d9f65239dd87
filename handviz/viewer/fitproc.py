"""The viewer's fitting process: its ``main()``, and :class:`ProcessFitRunner`, which runs it.

A fit is seconds of numpy and Python; in a thread it would take the interpreter lock from the
viewer's event loop and slow every slider. So fits run in a process of their own (not
multiprocessing, which would import the caller's main module again), which keeps the tracker
between frames.

The pipe: each message is a pickle behind its 8-byte length. The viewer sends the model's
geometry (JSON text) first; the process warms up (:func:`warm_up`) and answers ``READY``. Then
``(kind, points, depth, init, reset, side, targets)`` per fit, where ``depth`` is None or a
segmented depth image packed by :func:`pack_depth`, ``side`` the hand's and ``targets`` None or
joint targets for a fit from ``init``; ``None`` ends it. The answer to a fit is
``(True, FitResult)`` or ``(False, message)``.
"""

from __future__ import annotations

import pickle
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, BinaryIO

import numpy as np

from handviz.fitting.observation import SCENE_MARGIN, SegmentedDepth
from handviz.model import HandModel
from handviz.model.parameters import N_PARAMETERS
from handviz.viewer.fitjobs import FitJob, FitProcessLost, RunnerEvent, TrackContinuity

READY = "ready"
#: how long a fit waits for a starting process (imports, and on a fresh install the kernels'
#: compilation, about 5 s)
READY_TIMEOUT_S = 120.0


def write_message(stream: BinaryIO, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(len(data).to_bytes(8, "little"))
    stream.write(data)
    stream.flush()


def pack_depth(depth: Any) -> tuple | None:
    """A segmented depth image for the pipe: image, mask, intrinsics, arm axis, and of the
    whole frame's depth only the window around the hand that the fit reads."""
    if depth is None:
        return None
    scene, window = getattr(depth, "scene", None), None
    if scene is not None and depth.mask.any():
        rows, cols = np.nonzero(depth.mask)
        v0, u0 = max(int(rows.min()) - SCENE_MARGIN, 0), max(int(cols.min()) - SCENE_MARGIN, 0)
        v1, u1 = int(rows.max()) + SCENE_MARGIN + 1, int(cols.max()) + SCENE_MARGIN + 1
        window = (np.array(scene[v0:v1, u0:u1]), v0, u0)
    axis = getattr(depth, "arm_axis", None)
    return (depth.depth, depth.mask, depth.intrinsics, axis, window)


def unpack_depth(packed: tuple | None) -> SegmentedDepth | None:
    """What :func:`pack_depth` packed, the frame's depth zero outside the window."""
    if packed is None:
        return None
    image, mask, intrinsics, axis, window = packed
    scene = None
    if window is not None:
        crop, v0, u0 = window
        scene = np.zeros(mask.shape, dtype=crop.dtype)
        scene[v0 : v0 + crop.shape[0], u0 : u0 + crop.shape[1]] = crop
    return SegmentedDepth(image, mask, intrinsics, axis, scene)


def read_message(stream: BinaryIO) -> object:
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("the other side closed the pipe")
    size = int.from_bytes(head, "little")
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other side closed the pipe mid-message")
    return pickle.loads(data)


def warm_up(model: Any, fit_frame: Any) -> None:
    """One small fit from a pose, before the first job: it loads the compiled kernels (from
    numba's cache, or compiling them on a fresh install: about 5 s) while nobody waits."""
    theta = np.zeros(N_PARAMETERS)
    theta[:3] = (0.0, -60.0, -500.0)
    joints = model.forward_batch(theta[None])[0]
    points = np.repeat(joints, 3, axis=0) + np.random.default_rng(0).normal(size=(60, 3))
    fit_frame(points, model, init=theta)


def serve(stdin: BinaryIO, stdout: BinaryIO) -> None:
    from handviz.fitting import Tracker, fit_frame
    from handviz.model import HandGeometry

    model = HandModel(HandGeometry.model_validate_json(read_message(stdin)))
    warm_up(model, fit_frame)
    write_message(stdout, READY)
    tracker = None
    while True:
        try:
            message = read_message(stdin)
        except EOFError:
            return
        if message is None:
            return
        kind, points, depth, init, reset, side, targets = message
        depth = unpack_depth(depth)
        hand = model.with_side(side)
        try:
            if kind == "track":
                if tracker is None or reset:
                    tracker = Tracker(hand)
                answer = (True, tracker.update(points, depth))
            else:
                answer = (True, fit_frame(points, hand, depth=depth, init=init, targets=targets))
        except Exception as exc:  # a frame that cannot be fitted: say why, keep serving
            answer = (False, str(exc) or type(exc).__name__)
        write_message(stdout, answer)


def main() -> None:
    # results go to the real stdout; anything the fitting code prints goes to stderr
    out = sys.stdout.buffer
    sys.stdout = sys.stderr
    serve(sys.stdin.buffer, out)


def exit_text(code: int) -> str:
    """How a process ended, from its return code."""
    if code < 0:
        try:
            return f"killed by signal {-code} ({signal.Signals(-code).name})"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


@dataclass
class _Process:
    popen: subprocess.Popen
    ready: threading.Event = field(default_factory=threading.Event)
    ended: threading.Event = field(default_factory=threading.Event)
    #: set once its end has been reported, with the job it lost
    reported: threading.Event = field(default_factory=threading.Event)
    lost: FitJob | None = None


class ProcessFitRunner:
    """Runs fits with handviz.fitting in the fitting process (:func:`main`).

    :meth:`start` starts it without waiting; a fit waits until it is ready. A thread watches
    each process: when one that was ready dies (killed, during a fit or between fits) a new one
    is started at once, and ``on_event`` hears of it (``"stopped"``, with the job it lost),
    then of the new one (``"ready"``). A process that dies before it is ready is not started
    again by itself (the next fit tries once more), so a broken install does not loop.
    """

    def __init__(self, model: HandModel, on_event: Callable[[RunnerEvent], None] | None = None):
        self._geometry = model.geometry.model_dump_json()
        self._on_event = on_event or (lambda event: None)
        self._lock = threading.Lock()
        self._proc: _Process | None = None
        self._in_flight: FitJob | None = None
        self._continuity = TrackContinuity()
        self._closed = False

    @property
    def pid(self) -> int | None:
        """The fitting process's id (None before it starts)."""
        proc = self._proc
        return None if proc is None else proc.popen.pid

    @property
    def fitting(self) -> FitJob | None:
        """The job the process is fitting now, if any."""
        return self._in_flight

    def start(self) -> None:
        """Start the process now if none runs (its imports and warm-up take a few seconds)."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the viewer is stopping")
            if self._proc is None or self._proc.popen.poll() is not None:
                self._spawn()

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> bool:
        """Start if needed and wait until the process takes fits; False if it did not."""
        self.start()
        proc = self._proc
        return proc is not None and self._wait(proc, timeout)

    @staticmethod
    def _wait(proc: _Process, timeout: float) -> bool:
        waited = 0.0
        while not proc.ready.wait(0.05):
            waited += 0.05
            if proc.ended.is_set() or waited >= timeout:
                return False
        return True

    def _spawn(self) -> None:  # with the lock held
        popen = subprocess.Popen(
            [sys.executable, "-c", "from handviz.viewer.fitproc import main; main()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        proc = _Process(popen)
        self._proc = proc
        self._continuity.forget()  # a new process has no tracker yet
        try:
            write_message(popen.stdin, self._geometry)
        except OSError:
            pass  # it died at once: its watcher says so
        threading.Thread(
            target=self._watch, args=(proc,), name="handviz-fitproc-watch", daemon=True
        ).start()

    def _watch(self, proc: _Process) -> None:
        try:
            ready = read_message(proc.popen.stdout) == READY
        except (EOFError, OSError, pickle.UnpicklingError):
            ready = False
        if ready:
            proc.ready.set()
            self._on_event(RunnerEvent("ready"))
        code = proc.popen.wait()
        proc.ended.set()
        with self._lock:
            on_purpose = self._closed or self._proc is not proc
            if not on_purpose:
                lost, self._in_flight = self._in_flight, None
                self._proc = None
                if ready:
                    self._spawn()
        proc.popen.stdout.close()
        if not on_purpose:
            proc.lost = lost
            how = exit_text(code) + ("" if ready else ", before it was ready")
            self._on_event(RunnerEvent("stopped", how, lost))
        proc.reported.set()

    def __call__(self, job: FitJob) -> Any:
        self.start()
        proc = self._proc
        if not self._wait(proc, READY_TIMEOUT_S):
            raise RuntimeError("the fitting process did not start (see the server's output)")
        depth = pack_depth(job.depth)
        reset = job.kind == "track" and self._continuity.reset_for(job)
        with self._lock:
            self._in_flight = job
        try:
            message = (job.kind, job.points, depth, job.init, reset, job.side, job.targets)
            write_message(proc.popen.stdin, message)
            ok, payload = read_message(proc.popen.stdout)
        except (EOFError, OSError, ValueError) as exc:  # ValueError: a pipe closed meanwhile
            proc.reported.wait(10.0)  # its watcher tells the viewer, naming the job it lost
            raise FitProcessLost(
                f"the fitting process stopped during the fit ({exc})", proc.lost is job
            ) from None
        with self._lock:
            if self._in_flight is job:
                self._in_flight = None
        if not ok:
            raise RuntimeError(payload)
        return payload

    def close(self) -> None:
        """Stop the process for good (the viewer stops)."""
        with self._lock:
            self._closed = True
            proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            write_message(proc.popen.stdin, None)
            proc.popen.stdin.close()
        except OSError:
            pass
        try:
            proc.popen.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.popen.terminate()  # a fit still running when the viewer stops
            proc.popen.wait(timeout=2.0)
