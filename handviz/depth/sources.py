"""Sources: one small interface for a stream of depth frames, and its implementations.

A :class:`FrameSource` is an iterator of :class:`DepthFrame` with ``close()`` (and a context
manager). Playback sources (a recording, the synthetic Kinect) also ``play``, ``pause``, ``seek``,
and have ``speed`` and ``loop``. Live sensors are optional extras, imported only when chosen:

- Kinect v1 through libfreenect's Python binding ``freenect`` (not on PyPI),
- Intel RealSense through ``pyrealsense2`` (``pip install 'handviz[realsense]'``),
- Azure Kinect through ``pyk4a`` (``pip install 'handviz[k4a]'``).

A missing driver raises :class:`SourceError` saying what to install. A sensor lost mid-stream
ends the iteration cleanly: the failure is kept in ``source.error`` and logged, nothing raises
into the consumer's loop.
"""

from __future__ import annotations

import importlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from handviz.depth.camera import KINECT_V1, Intrinsics
from handviz.depth.frames import DepthFrame
from handviz.depth.recordings import Recording, open_recording

log = logging.getLogger("handviz.depth")


class SourceError(RuntimeError):
    """A source that cannot start (missing driver, no device) or that lost its sensor."""


FREENECT_HELP = (
    "the Kinect v1 source needs libfreenect's Python binding `freenect`, which is not on PyPI: "
    "install your distribution's package (Debian/Ubuntu: `sudo apt install python3-freenect`, "
    "then create the virtualenv with --system-site-packages) or build libfreenect with "
    "`cmake -DBUILD_PYTHON3=ON` (https://github.com/OpenKinect/libfreenect, wrappers/python)"
)
REALSENSE_HELP = "the RealSense source needs pyrealsense2: pip install 'handviz[realsense]'"
K4A_HELP = (
    "the Azure Kinect source needs pyk4a and the Azure Kinect Sensor SDK: "
    "pip install 'handviz[k4a]' (see https://github.com/etiennedub/pyk4a for the SDK)"
)


def _import_driver(module: str, help_text: str):
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise SourceError(f"{help_text} ({exc})") from None


class FrameSource(Iterator[DepthFrame]):
    """A stream of depth frames. Iterate it; ``close()`` it (or use ``with``).

    ``error`` is None, or the :class:`SourceError` that ended the stream early.
    """

    name: str = "source"
    intrinsics: Intrinsics | None = None
    #: whether play/pause/seek/speed/loop apply (recordings and synthetic) or not (live)
    seekable: bool = False
    _failure = "the sensor stopped delivering frames"

    def __init__(self) -> None:
        self.error: SourceError | None = None
        self.closed = False

    def __iter__(self) -> FrameSource:
        return self

    def __next__(self) -> DepthFrame:
        if self.closed:
            raise StopIteration
        try:
            return self._next_frame()
        except StopIteration:
            self.close()
            raise
        except SourceError as exc:
            self._lost(exc)
        except Exception as exc:  # a driver failing mid-stream: end the stream, keep the reason
            self._lost(SourceError(f"{self.name}: {self._failure}: {exc}"))
        raise StopIteration

    def _lost(self, exc: SourceError) -> None:
        self.error = exc
        log.warning("%s", exc)
        self.close()

    def _next_frame(self) -> DepthFrame:
        raise NotImplementedError

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # playback controls; live sources have none
    def _not_live(self, what: str):
        raise SourceError(f"{self.name} is a live sensor: it cannot {what}")

    def play(self) -> None:
        self._not_live("play")

    def pause(self) -> None:
        self._not_live("pause")

    def seek(self, index: int) -> None:
        self._not_live("seek")


