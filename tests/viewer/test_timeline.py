"""The keyframe timeline: keys added, moved, replaced, deleted; play, loop, scrub; the Animate
panel shared by every tab; bad files as notices; the exports are handviz.animation's own."""

from __future__ import annotations

import io
import json
import threading
import time

import numpy as np
import pytest
import trimesh

from handviz.animation import Animation, AnimationError, animation_json, save_animation
from handviz.animation.gltf import animation_glb
from handviz.animation.samples import save_samples
from handviz.model.parameters import INDEX, N_PARAMETERS
from handviz.model.presets import preset_theta
from handviz.viewer.animate import AnimatePanel
from handviz.viewer.timeline import KEY, PLAYING, Timeline
from tests.conftest import wait_until
from tests.support.probe import Probe
from tests.viewer.fakes import fake_backends


def pose(**values: float) -> np.ndarray:
    theta = np.zeros(N_PARAMETERS)
    theta[:3] = (0.0, -60.0, -500.0)
    for name, v in values.items():
        theta[INDEX[name]] = v
    return theta


class Shown:
    """What a timeline shows: (theta, t, source) in order."""

    def __init__(self):
        self.lock = threading.Lock()
        self.all: list[tuple[np.ndarray, float, str]] = []

    def __call__(self, theta, t, source):
        with self.lock:
            self.all.append((theta.copy(), t, source))

    @property
    def last(self):
        with self.lock:
            return self.all[-1]


@pytest.fixture
def timeline():
    shown = Shown()
    tl = Timeline(shown)
    tl.shown = shown
    yield tl
    tl.close()


def test_keys_are_added_moved_replaced_and_deleted(timeline):
    assert timeline.animation is None and timeline.span == 2.0
    assert timeline.add_key(pose(pip_I=10.0)) == 0  # at the time shown: 0
    timeline.seek(1.0)
    assert timeline.add_key(pose(pip_I=80.0)) == 1
    anim = timeline.animation
    np.testing.assert_array_equal(anim.times, [0.0, 1.0])
    assert anim.thetas[1, INDEX["pip_I"]] == 80.0 and timeline.span == 2.0
    # moved: the keys stay in time order, and the timeline grows past the last
    assert timeline.move_key(0, 2.5) == 1
    np.testing.assert_array_equal(timeline.animation.times, [1.0, 2.5])
    assert timeline.animation.thetas[1, INDEX["pip_I"]] == 10.0 and timeline.span == 4.0
    with pytest.raises(AnimationError, match=r"key 1 \(t = 1 s\) is there already"):
        timeline.move_key(1, 1.0)
    with pytest.raises(AnimationError, match="finite and >= 0"):
        timeline.move_key(1, -1.0)
    np.testing.assert_array_equal(timeline.animation.times, [1.0, 2.5])  # nothing changed
    # replaced: the same time, the new pose
    timeline.replace_key(0, pose(pip_I=45.0))
    np.testing.assert_array_equal(timeline.animation.times, [1.0, 2.5])
    assert timeline.animation.thetas[0, INDEX["pip_I"]] == 45.0
    # a key added at a key's time replaces it
    timeline.seek(2.5)
    assert timeline.add_key(pose(pip_I=30.0)) == 1 and len(timeline.animation) == 2
    # deleted, down to none
    timeline.delete_key(0)
    np.testing.assert_array_equal(timeline.animation.times, [2.5])
    with pytest.raises(AnimationError, match="no key 3: the animation has 1"):
        timeline.delete_key(2)
    timeline.delete_key(0)
    assert timeline.animation is None
    with pytest.raises(AnimationError, match="no keys yet"):
        timeline.replace_key(0, pose())


def test_a_scrub_shows_the_animations_sample_at_a_frames_time(timeline):
    timeline.add_key(pose(pip_I=0.0, yaw=-40.0))
    timeline.seek(2.0)
    timeline.add_key(pose(pip_I=90.0, yaw=60.0, pitch=30.0))
    anim = timeline.animation
    for asked in (0.0, 0.51, 1.234, 1.99, 3.0):
        shown = timeline.seek(asked)
        theta, t, source = timeline.shown.last
        assert source == PLAYING and t == shown == round(asked * 30) / 30
        np.testing.assert_allclose(theta, anim.sample(t), atol=1e-9)
    # inside every range between the keys, and monotonic where the keys are
    pips = [timeline.shown.all[i][0][INDEX["pip_I"]] for i in range(-5, 0)]
    assert pips == sorted(pips)
    # a key shown: its own pose at its own time, as an edit
    assert timeline.show_key(1) == 2.0
    theta, t, source = timeline.shown.last
    assert source == KEY and t == 2.0
    np.testing.assert_array_equal(theta, anim.thetas[1])


