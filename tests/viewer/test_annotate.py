"""The Annotate panel: ground truth set and saved beside the recording (the strip shows each
frame's state), next unannotated / next doubtful, propagation with its progress and Stop, the
annotations loaded again when the recording opens, two tabs and another writer at once, the
export, and where the file of a bundled demo recording goes.

The recordings are the pipeline tests' synthetic ones (8 frames; one with a doubtful frame),
copied to each test's own folder: the annotation files are written beside those copies.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from handviz.depth.recordings import open_recording
from handviz.depth.segmentation import segment_hand
from handviz.pipeline.annotations import (
    ANNOTATIONS_DIR_ENV,
    Annotations,
    FittedPose,
    annotations_path,
    annotations_place,
)
from handviz.viewer.annotate import (
    SAVED_POSE,
    AnnotatePanel,
    next_frame,
    strip_cells,
    strip_html,
)
from handviz.viewer.backends import Backends
from handviz.viewer.feeds import LiveFeed
from tests.conftest import wait_until
from tests.pipeline import conftest as synthetic
from tests.pipeline.conftest import DAMAGED, N_FRAMES
from tests.support.probe import Probe
from tests.viewer.fakes import FailingSource, InlineFitRunner

# the pipeline tests' recordings, each test's own copy
recordings_dir, fist_npz, damaged_npz = (
    synthetic.recordings_dir,
    synthetic.fist_npz,
    synthetic.damaged_npz,
)


@pytest.fixture(autouse=True)
def user_dir(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "user-annotations"
    monkeypatch.setenv(ANNOTATIONS_DIR_ENV, str(folder))
    return folder


def real_backends() -> Backends:
    """The real recordings and segmentation (propagation fits them for real); no fit tab."""

    def no_fits(model, on_event):
        return InlineFitRunner(None, None, model)

    return Backends(open_recording=open_recording, segment_hand=segment_hand, fit_runner=no_fits)


def opened(make_app, path: Path, frame: int = 0):
    app = make_app(real_backends())
    assert app.session.open_recording(path, play=False)
    assert wait_until(lambda: app.session.current is not None, 30)
    panel = app.panel(AnnotatePanel)
    if frame:
        go_to(app, frame)
    return app, panel


def go_to(app, frame: int) -> None:
    app.player.pause_at(frame)
    assert wait_until(lambda: app.session.current.index == frame, 30)


def cells(panel) -> list[str]:
    """The strip's states, cell by cell, as drawn."""
    html = panel.strip.content
    return [part.split('"')[0] for part in html.split('data-state="')[1:]]


def test_the_strip_cells_and_next_frame():
    states = ["annotated", "fitted", "doubtful", "empty", "failed"]
    assert [s for _, s in strip_cells(states)] == states
    # a long recording: cells of several frames, each showing the state most in need of a look
    long = ["fitted"] * 10
    long[3], long[8] = "doubtful", "annotated"
    grouped = strip_cells(long, max_cells=5)
    assert [list(f) for f, _ in grouped] == [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]]
    assert [s for _, s in grouped] == ["fitted", "doubtful", "fitted", "fitted", "fitted"]
    html = strip_html(states, current=2)
    assert html.count("data-current") == 1 and 'data-frames="2" data-state="doubtful"' in html
    assert "annotated 1" in html and "empty 1" in html
    # after a frame, wrapping round to the start
    assert next_frame(states, 2, lambda s: s != "annotated") == 3
    assert next_frame(states, 4, lambda s: s in ("doubtful", "failed")) == 2
    assert next_frame(["annotated"] * 3, 0, lambda s: s != "annotated") is None


