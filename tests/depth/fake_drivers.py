"""Stand-ins for the live sensors' Python drivers: the calls handviz makes, frames, then a failure.

Each mimics the real module's behaviour where it matters: ``freenect.sync_get_depth`` returns
``(depth, timestamp)`` or ``None`` once the device is gone; ``pyrealsense2``'s
``pipeline.wait_for_frames`` raises ``RuntimeError("Frame didn't arrive within ...")``;
``pyk4a``'s ``get_capture`` raises ``K4AException``.
"""

from __future__ import annotations

import enum
import types

import numpy as np


def _depth(h: int, w: int, k: int, value: int) -> np.ndarray:
    img = np.zeros((h, w), np.uint16)
    img[h // 4 : h // 2, w // 4 : w // 2] = value + k
    return img


def freenect(n_frames: int = 3) -> types.SimpleNamespace:
    state = types.SimpleNamespace(calls=[], stopped=False)

    def sync_get_depth(index=0, format=0):
        state.calls.append((index, format))
        k = len(state.calls) - 1
        if k >= n_frames:
            return None  # the binding prints an error and returns None when the device is gone
        return _depth(480, 640, k, 700), 1000 * k

    def sync_stop():
        state.stopped = True

    return types.SimpleNamespace(
        DEPTH_11BIT=0, DEPTH_MM=5, sync_get_depth=sync_get_depth, sync_stop=sync_stop, state=state
    )


def pyrealsense2(n_frames: int = 3, connected: bool = True) -> types.SimpleNamespace:
    state = types.SimpleNamespace(enabled=None, started=False, stopped=False, waits=0)

    class Intr:
        fx, fy, ppx, ppy, width, height = 476.0068, 476.0068, 313.68, 242.75, 640, 480

    class DepthFrame:
        def __init__(self, k):
            self.k = k

        def __bool__(self):
            return True

        def get_data(self):
            return _depth(480, 640, self.k, 8000)  # 8000 units of 0.125 mm = 1000 mm

        def get_timestamp(self):
            return 1.0e6 + 33.3 * self.k  # ms

    class Frames:
        def __init__(self, k):
            self.k = k

        def get_depth_frame(self):
            return DepthFrame(self.k)

    class Profile:
        def get_device(self):
            sensor = types.SimpleNamespace(get_depth_scale=lambda: 0.000125)
            return types.SimpleNamespace(first_depth_sensor=lambda: sensor)

        def get_stream(self, which):
            video = types.SimpleNamespace(get_intrinsics=lambda: Intr())
            return types.SimpleNamespace(as_video_stream_profile=lambda: video)

    class config:
        def enable_stream(self, *args):
            state.enabled = args

        def enable_device(self, serial):
            state.serial = serial

    class pipeline:
        def start(self, cfg):
            if not connected:
                raise RuntimeError("No device connected")
            state.started = True
            return Profile()

        def wait_for_frames(self, timeout_ms=5000):
            k = state.waits
            state.waits += 1
            if k >= n_frames:
                raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
            return Frames(k)

        def stop(self):
            state.stopped = True

    return types.SimpleNamespace(
        pipeline=pipeline,
        config=config,
        stream=types.SimpleNamespace(depth="depth"),
        format=types.SimpleNamespace(z16="z16"),
        state=state,
    )


def pyk4a(n_frames: int = 3) -> types.SimpleNamespace:
    state = types.SimpleNamespace(config=None, started=False, stopped=False, captures=0)

    class K4AException(Exception):
        pass

    class K4ATimeoutException(K4AException):
        pass

    DepthMode = enum.Enum("DepthMode", "OFF NFOV_2X2BINNED NFOV_UNBINNED WFOV_2X2BINNED")
    ColorResolution = enum.Enum("ColorResolution", "OFF RES_720P")
    FPS = enum.Enum("FPS", "FPS_5 FPS_15 FPS_30")
    CalibrationType = enum.Enum("CalibrationType", "DEPTH COLOR")

    class Config:
        def __init__(self, **kwargs):
            self.kwargs = kwargs

    class Calibration:
        def get_camera_matrix(self, which):
            assert which is CalibrationType.DEPTH
            return np.array([[504.0, 0, 321.0], [0, 505.0, 330.0], [0, 0, 1]])

    class PyK4A:
        def __init__(self, config, device_id=0):
            state.config = config
            self.calibration = Calibration()

        def start(self):
            state.started = True

        def stop(self):
            state.stopped = True

        def get_capture(self, timeout=-1):
            k = state.captures
            state.captures += 1
            if k >= n_frames:
                raise K4AException("Get capture failed")
            return types.SimpleNamespace(
                depth=_depth(576, 640, k, 800), depth_timestamp_usec=33_333 * k + 5
            )

    return types.SimpleNamespace(
        PyK4A=PyK4A,
        Config=Config,
        DepthMode=DepthMode,
        ColorResolution=ColorResolution,
        FPS=FPS,
        CalibrationType=CalibrationType,
        K4AException=K4AException,
        K4ATimeoutException=K4ATimeoutException,
        state=state,
    )
