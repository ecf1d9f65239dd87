"""Stand-ins for the depth and fitting capabilities, built from the model with numpy.

They behave like the contracts the viewer is written against (a recording: len, [i], fps,
theta, intrinsics; a frame: depth, intrinsics, timestamp, index, points(); a segmentation: a
HandSegment; a fit result: theta, joints, residual_mean_mm, ...; a fit runner), so the viewer's
own logic can be tested on its own, and fast.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from handviz import HandModel
from handviz.depth.camera import project
from handviz.depth.segmentation import HandSegment, SegmentationError
from handviz.fitting.quality import FitQuality
from handviz.viewer.backends import Backends
from handviz.viewer.fitjobs import FitJob, RunnerEvent, TrackContinuity


@dataclass
class Intrinsics:
    fx: float = 588.0
    fy: float = 587.1
    cx: float = 320.0
    cy: float = 240.0
    width: int = 640
    height: int = 480


@dataclass
class FakeFrame:
    index: int
    timestamp: float
    theta: np.ndarray
    cloud: np.ndarray
    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    #: the cloud's hands, when it has more than one (the first is the one found by itself)
    hands: tuple[np.ndarray, ...] = ()

    @property
    def depth(self) -> np.ndarray:
        return np.zeros((4, 4), np.uint16)

    def points(self) -> np.ndarray:
        return self.cloud


def surface_points(model: HandModel, theta: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(model.mesh(theta), n, seed=seed)
    return np.asarray(pts)


class FakeRecording:
    """Frames of a hand that bends its index finger, with ground truth.

    ``arrays``: the frames are bare (N, 3) point arrays (no depth image: nothing to segment,
    the fit gets every point and no depth, so the real fitting process can fit them).
    """

    def __init__(
        self, model: HandModel, n_frames: int = 12, n_points: int = 600, fps=30.0, arrays=False
    ):
        self.fps = fps
        self.arrays = arrays
        self.intrinsics = Intrinsics()
        theta = np.zeros((n_frames, 21))
        theta[:, :3] = (10.0, -60.0, -500.0)
        theta[:, 11] = np.linspace(0.0, 90.0, n_frames)  # pip_I
        self.theta = theta
        self._frames = [
            FakeFrame(i, i / fps, theta[i], surface_points(model, theta[i], n_points, seed=i))
            for i in range(n_frames)
        ]
        self.reads: list[int] = []

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, i: int) -> FakeFrame | np.ndarray:
        self.reads.append(i)
        return self._frames[i].cloud if self.arrays else self._frames[i]

    def frame_with(self, points: np.ndarray) -> FakeFrame:
        """The frame these points came from."""
        for f in self._frames:
            if len(f.cloud) == len(points) and np.array_equal(f.cloud[:5], points[:5]):
                return f
        raise KeyError("points of no frame of this recording")


class TwoHandsRecording(FakeRecording):
    """Frames of two hands side by side, moving right: the hand bending its index finger
    (found by itself), and left of it a still open hand."""

    def __init__(self, model: HandModel, n_frames: int = 6, n_points: int = 300, fps=30.0):
        super().__init__(model, n_frames, n_points, fps)
        other = np.zeros(21)
        other[:3] = (-170.0, -60.0, -500.0)
        self.theta[:, 0] += 4.0 * np.arange(n_frames)  # the frames' truth moves with them
        for f in self._frames:
            drift = np.array([4.0 * f.index, 0.0, 0.0])
            first = f.cloud + drift
            second = surface_points(model, other, n_points, seed=100 + f.index) + drift
            f.cloud = np.concatenate([first, second])
            f.hands = (first, second)


class PointsFitter:
    """Keeps the points of every fit and answers one pose (with ``quality``, when set)."""

    def __init__(self, model: HandModel, theta: np.ndarray | None = None):
        self.theta = np.zeros(21) if theta is None else np.asarray(theta, dtype=float)
        self.joints = model.forward(self.theta).joint_array
        self.got: list[np.ndarray] = []
        self.quality: FitQuality | None = None

    def __call__(self, points, model, depth=None, init=None) -> FakeFitResult:
        self.got.append(np.asarray(points).copy())
        return FakeFitResult(self.theta, self.joints, 1.0, 1.0, 5.0, True, self.quality)


class FakeSourceError(RuntimeError):
    pass


class FailingSource:
    """A live source that gives ``n_good`` frames, then fails like an unplugged sensor."""

    fps = 30.0

    def __init__(self, model: HandModel, n_good: int = 3):
        self._rec = FakeRecording(model, n_frames=n_good, n_points=200)
        self.intrinsics = self._rec.intrinsics
        self._i = 0
        self.closed = False

    def read(self):
        time.sleep(1 / self.fps)
        if self._i >= len(self._rec):
            raise FakeSourceError("sensor unplugged (USB error -4)")
        frame = self._rec[self._i]
        self._i += 1
        return frame

    def close(self):
        self.closed = True


@dataclass
class FakeFitResult:
    theta: np.ndarray
    joints: np.ndarray
    residual_mean_mm: float
    residual_median_mm: float
    time_ms: float
    converged: bool
    quality: FitQuality | None = None


class FakeFitter:
    """Answers with the ground truth of the frame whose points it gets, after ``delay`` s.

    It counts its calls (frame indices); ``gate`` (an Event) holds every fit until it is set,
    to test what happens meanwhile; ``turns`` (a semaphore, when given) lets one fit answer per
    release. ``quality`` (a FitQuality) goes with every answer when set.
    """

    def __init__(self, model: HandModel, recording: FakeRecording, delay: float = 0.0):
        self.model = model
        self.recording = recording
        self.delay = delay
        self.calls: list[int] = []
        self.concurrent = 0
        self.max_concurrent = 0
        self.gate = threading.Event()
        self.gate.set()
        self.turns: threading.Semaphore | None = None
        self.quality: FitQuality | None = None
        self._lock = threading.Lock()

    def __call__(self, points, model, depth=None, init=None) -> FakeFitResult:
        with self._lock:
            self.concurrent += 1
            self.max_concurrent = max(self.max_concurrent, self.concurrent)
        try:
            frame = self.recording.frame_with(points)
            self.calls.append(frame.index)
            self.gate.wait(30)
            if self.turns is not None:
                self.turns.acquire(timeout=30)
            time.sleep(self.delay)
            theta = np.asarray(frame.theta, dtype=float)
            joints = model.forward(theta).joint_array
            return FakeFitResult(theta, joints, 1.5, 1.2, 5.0, True, self.quality)
        finally:
            with self._lock:
                self.concurrent -= 1


def fake_segment(frame: FakeFrame, near: tuple[float, float] | None = None) -> HandSegment:
    """A segmentation that finds the hand in every point of a fake frame (its first hand when
    it has several); ``near`` (u, v): the hand with a point seen within 30 px of that pixel."""
    hands = frame.hands or (frame.cloud,)
    hand = hands[0]
    if near is not None:
        gaps = []
        for points in hands:
            u, v, _ = project(points, frame.intrinsics)
            gaps.append(np.hypot(u - near[0], v - near[1]).min())
        if min(gaps) > 30.0:
            raise SegmentationError(f"the point {tuple(near)} is on no surface")
        hand = hands[int(np.argmin(gaps))]
    h, w = frame.depth.shape
    return HandSegment(hand, np.zeros((h, w), np.float32), (0, 0, w, h), (h, w))


class InlineFitRunner:
    """Runs fits with a fit function (and a tracker class) in the calling (worker) thread."""

    def __init__(self, fit_frame: Callable[..., Any], tracker_factory, model: HandModel):
        self._fit_frame = fit_frame
        self._tracker_factory = tracker_factory
        self._model = model
        self._tracker = None
        self._continuity = TrackContinuity()
        self.starts = 0

    def start(self) -> None:
        self.starts += 1

    def __call__(self, job: FitJob) -> Any:
        model = self._model.with_side(job.side)
        if job.kind == "track" and self._tracker_factory is not None:
            if self._continuity.reset_for(job) or self._tracker is None:
                self._tracker = self._tracker_factory(model)
            return self._tracker.update(job.points, job.depth)
        if job.targets:
            return self._fit_frame(
                job.points, model, depth=job.depth, init=job.init, targets=job.targets
            )
        return self._fit_frame(job.points, model, depth=job.depth, init=job.init)

    def close(self) -> None:
        pass


def _no_fitter(points, model, depth=None, init=None):
    raise RuntimeError("no fitter in this test")


def fake_backends(model: HandModel, recording=None, fitter=None, source=None) -> Backends:
    """Backends of stand-ins: this recording for any path (but one naming "missing"), this
    live source for any name, segmentation that keeps every point, fits by ``fitter``."""

    def open_recording(path: str):
        if recording is None or "missing" in path:
            raise FileNotFoundError(f"no such recording: {path}")
        return recording

    def open_source(name: str):
        if source is None:
            raise FileNotFoundError(f"no such source: {name}")
        return source

    def fit_runner(model: HandModel, on_event: Callable[[RunnerEvent], None]) -> InlineFitRunner:
        return InlineFitRunner(fitter or _no_fitter, None, model)

    return Backends(open_recording, open_source, fake_segment, fit_runner)