class PlaybackSource(FrameSource):
    """A recording played back: in real time (``realtime``) or as fast as it is read.

    Real time follows the recording's timestamps divided by ``speed``; a consumer that falls
    behind skips to the frame due now. Paused, iteration waits (a ``seek`` while paused delivers
    the frame sought once). At the end it starts again if ``loop``, else it stops. The controls
    are thread-safe (a viewer calls them from its callbacks while another thread iterates).
    ``clock`` and ``sleep`` can be replaced (tests).
    """

    seekable = True
    _failure = "cannot read the next frame"

    def __init__(
        self,
        recording: Recording,
        realtime: bool = True,
        loop: bool = True,
        speed: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ):
        super().__init__()
        if len(recording) == 0:
            raise SourceError(f"{recording.name}: the recording has no frames")
        self.recording = recording
        self.name = recording.name
        self.intrinsics = recording.intrinsics
        self.realtime = bool(realtime)
        self._loop = bool(loop)
        self._speed = self._check_speed(speed)
        self._clock = clock
        self._cond = threading.Condition()
        self._sleep = sleep or self._cond.wait
        self._times = recording.timestamps - recording.timestamps[0]
        self._next = 0  # index of the frame to deliver next
        self._last = -1  # index of the frame delivered last
        self._playing = True
        self._show_once = False  # deliver the sought frame although paused
        self._anchor = (0.0, clock())  # (playback time, clock) when playback time was set

    @staticmethod
    def _check_speed(speed: float) -> float:
        speed = float(speed)
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"playback speed must be a positive number, got {speed}")
        return speed

    # -- controls --------------------------------------------------------------------------------
    @property
    def speed(self) -> float:
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        with self._cond:
            now = self.time
            self._speed = self._check_speed(value)
            self._anchor = (now, self._clock())
            self._cond.notify_all()

    @property
    def loop(self) -> bool:
        return self._loop

    @loop.setter
    def loop(self, value: bool) -> None:
        self._loop = bool(value)

    @property
    def paused(self) -> bool:
        return not self._playing

    @property
    def position(self) -> int:
        """Index of the frame delivered last (-1 before the first)."""
        return self._last

    @property
    def time(self) -> float:
        """Playback time in seconds from the recording's first frame."""
        t0, c0 = self._anchor
        if not self._playing:
            return t0
        return t0 + (self._clock() - c0) * self._speed

    def play(self) -> None:
        with self._cond:
            if not self._playing:
                self._playing = True
                self._anchor = (self._anchor[0], self._clock())
            self._cond.notify_all()

    def pause(self) -> None:
        with self._cond:
            if self._playing:
                self._anchor = (self.time, self._clock())
                self._playing = False
            self._cond.notify_all()

    def seek(self, index: int) -> None:
        """Go to frame ``index`` (negative counts from the end); it is delivered next."""
        n = len(self.recording)
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise TypeError(f"seek takes a frame index, got {type(index).__name__}")
        if not -n <= index < n:
            raise IndexError(f"cannot seek to frame {index}: {self.name} has {n} frames")
        with self._cond:
            self._next = int(index) % n
            self._anchor = (float(self._times[self._next]), self._clock())
            self._show_once = not self._playing
            self._cond.notify_all()

    def seek_time(self, seconds: float) -> None:
        """Go to the frame showing at ``seconds`` from the start."""
        self.seek(self.recording.index_at(seconds))

    def close(self) -> None:
        super().close()
        with self._cond:
            self._cond.notify_all()

    # -- iteration -------------------------------------------------------------------------------
    def _next_frame(self) -> DepthFrame:
        with self._cond:
            while not self._playing and not self._show_once and not self.closed:
                self._cond.wait(0.1)
            if self.closed:
                raise StopIteration
            if self._show_once:
                self._show_once = False
                k = self._next
            else:
                k = self._advance_to_due()
            self._next = k + 1
            self._last = k
        return self.recording[k]

    def _advance_to_due(self) -> int:
        """The index to deliver now (waiting for it in real time); called holding the lock."""
        n = len(self.recording)
        if self._next >= n:
            if not self._loop:
                raise StopIteration
            self._next = 0
            # the last frame keeps its frame period before the first comes again
            self._anchor = (-1.0 / self.recording.fps, self._clock())
        k = self._next
        if not self.realtime:
            return k
        while self._playing and not self.closed:
            wait = (self._times[k] - self.time) / self._speed
            if wait <= 1e-6:  # due (a microsecond early is on time)
                break
            self._sleep(min(wait, 0.1))  # wakes early for pause, seek, speed and close
            k = self._next  # a seek may have moved it
        if self.closed:
            raise StopIteration
        if not self._playing:  # paused while waiting: deliver this one when resumed
            while not self._playing and not self._show_once and not self.closed:
                self._cond.wait(0.1)
            if self.closed:
                raise StopIteration
            self._show_once = False
            return self._next
        # fallen behind: skip to the frame due now
        due = int(np.searchsorted(self._times, self.time, side="right")) - 1
        return max(k, min(due, n - 1))


class SyntheticSource(PlaybackSource):
    """The synthetic Kinect as a stream: a scripted motion rendered frame by frame.

    Frames are rendered when they are read and carry their ground-truth ``theta``; frame k is
    the same as frame k of ``handviz synth`` with the same motion, seed and noise.
    """

    def __init__(
        self,
        model=None,
        motion="open_to_fist",
        intrinsics: Intrinsics = KINECT_V1,
        seed: int = 0,
        n_frames: int = 300,
        fps: float = 30.0,
        noise=True,
        realtime: bool = True,
        loop: bool = True,
        speed: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ):
        rec = synthetic_recording(model, motion, n_frames, seed, intrinsics, noise, fps)
        super().__init__(rec, realtime=realtime, loop=loop, speed=speed, clock=clock, sleep=sleep)


