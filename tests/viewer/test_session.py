"""The session's prepared frames, and the fit panel's pause on the frame it fits."""

import numpy as np
import pytest

from handviz.viewer.fitting import FitPanel
from handviz.viewer.pose import PosePanel, groups_of
from tests.conftest import wait_until
from tests.viewer.fakes import FakeFitter, FakeRecording, fake_backends, fake_segment


def test_a_looping_recording_is_segmented_once(make_app, model):
    rec = FakeRecording(model, n_frames=6, n_points=100, fps=60.0)
    backends = fake_backends(model, recording=rec)
    cut = []
    backends.segment_hand = lambda frame: cut.append(frame.index) or fake_segment(frame)
    app = make_app(backends)
    app.session.open_recording("demo.npz")
    loops = app.player.frames_shown
    assert wait_until(lambda: app.player.frames_shown > loops + 15)  # more than two loops
    assert sorted(cut) == sorted(set(cut)) and set(cut) <= set(range(6))
    # other point options prepare the frames again, once
    app.session.max_points = 50
    app.session.refresh()
    assert wait_until(lambda: len(cut) > 6 and len(app.session.current.points) == 50)


def test_fit_this_frame_while_playing_pauses_on_that_frame(make_app, model):
    rec = FakeRecording(model, n_frames=40, n_points=100, fps=30.0)
    fitter = FakeFitter(model, rec)
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    fit = app.panel(FitPanel)
    app.session.open_recording("demo.npz")
    assert wait_until(lambda: app.player.frames_shown > 5)
    assert fit.fit_current() == "started"
    assert fit.worker.idle(10)
    n = fitter.calls[-1]
    assert not app.player.playing
    assert wait_until(lambda: app.session.current.index == n)
    np.testing.assert_allclose(app.store.theta, rec.theta[n])
    assert f"Fitted pose vs ground truth of frame {n}: mean joint error **0.0 mm**" in (
        fit.truth_text.content
    )
    # a pose edited by hand is compared with the frame on screen, as a pose, not a fit
    app.store.set_values({"pip_M": 30.0}, "slider")
    assert fit.truth_text.content.startswith(f"Pose vs ground truth of frame {n}:")


def test_a_click_on_a_segment_opens_its_fingers_group_or_the_wrists(make_app, model):
    assert groups_of("I_middle") == ("index",) and groups_of("T_distal") == ("thumb",)
    assert groups_of("palm") == ("wrist position", "wrist rotation")
    app = make_app(fake_backends(model))
    pose = app.panel(PosePanel)
    assert not any(f.expand_by_default for f in pose.folders.values())  # all closed at first
    app.store.set_values({"pip_R": 20.0}, "test")
    old = pose.sliders["pip_R"]
    pose.open_group("ring")
    assert pose.folders["ring"].expand_by_default
    # made again, open, with the pose's values; the store still drives it
    assert pose.sliders["pip_R"] is not old and pose.sliders["pip_R"].value == 20.0
    app.store.set_values({"pip_R": 35.0}, "test")
    assert pose.sliders["pip_R"].value == 35.0
    assert pose.dip_boxes["R"].value == pytest.approx(35.0 * 2 / 3, abs=1e-3)
