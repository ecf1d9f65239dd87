"""The viewer app in process, with stand-ins for depth and fitting (no browser)."""

import json
import urllib.request

import numpy as np
import trimesh

from handviz.viewer.backends import Backends
from handviz.viewer.export import export_bytes
from handviz.viewer.fitting import FitPanel
from handviz.viewer.playback import PlaybackPanel
from handviz.viewer.pose import PosePanel, parse_pose_document
from handviz.viewer.teaching import BESIDE_THE_HAND, TeachPanel
from handviz.viewer.view import ViewPanel
from tests.conftest import wait_until
from tests.viewer.fakes import FailingSource, FakeFitter, FakeRecording, fake_backends


def _http_ok(app) -> bool:
    with urllib.request.urlopen(app.url + "/", timeout=5) as r:
        return r.status == 200 and b"<html" in r.read(2000).lower()


def test_model_alone_serves_and_the_pose_moves_the_hand(make_app, model):
    app = make_app(fake_backends(model))
    assert _http_ok(app)
    app.store.set_values({"pip_I": 60.0, "x": 25.0}, "test")
    frames = model.forward(app.store.theta).frame_array
    for (handle, _, _), (wxyz, pos) in zip(
        app.scene.hand._groups, app.scene.hand.placements(frames), strict=True
    ):
        np.testing.assert_allclose(handle.batched_positions, pos, atol=1e-4)
        np.testing.assert_allclose(np.abs(handle.batched_wxyzs), np.abs(wxyz), atol=1e-5)
    # the widgets follow the store
    pose = app.panel(PosePanel)
    assert pose.sliders["pip_I"].value == 60.0
    assert pose.dip_boxes["I"].value == 40.0
    assert json.loads(pose.body.value)["theta"]["x"] == 25.0


def test_recording_frames_reach_the_scene_with_ground_truth(make_app, model):
    rec = FakeRecording(model, n_frames=6, n_points=400)
    app = make_app(fake_backends(model, recording=rec))
    session = app.session
    assert session.open_recording("demo.npz")
    app.player.pause()
    app.player.seek(4)
    assert wait_until(lambda: session.current is not None and session.current.index == 4)
    assert wait_until(lambda: len(app.scene.cloud.points) == 400)
    np.testing.assert_array_equal(app.scene.cloud.points, rec[4].points().astype(np.float32))
    assert app.scene.cloud.colors.shape == (400, 3)
    # the ghost shows this frame's ground truth, the frustum the sensor (the panels hear of
    # the frame after the points are drawn)
    assert wait_until(lambda: "frame 4" in app.panel(FitPanel).truth_text.content)
    assert app.scene.ghost.visible and app.scene.sensor is not None
    assert "frame 4 / 5" in app.panel(PlaybackPanel).status.content
    # the hand was placed where the recording's hand is
    np.testing.assert_allclose(app.store.theta[:3], rec.theta[0, :3])


def test_distance_colours_follow_the_pose(make_app, model):
    rec = FakeRecording(model, n_frames=2, n_points=300)
    app = make_app(fake_backends(model, recording=rec))
    session, colours = app.session, app.panel(ViewPanel).colour_runner
    session.open_recording("demo.npz")
    app.player.pause()
    assert wait_until(lambda: session.current is not None)
    app.store.set(rec.theta[session.current.index], "test")
    assert colours.idle(5)
    on_model = app.scene.cloud.colors.copy()
    # surface samples of the true pose lie on the model: all green
    assert (on_model[:, 1] > on_model[:, 0]).all()
    far = rec.theta[session.current.index].copy()
    far[0] += 200.0
    app.store.set(far, "test")
    assert colours.idle(5)
    off = app.scene.cloud.colors
    assert (off[:, 0] > off[:, 1]).all()  # far away: red


def test_recording_that_will_not_load_leaves_a_clear_notice(make_app, model):
    app = make_app(fake_backends(model, recording=FakeRecording(model, 2, 50)))
    assert not app.session.open_recording("missing.npz")
    title, body = app.notices.kept[-1]
    assert "missing.npz" in title and "no such recording" in body
    assert _http_ok(app)
    assert app.session.open_recording("demo.npz")  # and it can load another one


def test_fit_runs_in_the_worker_one_at_a_time_and_moves_the_sliders(make_app, model):
    rec = FakeRecording(model, n_frames=4, n_points=200)
    fitter = FakeFitter(model, rec)
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    session, fit, pose = app.session, app.panel(FitPanel), app.panel(PosePanel)
    session.open_recording("demo.npz")
    app.player.pause()
    app.player.seek(3)
    assert wait_until(lambda: session.current is not None and session.current.index == 3)
    fitter.gate.clear()
    assert fit.fit_current() == "started"
    assert wait_until(lambda: fitter.calls)
    assert [fit.fit_current() for _ in range(5)] == ["busy"] * 5
    assert "already running" in fit.status.content
    app.store.set_values({"pip_M": 12.0}, "slider")  # the pose stays editable meanwhile
    assert pose.sliders["pip_M"].value == 12.0
    fitter.gate.set()
    assert fit.worker.idle(10)
    assert fitter.calls == [3]
    np.testing.assert_allclose(app.store.theta, rec.theta[3])
    assert pose.sliders["pip_I"].value == rec.theta[3, 11]
    assert "residual mean **1.50 mm**" in fit.status.content