def test_set_as_ground_truth_writes_the_file_and_the_strip(make_app, fist_npz):
    app, panel = opened(make_app, fist_npz, frame=2)
    rec = open_recording(fist_npz)
    assert panel.where.content.startswith("Annotations of **fist.npz**")
    assert "beside the recording" in panel.where.content
    assert cells(panel) == ["empty"] * N_FRAMES
    # the frame on screen is marked (the poller redraws the strip when it moves)
    assert wait_until(
        lambda: 'data-frames="2" data-state="empty" data-current' in panel.strip.content
    )
    app.store.set(rec.theta[2], "slider")
    panel._act(None, panel.set_ground_truth)
    # on disk, beside the recording, exactly the pose set
    on_disk = Annotations(annotations_path(fist_npz), N_FRAMES).annotations()
    assert list(on_disk) == [2] and on_disk[2].source == "user"
    np.testing.assert_array_equal(on_disk[2].theta, app.store.theta)
    assert cells(panel)[2] == "annotated" and cells(panel).count("annotated") == 1
    assert "Frame **2** set as ground truth" in panel.status.content
    # removed again: the strip says so, the history keeps the pose
    panel._act(None, panel.remove_ground_truth)
    assert cells(panel)[2] == "empty"
    store = Annotations(annotations_path(fist_npz), N_FRAMES)
    assert store.annotations() == {} and [h["action"] for h in store.history()] == [
        "annotate",
        "remove",
    ]


def test_next_unannotated_and_next_doubtful_jump_there(make_app, fist_npz):
    rec = open_recording(fist_npz)
    store = Annotations.beside(fist_npz, N_FRAMES)
    store.set_many({0: rec.theta[0], 1: rec.theta[1], 2: rec.theta[2], 5: rec.theta[5]})
    store.set_fitted(
        [
            FittedPose(3, rec.theta[3], "right", "ok", "fine", 2, "forwards"),
            FittedPose(6, rec.theta[6], "right", "doubtful", "fingers", 5, "forwards"),
        ]
    )
    app, panel = opened(make_app, fist_npz)
    assert cells(panel) == ["annotated"] * 3 + ["fitted", "empty", "annotated", "doubtful", "empty"]
    panel._act(None, panel.go_to_unannotated)
    assert wait_until(lambda: app.session.current.index == 3) and not app.player.playing
    assert "Frame **3**: fitted" in panel.status.content
    assert wait_until(lambda: panel.frame.value == 3)
    panel._act(None, panel.go_to_unannotated)
    assert wait_until(lambda: app.session.current.index == 4)
    panel._act(None, panel.go_to_doubtful)
    assert wait_until(lambda: app.session.current.index == 6)
    panel._act(None, panel.go_to_doubtful)  # the only one: itself again, round the end
    assert wait_until(lambda: app.session.current.index == 6)
    panel._act(None, panel.go_to_unannotated)  # after 6: 7, then round to 3
    assert wait_until(lambda: app.session.current.index == 7)
    panel._act(None, panel.go_to_unannotated)
    assert wait_until(lambda: app.session.current.index == 3)


def test_a_frame_shown_paused_shows_its_saved_pose(make_app, fist_npz):
    rec = open_recording(fist_npz)
    store = Annotations.beside(fist_npz, N_FRAMES)
    pose = rec.theta[4].copy()
    pose[11] = 33.0  # not the recording's own: the annotation's
    store.set(4, pose)
    app, panel = opened(make_app, fist_npz)
    heard = []
    app.store.subscribe(lambda theta, source: heard.append(source))
    go_to(app, 4)
    assert wait_until(lambda: np.array_equal(app.store.theta, pose))
    assert wait_until(lambda: SAVED_POSE in heard)  # the listeners hear of it after
    # an edit on that frame stays when the frame is shown again (other point options)
    app.store.set_values({"pip_M": 20.0}, "slider")
    app.session.refresh()
    assert wait_until(lambda: app.player.frames_shown > 2)
    assert app.store.value("pip_M") == 20.0
    # with the box off, a frame's saved pose is left alone
    panel.show_saved.value = False
    go_to(app, 0)
    go_to(app, 4)
    assert app.store.value("pip_M") == 20.0
    panel.show_saved.value = True
    # a left hand's annotation: its side too, in one step that one undo takes back
    left = rec.theta[6].copy()
    store.set(6, left, side="left")
    before = (app.store.theta, app.store.side)
    go_to(app, 6)
    assert wait_until(lambda: app.store.side == "left" and np.array_equal(app.store.theta, left))
    assert app.store.undo()
    np.testing.assert_array_equal(app.store.theta, before[0])
    assert app.store.side == before[1] == "right"
    # a frame propagation fitted (no annotation): its fitted pose and side
    fitted = rec.theta[7].copy()
    fitted[12] = 21.0
    store.set_fitted([FittedPose(7, fitted, "left", "ok", "", seed=6, direction="forwards")])
    go_to(app, 7)
    assert wait_until(lambda: app.store.side == "left" and np.array_equal(app.store.theta, fitted))