def synthetic_recording(
    model=None,
    motion="open_to_fist",
    n_frames: int = 300,
    seed: int = 0,
    intrinsics: Intrinsics = KINECT_V1,
    noise=True,
    fps: float = 30.0,
) -> Recording:
    """A :class:`Recording` of a synthetic motion whose frames are rendered on access."""
    from handviz.depth.synthetic import SyntheticScene

    scene = SyntheticScene(motion, n_frames, seed, intrinsics, noise, fps, model)
    name = motion if isinstance(motion, str) else getattr(motion, "__name__", "motion")
    meta = {"motion": name, "seed": int(seed), "noise": noise is not False}
    return Recording(
        f"synthetic:{name}",
        None,
        intrinsics,
        scene.timestamps,
        scene.depth,
        scene.thetas,
        fps,
        meta,
    )


class _LiveSource(FrameSource):
    """A live sensor: frames as the driver delivers them, timestamps in seconds from start."""

    def __init__(self) -> None:
        super().__init__()
        self._t0: float | None = None
        self._count = 0

    def _frame(self, depth_mm: np.ndarray, stamp: float | None = None) -> DepthFrame:
        if stamp is None:
            stamp = time.monotonic()
        if self._t0 is None:
            self._t0 = stamp
        depth = np.asarray(depth_mm)
        if depth.shape != self.intrinsics.shape:
            raise SourceError(
                f"{self.name}: the driver delivered a {depth.shape} image, expected "
                f"{self.intrinsics.shape}"
            )
        frame = DepthFrame(depth.astype(np.float32), self.intrinsics, stamp - self._t0, self._count)
        self._count += 1
        return frame


class FreenectSource(_LiveSource):
    """Kinect v1 through libfreenect: ``freenect.sync_get_depth(device, freenect.DEPTH_MM)``."""

    def __init__(self, device: int = 0, intrinsics: Intrinsics = KINECT_V1):
        super().__init__()
        self._freenect = _import_driver("freenect", FREENECT_HELP)
        self.device = int(device)
        self.name = f"Kinect v1 (freenect device {self.device})"
        self.intrinsics = intrinsics

    def _next_frame(self) -> DepthFrame:
        out = self._freenect.sync_get_depth(self.device, self._freenect.DEPTH_MM)
        if out is None:  # what the binding returns when the device is gone
            raise SourceError(f"{self.name}: no frame from the device (unplugged?)")
        depth, _ticks = out  # the device's timestamp is in clock ticks; use ours
        return self._frame(depth)

    def close(self) -> None:
        if not self.closed:
            try:
                self._freenect.sync_stop()
            except Exception as exc:  # already gone: nothing left to stop
                log.debug("freenect.sync_stop: %s", exc)
        super().close()