def test_tracking_fits_new_frames_without_piling_up(make_app, model):
    rec = FakeRecording(model, n_frames=30, n_points=100, fps=60.0)
    fitter = FakeFitter(model, rec, delay=0.05)  # slower than the frames come
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    fit = app.panel(FitPanel)
    fit.track.value = True
    app.player.loop = False
    app.session.open_recording("demo.npz")
    assert wait_until(lambda: not app.player.playing and app.session.current.index == 29, 10)
    assert fit.worker.idle(10)
    assert fitter.max_concurrent == 1
    assert len(fitter.calls) < 30 and fit.worker.dropped > 0
    assert fitter.calls[-1] == 29  # the newest frame was fitted last
    np.testing.assert_allclose(app.store.theta, rec.theta[29])
    # placing the hand on the recording is no edit; the whole run of tracking is one step
    assert app.store.history.undo_steps == 1
    assert app.store.undo()
    np.testing.assert_array_equal(app.store.theta, app.session.home)


def test_failing_source_stops_with_a_notice_and_the_viewer_keeps_serving(make_app, model):
    source = FailingSource(model, n_good=3)
    app = make_app(fake_backends(model, recording=FakeRecording(model, 2, 50), source=source))
    session, status = app.session, app.panel(PlaybackPanel).status
    assert session.open_source("realsense")
    assert wait_until(lambda: "stopped" in status.content, 10)
    assert "unplugged" in status.content
    assert session.current.index == 2 and source.closed
    assert _http_ok(app)
    assert session.open_recording("demo.npz")
    assert wait_until(
        lambda: session.current.raw.__class__.__name__ == "FakeFrame" and session.feed
    )


def test_exports_load_back(model):
    theta = np.zeros(21)
    theta[11] = 45.0
    for kind in ("glb", "obj"):
        name, data = export_bytes(model, theta, kind)
        assert name == f"hand.{kind}"
        mesh = trimesh.load(trimesh.util.wrap_as_stream(data), file_type=kind, force="mesh")
        np.testing.assert_allclose(mesh.bounds, model.mesh(theta).bounds, atol=1e-3)
    name, data = export_bytes(model, theta, "json")
    np.testing.assert_array_equal(parse_pose_document(data), theta)


def test_teaching_overlay_follows_the_steps(make_app, model):
    app = make_app(Backends())
    t = app.panel(TeachPanel)
    app.store.set_values({"pip_I": 50.0, "mcp_x_I": 20.0, "x": 30.0, "pitch": 15.0}, "test")
    assert t.runner.idle(5)
    assert not t.segment_node.visible  # off until the student uses it
    t.show.value = True
    t.step.value = 2  # I_middle: P1, then P2 = Rx(pip_I)
    steps = t.steps
    # the rest-pose steps are drawn beside the posed hand: their origin at the wrist + offset
    np.testing.assert_allclose(t.origin, app.store.theta[:3] + BESIDE_THE_HAND)
    np.testing.assert_allclose(
        t.segment_node.position, steps[2].partial[:3, 3] + t.origin, atol=1e-6
    )
    assert t.origin_frame.visible and t.posed_frame.visible
    # the PIP frame in the posed hand: at the posed PIP joint
    pip = model.forward(app.store.theta).joints["I_pip"]
    np.testing.assert_allclose(t.posed_frame.position, pip, atol=1e-6)
    np.testing.assert_allclose(
        t.axis_node.points[0], [[-70, 0, 0] + t.origin, [70, 0, 0] + t.origin], atol=1e-4
    )
    # the point markers: the applied steps' points
    np.testing.assert_allclose(t.markers.batched_positions[2], steps[2].point + t.origin, atol=1e-4)
    assert "Step 2: **P2 = Rx(pip_I)**" in t.text.content
    assert not app.scene.sensor_visible  # the frustum is hidden while teaching
    t.step.value = 3  # P3 = Tr(0, Ln, 0): a translation, no frame to turn about
    assert not t.origin_frame.visible and not t.posed_frame.visible
    t.step.value = len(steps) - 1
    # the last step (T8) puts the segment where it is in the world, on the posed hand
    np.testing.assert_allclose(
        t.segment_node.position, model.forward(app.store.theta).frames["I_middle"][:3, 3], atol=1e-6
    )
    # the whole product maps rest-pose coordinates to the world; its translation is no joint,
    # the segment's joint is where T(θ) takes its rest position
    assert "maps rest-pose coordinates to world coordinates" in t.text.content
    assert "world frame" not in t.text.content
    assert t.joint_node.visible
    np.testing.assert_allclose(t.joint_node.position, pip, atol=1e-6)
    x, y, z = pip
    assert f"= **({x:.1f}, {y:.1f}, {z:.1f}) mm**" in t.text.content
    t.show.value = False
    assert app.scene.sensor_visible
