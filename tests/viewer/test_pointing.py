""" "The hand is here": a click's ray to a drawn point, to the frame's pixel, to the hand the
segmentation cuts out there, which the next fit gets and tracking follows."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.depth.camera import KINECT_V1, pixels_to_world
from handviz.viewer.backends import Backends
from handviz.viewer.feeds import RecordingFeed
from handviz.viewer.fitting import FitPanel
from handviz.viewer.pointing import pick_point, pixel_of
from handviz.viewer.scene import SceneDrawing
from handviz.viewer.view import ViewPanel
from tests.conftest import wait_until
from tests.viewer.fakes import PointsFitter, TwoHandsRecording, fake_backends


class Tab:
    def __init__(self):
        self.notices: list[tuple[str, str]] = []

    def add_notification(self, title, body, **kw):
        self.notices.append((title, body))


def test_a_ray_lands_on_the_nearest_point_near_it():
    points = np.array([[0.0, 0.0, -500.0], [0.0, 3.0, -450.0], [0.0, 40.0, -400.0]])
    origin, down_z = np.zeros(3), np.array([0.0, 0.0, -2.0])  # need not be a unit vector
    assert pick_point(points, origin, down_z, 5.0) == (1, 450.0)  # nearer than point 0
    assert pick_point(points, origin, down_z, 2.0) == (0, 500.0)  # 1 is 3 mm off the ray
    assert pick_point(points, origin, -down_z, 5.0) is None  # behind the camera
    assert pick_point(points, np.array([100.0, 0, 0]), down_z, 5.0) is None  # missed
    assert pick_point(np.zeros((0, 3)), origin, down_z, 5.0) is None


def test_a_world_point_maps_to_the_pixel_it_was_seen_at():
    u, v = np.array([101.0, 320.0, 600.5]), np.array([33.0, 240.0, 470.25])
    world = pixels_to_world(u, v, np.array([450.0, 800.0, 1200.0]), KINECT_V1)
    for k in range(3):
        np.testing.assert_allclose(pixel_of(world[k], KINECT_V1), (u[k], v[k]), atol=1e-9)
    with pytest.raises(ValueError, match="behind the sensor"):
        pixel_of(np.array([0.0, 0.0, 100.0]), KINECT_V1)


def _ray_to(app, drawn_point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A click's ray from a camera in front of the scene through a drawn point."""
    origin = np.array([-50.0, 80.0, 300.0])
    return origin, drawn_point - origin


def test_a_click_on_the_other_hand_is_what_the_next_fit_gets(make_app, model):
    rec = TwoHandsRecording(model, n_frames=4, n_points=250)
    fitter = PointsFitter(model, rec.theta[0])
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    fit, session, scene = app.panel(FitPanel), app.session, app.scene
    session.open_recording("demo.npz", play=False)
    assert wait_until(lambda: session.current is not None and len(scene.drawn_cloud()[0]))
    first, second = rec[0].hands
    np.testing.assert_array_equal(session.current.hand.points, first)  # found by itself
    app.panel(ViewPanel).hand_only.value = False  # every point shown: both hands
    assert wait_until(lambda: len(scene.drawn_cloud()[0]) == len(first) + len(second))
    # the points are drawn beside the model: the click is on the drawn second hand
    drawn, offset = scene.drawn_cloud()
    np.testing.assert_allclose(offset, SceneDrawing.CLOUD_APART_OFFSET)
    target = second[np.argmax(second[:, 2])]  # its nearest point: nothing in front of it
    tab = Tab()
    assert fit.pointer.click(tab, *_ray_to(app, target + offset)) == "set"
    at = session.hand_at
    np.testing.assert_allclose(at.point, target, atol=1e-4)
    np.testing.assert_allclose(at.pixel, pixel_of(target, rec.intrinsics), atol=1e-3)
    # the frame on screen is cut around it at once: shown, and given to the next fit
    np.testing.assert_array_equal(session.current.hand.points, second)
    np.testing.assert_allclose(scene.drawn_cloud()[0], second + offset, atol=1e-3)
    np.testing.assert_allclose(scene.hand_point.position, target + offset, atol=1e-4)
    assert scene.hand_point.visible and not fit.pointer.clear.disabled
    assert "The hand is here" in fit.pointer.status.content
    assert fit.fit_current() == "started" and fit.worker.idle(10)
    np.testing.assert_array_equal(fitter.got[-1], second)
    # tracking follows it from there: each new frame looks where the last one found it
    fit.track.value = True
    for i in (1, 2, 3):
        app.player.seek(i)
        hand = rec[i].hands[1]
        assert wait_until(
            lambda h=hand: len(fitter.got[-1]) == len(h) and (fitter.got[-1] == h).all()
        )
        np.testing.assert_allclose(session.hand_at.point, rec[i].hands[1].mean(axis=0))
    fit.track.value = False
    assert [title for title, _ in tab.notices] == ["The hand is here"]  # no error
    # a click on the marker clears it: the segmentation chooses by itself again
    marker = np.asarray(scene.hand_point.position)
    assert fit.pointer.click(tab, *_ray_to(app, marker)) == "cleared"
    assert session.hand_at is None and not scene.hand_point.visible
    assert session.current.hand is None and len(session.current.points) == len(rec[3].cloud)


