"""The player: frames in order and on time, seeking, pausing, looping, a failing source."""

import threading
import time

import numpy as np

from handviz.viewer.feeds import LiveFeed, RecordingFeed, frame_points
from handviz.viewer.player import Player
from tests.viewer.fakes import FailingSource, FakeRecording, fake_segment


class _Sink:
    def __init__(self):
        self.frames = []
        self.errors = []
        self.event = threading.Event()

    def on_frame(self, f):
        self.frames.append(f)
        self.event.set()

    def on_error(self, name, exc):
        self.errors.append((name, exc))
        self.event.set()

    def wait_for(self, pred, timeout=5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.01)
        return False


def _player(sink):
    return Player(sink.on_frame, sink.on_error, prepare=lambda raw, feed, i: raw.points())


def test_recording_plays_in_order_and_stops_at_the_end_without_loop(model):
    rec = FakeRecording(model, n_frames=8, n_points=50, fps=60.0)
    sink = _Sink()
    player = _player(sink)
    player.loop = False
    player.load(RecordingFeed(rec, "fake"))
    assert sink.wait_for(lambda: len(sink.frames) >= 8 and not player.playing)
    time.sleep(0.1)
    player.stop()
    idx = [f.index for f in sink.frames]
    assert idx == sorted(idx) and idx[0] == 0 and idx[-1] == 7
    # ground truth travels with the frame
    np.testing.assert_array_equal(sink.frames[-1].theta_truth, rec.theta[7])


def test_loop_wraps_around(model):
    rec = FakeRecording(model, n_frames=4, n_points=20, fps=60.0)
    sink = _Sink()
    player = _player(sink)
    player.loop = True
    player.load(RecordingFeed(rec, "fake"))
    assert sink.wait_for(lambda: [f.index for f in sink.frames].count(0) >= 2)
    player.stop()


def test_pause_and_seek_show_exactly_the_asked_frame(model):
    rec = FakeRecording(model, n_frames=10, n_points=20, fps=30.0)
    sink = _Sink()
    player = _player(sink)
    player.load(RecordingFeed(rec, "fake"), play=False)
    assert sink.wait_for(lambda: len(sink.frames) == 1)
    assert sink.frames[0].index == 0
    player.seek(6)
    assert sink.wait_for(lambda: len(sink.frames) == 2)
    assert sink.frames[1].index == 6 and player.index == 6
    time.sleep(0.2)
    assert len(sink.frames) == 2  # paused: nothing more
    player.seek(99)  # beyond the end: the last frame
    assert sink.wait_for(lambda: len(sink.frames) == 3)
    assert sink.frames[2].index == 9
    player.stop()


def test_slow_consumer_skips_frames_instead_of_queueing(model):
    rec = FakeRecording(model, n_frames=30, n_points=20, fps=100.0)
    shown = []

    def slow(frame):
        shown.append(frame.index)
        time.sleep(0.05)  # 20 frames/s for a 100 fps recording

    player = Player(slow, lambda n, e: None, prepare=lambda raw, feed, i: raw.points())
    player.loop = False
    player.load(RecordingFeed(rec, "fake"))
    time.sleep(0.6)
    player.stop()
    assert shown[-1] == 29  # it kept up with the clock...
    assert len(shown) < 20  # ...by skipping frames


def test_failing_live_source_reports_and_player_takes_the_next_feed(model):
    sink = _Sink()
    player = _player(sink)
    source = FailingSource(model, n_good=3)
    player.load(LiveFeed(source, "realsense"))
    assert sink.wait_for(lambda: sink.errors)
    assert [f.index for f in sink.frames] == [0, 1, 2]
    name, exc = sink.errors[0]
    assert name == "realsense" and "unplugged" in str(exc)
    assert source.closed and player.feed is None and not player.playing
    # the player still works
    rec = FakeRecording(model, n_frames=3, n_points=20, fps=60.0)
    player.loop = False
    player.load(RecordingFeed(rec, "after"))
    assert sink.wait_for(lambda: len(sink.frames) >= 6)
    player.stop()


def test_frame_points_thins_evenly(model):
    rec = FakeRecording(model, n_frames=1, n_points=1000)
    pts = frame_points(rec[0], fake_segment, True, 300)
    assert 250 <= len(pts) <= 300
    np.testing.assert_array_equal(pts, rec[0].points()[::4])
    assert len(frame_points(rec[0], fake_segment, True, 0)) == 1000  # 0 = no limit


def test_nothing_plays_while_nobody_watches_but_a_seek_shows_its_frame(model):
    rec = FakeRecording(model, n_frames=30, n_points=20, fps=60.0)
    sink = _Sink()
    player = Player(sink.on_frame, sink.on_error, lambda raw, feed, i: raw.points(), watched=False)
    player.load(RecordingFeed(rec, "fake"), play=True)
    assert sink.wait_for(lambda: len(sink.frames) == 1)  # the first frame, as a seek
    time.sleep(0.3)
    assert [f.index for f in sink.frames] == [0] and rec.reads == [0]  # nothing read since
    player.seek(7)
    assert sink.wait_for(lambda: len(sink.frames) == 2) and sink.frames[1].index == 7
    player.set_watched(True)  # a tab opens: it plays on from the frame on screen
    assert sink.wait_for(lambda: len(sink.frames) > 5)
    assert sink.frames[2].index >= 7 and player.playing
    player.set_watched(False)
    time.sleep(0.1)
    shown = len(sink.frames)
    time.sleep(0.3)
    assert len(sink.frames) == shown
    player.stop()


def test_pause_at_goes_back_to_the_frame_asked_for(model):
    rec = FakeRecording(model, n_frames=40, n_points=20, fps=100.0)
    sink = _Sink()
    player = _player(sink)
    player.load(RecordingFeed(rec, "fake"), play=True)
    assert sink.wait_for(lambda: len(sink.frames) >= 5)
    asked = sink.frames[2].index  # a frame the player has moved on from
    player.pause_at(asked)
    assert sink.wait_for(lambda: sink.frames[-1].index == asked and not player.playing)
    time.sleep(0.2)
    assert sink.frames[-1].index == asked and player.index == asked
    player.stop()