def test_playing_follows_the_clock_and_stops_or_loops_at_the_end(timeline):
    timeline.add_key(pose(pip_I=0.0))
    timeline.seek(0.5)
    timeline.add_key(pose(pip_I=90.0))
    anim = timeline.animation
    timeline.loop = False
    timeline.shown.all.clear()
    t0 = time.monotonic()
    assert timeline.play()
    assert wait_until(lambda: not timeline.playing, 5)
    took = time.monotonic() - t0
    times = [t for _, t, _ in timeline.shown.all]
    assert times[0] == 0.0 and times[-1] == 0.5  # from the start to the last frame
    assert times == sorted(times) and len(set(times)) == len(times)  # in order, no repeats
    assert took >= 0.45  # on the clock, not as fast as it can
    for theta, t, source in timeline.shown.all:
        assert source == PLAYING
        np.testing.assert_allclose(theta, anim.sample(t), atol=1e-9)
    # looping: it comes back to the start and goes on
    timeline.set_loop(True)
    timeline.shown.all.clear()
    assert timeline.play()
    assert wait_until(lambda: [t for _, t, _ in timeline.shown.all].count(0.0) >= 2, 5)
    assert timeline.playing
    timeline.pause()
    n = len(timeline.shown.all)
    time.sleep(0.2)
    assert len(timeline.shown.all) == n  # paused: nothing more shown


def test_nothing_to_play_with_one_key_or_none(timeline):
    assert not timeline.play()
    timeline.add_key(pose())
    assert not timeline.play() and not timeline.playing


def test_the_animate_panel_is_one_timeline_for_every_tab(make_app, model):
    app = make_app(fake_backends(model))
    panel = app.panel(AnimatePanel)
    tab_a, tab_b = Probe(app.url), Probe(app.url)
    try:
        assert tab_a.wait(lambda p: p.value("Key") is not None)
        assert tab_b.wait(lambda p: p.value("Key") is not None)
        app.store.set(pose(pip_I=20.0), "slider")
        tab_a.click("Add key")
        assert wait_until(lambda: panel.timeline.animation is not None)
        tab_a.set_value("Time (s)", 1.0)
        assert wait_until(lambda: panel.timeline.time == 1.0)
        app.store.set(preset_theta("fist", pose()), "preset")
        tab_a.click("Add key")
        # the other tab sees both keys, and the time
        assert tab_b.wait(lambda p: p.value("Key") == "2 · 1.000 s")
        assert tab_b.wait(lambda p: p.value("Time (s)") == 1.0)
        # a key chosen in the other tab: its time and its pose for everyone
        tab_b.set_value("Key", "1 · 0.000 s")
        assert wait_until(lambda: panel.timeline.time == 0.0)
        assert wait_until(lambda: app.store.value("pip_I") == 20.0)
        assert tab_a.wait(lambda p: p.value("Time (s)") == 0.0)
        # played from one tab, seen in both
        steps, key_pose = app.store.history.undo_steps, app.store.theta
        tab_b.click("Play animation")
        assert tab_a.wait(lambda p: p.value("Time (s)") > 0.1, 5)
        assert tab_b.wait(lambda p: p.value("Time (s)") > 0.1, 5)
        tab_a.click("Pause animation")
        assert wait_until(lambda: not panel.timeline.playing)
        # paused: every tab's slider has the exact time of the pose shown (while playing it
        # follows only ten times a second)
        paused_at = panel.timeline.time
        assert tab_a.wait(lambda p: p.value("Time (s)") == round(paused_at, 4))
        assert tab_b.wait(lambda p: p.value("Time (s)") == round(paused_at, 4))
        frame = round(paused_at * panel.timeline.fps)
        np.testing.assert_allclose(app.store.theta, panel.timeline.pose_at_frame(frame))
        # playing is no edit: no undo step, and undo goes back past it
        assert not np.array_equal(app.store.theta, key_pose)
        assert app.store.history.undo_steps == steps
        assert app.store.undo()
        # exactly the pose before the key was shown
        np.testing.assert_array_equal(app.store.theta, preset_theta("fist", pose()))
    finally:
        tab_a.close()
        tab_b.close()


class Tab:
    """A stand-in for a browser tab (a viser client) that keeps what it is sent."""

    def __init__(self):
        self.notices: list[tuple[str, str]] = []
        self.files: dict[str, bytes] = {}

    def add_notification(self, title, body, **kw):
        self.notices.append((title, body))

    def send_file_download(self, name, data, save_immediately=False):
        self.files[name] = data