def test_a_click_on_nothing_is_a_notice_and_one_on_the_model_is_the_models(make_app, model):
    rec = TwoHandsRecording(model, n_frames=2, n_points=200)
    app = make_app(fake_backends(model, recording=rec))
    fit, session = app.panel(FitPanel), app.session
    session.open_recording("demo.npz", play=False)
    assert wait_until(lambda: session.current is not None and len(app.scene.drawn_cloud()[0]))
    tab = Tab()
    assert fit.pointer.click(tab, np.array([0.0, 900.0, 0.0]), np.array([0.0, 1.0, 0.0])) == (
        "nothing"
    )
    assert tab.notices[-1][0] == "No depth point there"
    palm = model.forward(app.store.theta).joints["M_mcp"]
    assert fit.pointer.click(tab, *_ray_to(app, palm)) == "model"
    assert len(tab.notices) == 1 and session.hand_at is None
    # a point the segmentation finds no hand at: a notice, nothing changed
    app.scene.set_cloud_apart(False)
    far = rec[0].hands[0].mean(axis=0) + np.array([0.0, 300.0, 0.0])
    app.scene.show_points(np.concatenate([session.current.points, far[None]]))
    assert fit.pointer.click(tab, *_ray_to(app, far)) == "refused"
    assert tab.notices[-1][0] == "No hand at that point"
    assert "on no surface" in tab.notices[-1][1] and "Nothing changed" in tab.notices[-1][1]
    assert session.hand_at is None


def test_the_real_segmentation_cuts_the_hand_at_the_point_given(make_app, model):
    from handviz.depth.labels import HAND
    from handviz.depth.scenes import random_scene

    for seed in range(40):  # a scene with two hands in view, as tests/depth finds one
        scene = random_scene(np.random.default_rng([seed, 21]), kind="two_arms")
        other = (scene.labels == HAND) & ~scene.target & (scene.depth > 0)
        if other.sum() > 400 and (scene.target & (scene.depth > 0)).sum() > 400:
            break
    frame = scene.frame()

    class OneFrame:
        fps, theta, intrinsics = 30.0, None, frame.intrinsics

        def __len__(self):
            return 1

        def __getitem__(self, i):
            return frame

    app = make_app(Backends(open_recording=lambda path: OneFrame()))
    session = app.session
    session.load_feed(RecordingFeed(OneFrame(), "two arms"), play=False)
    assert wait_until(lambda: session.current is not None)
    rows, cols = np.nonzero(other)
    k = np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2)  # a pixel on it
    point = pixels_to_world(cols[k : k + 1], rows[k : k + 1], frame.depth[rows[k], cols[k]][None],
                            frame.intrinsics)[0]  # fmt: skip
    shown = session.point_at(pixel_of(point, frame.intrinsics), point)
    assert (shown.hand.mask & other).sum() > 0.8 * other.sum()
    assert (shown.hand.mask & scene.target).sum() == 0
    assert session.current is shown
    # a pixel with no reading: the depth layer's message, and the point is not kept
    depth = frame.depth
    hole = next(
        (c, r)
        for r, c in np.argwhere(depth == 0)
        if not depth[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3].any()
    )
    session.clear_hand_at()
    with pytest.raises(ValueError, match="on no surface"):
        session.point_at(hole, np.zeros(3))
    assert session.hand_at is None
