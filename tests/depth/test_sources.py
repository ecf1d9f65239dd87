import logging
import sys
import threading

import numpy as np
import pytest
from PIL import Image

from handviz.depth.camera import Intrinsics
from handviz.depth.recordings import Recording, open_recording
from handviz.depth.sources import (
    FreenectSource,
    K4ASource,
    PlaybackSource,
    RealSenseSource,
    SourceError,
    SyntheticSource,
    open_source,
)
from handviz.depth.synthetic import synthesize
from tests.depth import fake_drivers

SMALL = Intrinsics(60.0, 60.0, 15.5, 11.5, 32, 24)
pytestmark = pytest.mark.timeout(20)  # playback waits: a bug must not hang the suite


def _recording(n=3, fps=30.0):
    depth = np.stack([np.full(SMALL.shape, 500 + k, np.uint16) for k in range(n)])
    return Recording.from_arrays(depth, SMALL, np.arange(n) / fps, name="rec")


class FakeClock:
    """A clock that only moves when the source sleeps (or the test says so)."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.now += seconds


# -- live sensors, against fake drivers ----------------------------------------------------------
def test_freenect_frames_then_unplugged(monkeypatch, caplog):
    fake = fake_drivers.freenect(n_frames=3)
    monkeypatch.setitem(sys.modules, "freenect", fake)
    source = FreenectSource()
    with caplog.at_level(logging.WARNING, logger="handviz.depth"):
        frames = list(source)  # ends by itself, nothing raises
    assert [f.index for f in frames] == [0, 1, 2]
    assert frames[1].depth[150, 200] == 701.0 and frames[0].depth.dtype == np.float32
    assert frames[0].timestamp == 0.0 and frames[2].timestamp >= frames[1].timestamp
    assert all(call == (0, fake.DEPTH_MM) for call in fake.state.calls)  # asked for mm
    assert isinstance(source.error, SourceError) and "unplugged" in str(source.error)
    assert fake.state.stopped and "unplugged" in caplog.text
    assert next(source, None) is None  # stays ended


def test_freenect_missing_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "freenect", None)  # import fails
    with pytest.raises(SourceError, match="not on PyPI.*python3-freenect.*libfreenect"):
        open_source("kinect")


def test_realsense_frames_in_mm_then_lost(monkeypatch):
    fake = fake_drivers.pyrealsense2(n_frames=2)
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake)
    with RealSenseSource(width=640, height=480, fps=30) as source:
        assert source.intrinsics == Intrinsics(476.0068, 476.0068, 313.68, 242.75, 640, 480)
        assert fake.state.enabled == ("depth", 640, 480, "z16", 30)
        frames = list(source)
    assert len(frames) == 2 and frames[0].depth[150, 200] == pytest.approx(1000.0)
    assert frames[1].timestamp == pytest.approx(0.0333, abs=1e-4)
    assert "Frame didn't arrive" in str(source.error) and fake.state.stopped


def test_realsense_without_camera_or_driver(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", fake_drivers.pyrealsense2(connected=False))
    with pytest.raises(SourceError, match="No device connected.*is a camera connected"):
        RealSenseSource()
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(SourceError, match=r"pip install 'handviz\[realsense\]'"):
        open_source("realsense")


def test_k4a_frames_then_lost(monkeypatch):
    fake = fake_drivers.pyk4a(n_frames=3)
    monkeypatch.setitem(sys.modules, "pyk4a", fake)
    source = open_source("k4a")
    assert isinstance(source, K4ASource)
    assert source.intrinsics == Intrinsics(504.0, 505.0, 321.0, 330.0, 640, 576)
    assert fake.state.config.kwargs["depth_mode"] is fake.DepthMode.NFOV_UNBINNED
    assert fake.state.config.kwargs["color_resolution"] is fake.ColorResolution.OFF
    frames = list(source)
    assert [f.depth[200, 200] for f in frames] == [800.0, 801.0, 802.0]
    assert frames[2].timestamp == pytest.approx(2 * 0.033333)
    assert "Get capture failed" in str(source.error) and fake.state.stopped
    monkeypatch.setitem(sys.modules, "pyk4a", None)
    with pytest.raises(SourceError, match=r"pip install 'handviz\[k4a\]'"):
        open_source("azure")


def test_live_sources_have_no_playback_controls(monkeypatch):
    monkeypatch.setitem(sys.modules, "freenect", fake_drivers.freenect())
    source = FreenectSource()
    assert not source.seekable
    with pytest.raises(SourceError, match="live sensor: it cannot seek"):
        source.seek(3)
    source.close()


# -- playback ------------------------------------------------------------------------------------
def test_playback_as_fast_as_read_with_and_without_loop():
    rec = _recording(3)
    assert [f.index for f in PlaybackSource(rec, realtime=False, loop=False)] == [0, 1, 2]
    looping = PlaybackSource(rec, realtime=False, loop=True)
    assert [next(looping).index for _ in range(7)] == [0, 1, 2, 0, 1, 2, 0]
    looping.loop = False
    assert [f.index for f in looping] == [1, 2]


def test_playback_seek_and_errors():
    source = PlaybackSource(_recording(5), realtime=False, loop=False)
    source.seek(-1)
    assert next(source).index == 4 and source.position == 4
    source.seek_time(1 / 30 + 0.001)
    assert next(source).index == 1
    with pytest.raises(IndexError, match="has 5 frames"):
        source.seek(5)
    with pytest.raises(ValueError, match="positive"):
        source.speed = 0


def test_realtime_follows_the_timestamps_and_speed():
    clock = FakeClock()
    source = PlaybackSource(_recording(4), realtime=True, loop=False, clock=clock,
                            sleep=clock.sleep)  # fmt: skip
    times = []
    for frame in source:
        times.append(clock.now - 100.0)
        assert frame.index == len(times) - 1
    np.testing.assert_allclose(times, np.arange(4) / 30, atol=1e-9)
    clock2 = FakeClock()
    fast = PlaybackSource(_recording(4), loop=False, speed=2.0, clock=clock2, sleep=clock2.sleep)
    stamps = [clock2.now - 100.0 for _ in fast]
    np.testing.assert_allclose(stamps, np.arange(4) / 60, atol=1e-9)
    clock3 = FakeClock()
    looping = PlaybackSource(_recording(3), loop=True, clock=clock3, sleep=clock3.sleep)
    seen = [(next(looping).index, clock3.now - 100.0) for _ in range(5)]
    assert [k for k, _ in seen] == [0, 1, 2, 0, 1]
    np.testing.assert_allclose([t for _, t in seen], np.arange(5) / 30, atol=1e-9)


def test_realtime_skips_frames_for_a_slow_reader():
    clock = FakeClock()
    source = PlaybackSource(_recording(10), loop=False, clock=clock, sleep=clock.sleep)
    seen = []
    for frame in source:
        seen.append(frame.index)
        clock.now += 0.1  # the reader takes 3 frame periods per frame
    assert seen[0] == 0 and seen[-1] == 9 and len(seen) < 6
    assert all(b > a for a, b in zip(seen, seen[1:], strict=False))


def test_pause_blocks_until_play_and_seek_shows_a_frame():
    source = PlaybackSource(_recording(5), realtime=False, loop=False)
    assert next(source).index == 0
    source.pause()
    assert source.paused
    got = []
    reader = threading.Thread(target=lambda: got.append(next(source).index))
    reader.start()
    reader.join(0.3)
    assert reader.is_alive() and not got  # waiting while paused
    source.seek(3)  # while paused: delivers frame 3 once
    reader.join(2)
    assert got == [3] and source.paused
    second = threading.Thread(target=lambda: got.append(next(source).index))
    second.start()
    second.join(0.2)
    assert second.is_alive()
    source.play()
    second.join(2)
    assert got == [3, 4]
    source.close()


def test_close_wakes_a_waiting_reader():
    source = PlaybackSource(_recording(3), realtime=False)
    source.pause()
    got = []
    reader = threading.Thread(target=lambda: got.append(next(source, "ended")))
    reader.start()
    source.close()
    reader.join(2)
    assert got == ["ended"] and not reader.is_alive()


def test_unreadable_frame_mid_playback_ends_the_stream(tmp_path):
    for k in range(3):
        Image.fromarray(np.full(SMALL.shape, 4000, np.uint16)).save(tmp_path / f"{k}.png")
    data = (tmp_path / "1.png").read_bytes()
    (tmp_path / "1.png").write_bytes(data[:40])
    rec = open_recording(tmp_path, intrinsics=SMALL, depth_unit_mm=0.25)
    source = PlaybackSource(rec, realtime=False, loop=False)
    frames = list(source)
    assert len(frames) == 1 and frames[0].depth[0, 0] == 1000.0
    assert "1.png" in str(source.error) and "cannot read the next frame" in str(source.error)


def test_synthetic_source_matches_synth_and_carries_theta(model):
    source = SyntheticSource(model, motion="pinch", seed=4, n_frames=5, realtime=False)
    frames = [next(source) for _ in range(3)]
    synth = synthesize("pinch", n_frames=5, seed=4)
    for k, frame in enumerate(frames):
        np.testing.assert_array_equal(frame.depth, synth["depth"][k])
        np.testing.assert_allclose(frame.theta, synth["theta"][k])
    source.seek(4)
    np.testing.assert_array_equal(next(source).depth, synth["depth"][4])  # any order


def test_open_source_by_name_and_path(tmp_path, model):
    src = open_source("synthetic:wrist_rotation", n_frames=4, realtime=False, model=model)
    assert isinstance(src, SyntheticSource) and src.name == "synthetic:wrist_rotation"
    path = tmp_path / "r.npz"
    from handviz.depth.recordings import save_recording

    save_recording(path, **synthesize("pointing", n_frames=2))
    playback = open_source(path, realtime=False, loop=False)
    assert isinstance(playback, PlaybackSource) and len(list(playback)) == 2
    with pytest.raises(SourceError, match="unknown source 'webcam'.*synthetic.*realsense"):
        open_source("webcam")
    with pytest.raises(ValueError, match="unknown option.*motion"):
        open_source(path, motion="pinch")
