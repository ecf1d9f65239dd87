"""The one task function every engine runs: fit frames [start, stop) of a recording.

The first frame of the range is searched globally (the tracker has no previous pose), the rest
are tracked (:func:`handviz.pipeline.fit_frames`). The per-frame results are
:class:`~handviz.pipeline.FrameFit` (a fit, or the error of a
frame without a hand), collected in a :class:`ChunkResult`; the driver stitches them.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handviz.fitting import FitSettings, Tracker
from handviz.model import HandModel
from handviz.pipeline import FrameFit, GroundTruth, fit_frames
from handviz.pipeline.frame import side_options


@dataclass(frozen=True)
class ChunkResult:
    """The frames of one chunk, in order, and the time the task spent fitting them."""

    path: str
    start: int
    stop: int
    frames: list[FrameFit] = field(default_factory=list)
    #: wall time inside the task (open the recording, fit every frame)
    fit_seconds: float = 0.0
    #: CPU time of the worker process meanwhile, all its threads (the engine's too)
    cpu_seconds: float = 0.0
    #: CPU time of the thread that ran the task: the fitting itself. Much less than
    #: fit_seconds means a shared core; cpu_seconds much more, the engine's threads busy
    thread_cpu_seconds: float = 0.0
    #: when the task started and ended (time.time()) and where ("host:pid"), so that a
    #: benchmark can find the gaps between one worker's tasks
    started_at: float = 0.0
    finished_at: float = 0.0
    worker: str = ""


def open_frames(path: str | Path, sensor: str | None = None):
    """The recording at ``path`` (RecordingError names the file if it cannot be read);
    ``sensor`` names the camera of an image folder without ``intrinsics.json``."""
    from handviz.depth.recordings import open_recording

    return open_recording(path, sensor=sensor)


def open_chunk(path: str | Path, start: int, stop: int, sensor: str | None = None):
    """The recording at ``path`` with frames ``start <= i < stop`` readable (others raise
    IndexError), for a task that fits only those.

    A native ``.npz`` is read with :func:`handviz.depth.recordings.read_native` for those
    frames alone: the whole recording would cost every chunk about 3 ms and 0.6 MB a 640x480
    frame, and a task's memory is then its chunk's. Any other kind of recording decodes its
    frames on access and is opened by :func:`open_frames`.
    """
    path = Path(path)
    if path.suffix.lower() == ".npz" and path.is_file():
        from handviz.depth.recordings import read_native

        return read_native(path, range(start, stop))
    return open_frames(path, sensor)


def count_frames(path: str | Path, sensor: str | None = None) -> int:
    """How many frames the recording at ``path`` has, for planning its chunks.

    A native ``.npz`` is not opened whole: that decompresses and checks every depth image
    (64 ms for 24 frames, in the driver, while the workers wait); its timestamps say the count.
    Anything else, or an ``.npz`` whose timestamps cannot be read, is opened (RecordingError
    names the file). The tasks open the recording themselves and check its frames.
    """
    path = Path(path)
    if path.suffix.lower() == ".npz" and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as npz:
                timestamps = npz["timestamps"]
            if timestamps.ndim == 1 and len(timestamps) > 0:
                return len(timestamps)
        except Exception:  # noqa: BLE001 - the full reader says what is wrong
            pass
    return len(open_frames(path, sensor))


def fit_chunk(
    path: str | Path,
    start: int,
    stop: int,
    *,
    track: bool = True,
    settings: FitSettings | None = None,
    calibrate: bool = False,
    sensor: str | None = None,
    hand_at: tuple[float, float] | None = None,
    side: str = "auto",
    progress: Callable[[int], None] | None = None,
    initial: np.ndarray | None = None,
) -> ChunkResult:
    """Fit frames ``start <= i < stop`` of the recording; ``progress(done)`` after each frame.

    ``initial``: the pose of frame ``start - 1`` to track on from (no global fit first).
    """
    if not 0 <= start < stop:
        raise ValueError(f"chunk [{start}, {stop}) of {path} is empty or negative")
    started_at, started = time.time(), time.perf_counter()
    cpu_started, thread_started = time.process_time(), time.thread_time()
    settings = settings or FitSettings()
    model, sides = side_options(HandModel(), side)
    recording = open_chunk(path, start, stop, sensor)
    if stop > len(recording):
        raise ValueError(f"{path}: chunk [{start}, {stop}) beyond its {len(recording)} frames")
    tracker = None
    if track:  # with ``initial``, as if it had fitted frame start - 1
        tracker = Tracker(model, settings, calibrate=calibrate, initial_theta=initial, sides=sides)
    # the truth (an annotation beside the recording, else its own pose) of the path given
    truth = GroundTruth.of(recording, path)
    frames = fit_frames(
        recording, range(start, stop), model, tracker, settings, progress, hand_at, sides, truth
    )
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    thread_cpu = time.thread_time() - thread_started
    worker = f"{socket.gethostname()}:{os.getpid()}"
    return ChunkResult(
        str(path), start, stop, frames, wall, cpu, thread_cpu, started_at, time.time(), worker
    )