def test_reopening_the_recording_loads_its_annotations(make_app, fist_npz):
    app, panel = opened(make_app, fist_npz, frame=5)
    panel._act(None, panel.set_ground_truth)
    theta = app.store.theta
    app.stop()
    app, panel = opened(make_app, fist_npz)
    assert cells(panel)[5] == "annotated" and "annotated 1" in panel.strip.content
    go_to(app, 5)
    assert wait_until(lambda: np.array_equal(app.store.theta, theta))


def test_propagation_fills_the_frames_between_and_stops_at_a_doubtful_one(make_app, damaged_npz):
    rec = open_recording(damaged_npz)
    store = Annotations.beside(damaged_npz, N_FRAMES)
    store.set(0, rec.theta[0])
    app, panel = opened(make_app, damaged_npz)
    seen: list[list[str]] = []
    original = panel._fit_arrived

    def arrived(frame):  # the strip's states as each fit comes, before it is saved
        original(frame)
        seen.append(panel.states())

    panel._fit_arrived = arrived
    panel._act(None, panel.start_propagation)
    assert panel.wait_propagation(120)
    states = cells(panel)
    assert states[:DAMAGED] == ["annotated"] + ["fitted"] * (DAMAGED - 1)
    assert states[DAMAGED] == "doubtful" and states[DAMAGED + 1 :] == ["empty"] * (
        N_FRAMES - DAMAGED - 1
    )
    assert f"frame {DAMAGED} is doubtful" in panel.progress_text.content
    assert panel.progress.value == 100.0 and not panel.propagate.disabled and panel.stop.disabled
    # the frames coloured as they came: frame 1 fitted while nothing was written yet
    assert seen[0][1] == "fitted" and len(seen) == DAMAGED
    assert store.annotations().keys() == {0}  # fits are never annotations
    # next doubtful finds it; annotated there, the rest propagates to the end
    panel._act(None, panel.go_to_doubtful)
    assert wait_until(lambda: app.session.current.index == DAMAGED)
    app.store.set(rec.theta[DAMAGED], "slider")
    panel._act(None, panel.set_ground_truth)
    panel._act(None, panel.start_propagation)
    assert panel.wait_propagation(120)
    assert cells(panel) == ["annotated", "fitted", "fitted", "annotated"] + ["fitted"] * 4


def test_propagation_stops_when_asked(make_app, fist_npz):
    rec = open_recording(fist_npz)
    Annotations.beside(fist_npz, N_FRAMES).set(0, rec.theta[0])
    app, panel = opened(make_app, fist_npz)
    reached, go_on = threading.Event(), threading.Event()
    original = panel._fit_arrived

    def arrived(frame):
        original(frame)
        if frame.index == 2:
            reached.set()
            assert go_on.wait(60)

    panel._fit_arrived = arrived
    panel._act(None, panel.start_propagation)
    assert reached.wait(120)
    assert not panel.stop.disabled
    # a second propagation is refused while one runs
    panel._act(None, panel.start_propagation)
    assert "a propagation is running" in panel.status.content
    panel.stop_propagation()
    go_on.set()
    assert panel.wait_propagation(60)
    assert "stopped after frame 2" in panel.progress_text.content
    assert cells(panel)[:4] == ["annotated", "fitted", "fitted", "empty"]
    assert panel.stop.disabled and not panel.propagate.disabled