class RealSenseSource(_LiveSource):
    """An Intel RealSense depth stream through pyrealsense2 (z16, scaled to mm)."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        serial: str | None = None,
        timeout_ms: int = 5000,
    ):
        super().__init__()
        rs = _import_driver("pyrealsense2", REALSENSE_HELP)
        self._rs = rs
        self.name = "RealSense" + (f" {serial}" if serial else "")
        self.timeout_ms = int(timeout_ms)
        self._pipeline = rs.pipeline()
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            raise SourceError(
                f"{self.name}: cannot start a {width}x{height} depth stream at {fps} fps "
                f"({exc}); is a camera connected?"
            ) from None
        self._mm_per_unit = profile.get_device().first_depth_sensor().get_depth_scale() * 1000.0
        i = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        self.intrinsics = Intrinsics(i.fx, i.fy, i.ppx, i.ppy, i.width, i.height)

    def _next_frame(self) -> DepthFrame:
        frames = self._pipeline.wait_for_frames(self.timeout_ms)  # RuntimeError when lost
        depth = frames.get_depth_frame()
        if not depth:
            raise SourceError(f"{self.name}: a frame set without depth")
        raw = np.asanyarray(depth.get_data())
        return self._frame(raw * self._mm_per_unit, depth.get_timestamp() / 1000.0)

    def close(self) -> None:
        if not self.closed:
            try:
                self._pipeline.stop()
            except RuntimeError as exc:
                log.debug("RealSense stop: %s", exc)
        super().close()


class K4ASource(_LiveSource):
    """An Azure Kinect depth stream through pyk4a (mm; colour off).

    The intrinsics are the depth camera's pinhole part; its lens distortion is not applied.
    """

    def __init__(
        self,
        depth_mode: str = "NFOV_UNBINNED",
        fps: int = 30,
        device_id: int = 0,
        timeout_ms: int = 5000,
    ):
        super().__init__()
        k4a = _import_driver("pyk4a", K4A_HELP)
        self._k4a_module = k4a
        self.name = f"Azure Kinect {device_id}"
        self.timeout_ms = int(timeout_ms)
        try:
            mode = getattr(k4a.DepthMode, depth_mode)
            camera_fps = getattr(k4a.FPS, f"FPS_{int(fps)}")
        except AttributeError as exc:
            raise SourceError(f"{self.name}: unknown depth mode or fps ({exc})") from None
        config = k4a.Config(
            color_resolution=k4a.ColorResolution.OFF,
            depth_mode=mode,
            camera_fps=camera_fps,
            synchronized_images_only=False,
        )
        self._device = k4a.PyK4A(config, device_id=device_id)
        try:
            self._device.start()
            capture = self._device.get_capture(timeout=self.timeout_ms)
        except k4a.K4AException as exc:
            raise SourceError(f"{self.name}: cannot start the depth stream ({exc})") from None
        first = capture.depth
        if first is None:
            raise SourceError(f"{self.name}: the first capture has no depth image")
        cam = np.asarray(self._device.calibration.get_camera_matrix(k4a.CalibrationType.DEPTH))
        h, w = first.shape
        self.intrinsics = Intrinsics(cam[0, 0], cam[1, 1], cam[0, 2], cam[1, 2], w, h)
        self._pending = capture

    def _next_frame(self) -> DepthFrame:
        capture, self._pending = self._pending, None
        if capture is None:
            capture = self._device.get_capture(timeout=self.timeout_ms)  # K4AException if lost
        if capture.depth is None:
            raise SourceError(f"{self.name}: a capture without depth")
        return self._frame(capture.depth, capture.depth_timestamp_usec / 1e6)

    def close(self) -> None:
        if not self.closed:
            try:
                self._device.stop()
            except Exception as exc:  # pyk4a raises its own K4AException
                log.debug("Azure Kinect stop: %s", exc)
        super().close()


#: The live sensors' sources by name (aliases included).
SENSOR_SOURCES = {
    "kinect": FreenectSource,
    "freenect": FreenectSource,
    "realsense": RealSenseSource,
    "k4a": K4ASource,
    "azure": K4ASource,
}
#: What a user picks as a live stream: the synthetic Kinect, or one name for each sensor.
LIVE_SOURCE_NAMES = ("synthetic", "kinect", "realsense", "k4a")
_RECORDING_OPTIONS = {
    "intrinsics",
    "depth_unit_mm",
    "sensor",
    "fps",
    "cloud_frame",
    "cloud_unit_mm",
}
_PLAYBACK_OPTIONS = {"realtime", "loop", "speed", "clock", "sleep"}


def open_source(name_or_path: str | Path, **opts) -> FrameSource:
    """A source by name or path.

    ``synthetic`` or ``synthetic:MOTION`` (options of :class:`SyntheticSource`), ``kinect`` /
    ``freenect``, ``realsense``, ``k4a`` / ``azure`` (options of their classes), or the path of
    a recording (options of :func:`open_recording`, plus ``realtime``, ``loop``, ``speed``).
    """
    text = str(name_or_path)
    key = text.lower()
    if key == "synthetic" or key.startswith("synthetic:"):
        if ":" in text:
            opts.setdefault("motion", text.split(":", 1)[1])
        return SyntheticSource(**opts)
    if key in SENSOR_SOURCES:
        return SENSOR_SOURCES[key](**opts)
    path = Path(text)
    if not path.exists():
        raise SourceError(
            f"unknown source {text!r}: not a file or folder, nor one of synthetic[:MOTION], "
            f"{', '.join(SENSOR_SOURCES)}"
        )
    unknown = set(opts) - _RECORDING_OPTIONS - _PLAYBACK_OPTIONS
    if unknown:
        raise ValueError(f"unknown option(s) for a recording: {', '.join(sorted(unknown))}")
    rec = open_recording(path, **{k: v for k, v in opts.items() if k in _RECORDING_OPTIONS})
    return PlaybackSource(rec, **{k: v for k, v in opts.items() if k in _PLAYBACK_OPTIONS})