class Event:
    """A GUI event from that tab, for a handle whose value is ``value``."""

    def __init__(self, client, value=None):
        self.client = client
        self.target = type("Target", (), {"value": value})()


def test_a_wrong_animation_file_is_a_notice_naming_the_key_and_nothing_changes(make_app, model):
    from viser import UploadedFile

    app = make_app(fake_backends(model))
    panel = app.panel(AnimatePanel)
    panel.timeline.add_key(pose(pip_I=5.0))
    before = panel.timeline.animation
    tab = Tab()
    bad = {"version": 1, "keys": [{"t": 0, "theta": {}}, {"t": 1, "theta": {"pip_I": 500}}]}
    panel._on_upload(Event(tab, UploadedFile("bad.json", json.dumps(bad).encode())))
    panel._on_upload(Event(tab, UploadedFile("text.json", b"not json at all")))
    titles = [t for t, _ in tab.notices]
    assert titles == ["Animation 'bad.json' not loaded", "Animation 'text.json' not loaded"]
    assert "key 1 (t = 1 s)" in tab.notices[0][1] and "pip_I" in tab.notices[0][1]
    assert "not valid JSON" in tab.notices[1][1]
    assert panel.timeline.animation is before
    # a good one replaces the keys and shows its start
    good = Animation([0.0, 0.5, 1.0], ["open hand", "fist", "open hand"], fps=24)
    panel._on_upload(Event(tab, UploadedFile("good.json", animation_json(good).encode())))
    assert panel.timeline.animation == good and len(tab.notices) == 2
    assert panel.key.options == ("1 · 0.000 s", "2 · 0.500 s", "3 · 1.000 s")
    assert panel.fps.value == 24.0 and panel.time.step == pytest.approx(1 / 24)
    np.testing.assert_array_equal(app.store.theta, good.thetas[0])


def test_the_downloads_are_handviz_animations_own_files(make_app, model, tmp_path):
    app = make_app(fake_backends(model))
    panel = app.panel(AnimatePanel)
    panel.timeline.add_key(pose(pip_I=0.0, roll=-20.0))
    panel.timeline.seek(1.5)
    panel.timeline.add_key(pose(pip_I=70.0, roll=40.0))
    anim = panel.timeline.animation
    tab = Tab()
    for label in panel.downloads:
        panel._download(Event(tab), label)
    got = tab.files
    assert sorted(got) == [
        "animation-poses.json",
        "animation-poses.npz",
        "animation.glb",
        "animation.json",
    ]
    assert got["animation.json"] == save_animation(anim, tmp_path / "a.json").read_bytes()
    assert got["animation-poses.json"] == save_samples(anim, tmp_path / "p.json").read_bytes()
    mine = np.load(io.BytesIO(got["animation-poses.npz"]))
    theirs = np.load(save_samples(anim, tmp_path / "p.npz"))
    assert sorted(mine.files) == sorted(theirs.files)
    for name in theirs.files:
        np.testing.assert_array_equal(mine[name], theirs[name])
    assert got["animation.glb"] == animation_glb(anim, model)
    scene = trimesh.load(trimesh.util.wrap_as_stream(got["animation.glb"]), file_type="glb")
    assert len(scene.geometry) == len(model.primitives())


def test_a_play_from_the_end_shows_its_restart_time_at_once(make_app, model):
    # while playing, the time slider follows ten times a second; but a play from the end
    # restarts at 0, and the slider must not go on showing the end while the hand starts over
    app = make_app(fake_backends(model))
    panel = app.panel(AnimatePanel)
    panel.timeline.add_key(pose(pip_I=5.0), 0.0)
    panel.timeline.add_key(pose(pip_I=80.0), 1.0)
    panel.timeline.seek(1.0)
    assert wait_until(lambda: panel.time.value == 1.0)
    seen = []
    show = panel._show

    def spy(theta, t, source):
        show(theta, t, source)
        seen.append((t, panel.time.value))

    panel.timeline._show = spy  # what the timeline calls with each pose it shows
    assert panel.timeline.play()
    assert wait_until(lambda: len(seen) >= 5, 5)
    panel.timeline.pause()
    # never a time shown ahead of the pose shown (a frame's rounding aside)
    assert all(shown <= t + 1e-6 for t, shown in seen), seen[:5]
    assert seen[0][0] == 0.0 and seen[0][1] == 0.0