def test_propagating_needs_an_annotated_frame(make_app, fist_npz):
    app, panel = opened(make_app, fist_npz, frame=1)
    panel._act(None, panel.start_propagation)
    assert "frame 1 has no ground truth to propagate from" in panel.status.content
    panel.direction.value = "every stretch"
    panel._act(None, panel.start_propagation)
    assert "no annotated frames" in panel.status.content and not panel.propagating


def test_two_tabs_and_another_writer_lose_nothing(make_app, fist_npz):
    app, panel = opened(make_app, fist_npz)
    other = Annotations.beside(fist_npz, N_FRAMES)  # e.g. handviz annotate, at the same time
    tab_a, tab_b = Probe(app.url), Probe(app.url)
    try:
        for tab in (tab_a, tab_b):
            assert tab.wait(lambda p: p.value("Go to frame") is not None)
        tab_a.set_value("Go to frame", 1)
        assert wait_until(lambda: app.session.current.index == 1)
        tab_a.click("Set as ground truth")
        writes = threading.Thread(target=lambda: [other.set(i, "fist") for i in (6, 7)])
        writes.start()
        assert wait_until(lambda: panel.opened.annotations.annotation(1) is not None)
        tab_b.set_value("Go to frame", 3)
        assert wait_until(lambda: app.session.current.index == 3)
        tab_b.click("Set as ground truth")
        writes.join()
        assert wait_until(lambda: len(Annotations.beside(fist_npz, N_FRAMES).annotations()) == 4)
        assert sorted(Annotations.beside(fist_npz, N_FRAMES).annotations()) == [1, 3, 6, 7]
        # the strip picks up the other writer's frames by itself
        assert wait_until(
            lambda: [i for i, s in enumerate(cells(panel)) if s == "annotated"] == [1, 3, 6, 7]
        )
        assert len(other.history()) == 4  # every write kept
    finally:
        tab_a.close()
        tab_b.close()


def test_export_writes_the_annotations_as_theta(make_app, fist_npz, tmp_path):
    rec = open_recording(fist_npz)
    app, panel = opened(make_app, fist_npz)
    panel._act(None, panel.set_ground_truth)
    assert panel.export_to.value == str(tmp_path / "fist.annotated.npz")
    panel._act(None, panel.export_recording)  # 7 frames without a pose: refused, named
    assert "1-7 (empty)" in panel.status.content and not (tmp_path / "fist.annotated.npz").exists()
    panel.fill.value = "the recording's own pose"
    panel._act(None, panel.export_recording)
    out = open_recording(tmp_path / "fist.annotated.npz")
    np.testing.assert_array_equal(out.theta[0], app.store.theta)
    np.testing.assert_array_equal(out.theta[1:], rec.theta[1:])
    assert "1 annotation, 7 recording" in panel.status.content


def test_a_bundled_demo_recordings_annotations_go_to_the_users_folder(tmp_path, user_dir):
    demo = tmp_path / "demo_data"
    demo.mkdir()
    place = annotations_place(demo / "open_to_fist.npz", demo)
    assert place.path == user_dir / "demo" / "open_to_fist.poses.json"
    assert "bundled demo recording" in place.why
    mine = tmp_path / "mine.npz"
    assert annotations_place(mine, demo).path == tmp_path / "mine.poses.json"


def test_a_live_source_cannot_be_annotated(make_app, model):
    app = make_app(real_backends())
    app.session.load_feed(LiveFeed(FailingSource(model, n_good=2), "sensor"))
    panel = app.panel(AnnotatePanel)
    assert "**sensor** is live" in panel.where.content and panel.set_truth.disabled


def test_a_broken_annotation_file_is_shown_and_never_overwritten(make_app, fist_npz):
    annotations_path(fist_npz).write_text("{not json")
    app, panel = opened(make_app, fist_npz)
    assert "Annotations not loaded" in panel.where.content and "not valid JSON" in (
        panel.where.content
    )
    assert panel.set_truth.disabled and panel.opened is None
    panel._act(None, panel.set_ground_truth)
    assert "open a recording first" in panel.status.content
    assert annotations_path(fist_npz).read_text() == "{not json"  # never overwritten
