"""The viewer app in process, with stand-ins for depth and fitting (no browser)."""

import json
import urllib.request

import numpy as np
import trimesh

from handviz.viewer.backends import Backends
from handviz.viewer.export import export_bytes
from handviz.viewer.pose import parse_pose_document
from tests.conftest import wait_until
from tests.viewer.fakes import FailingSource, FakeFitter, FakeRecording, fake_backends


def _http_ok(app) -> bool:
    with urllib.request.urlopen(app.url + "/", timeout=5) as r:
        return r.status == 200 and b"<html" in r.read(2000).lower()


def test_model_alone_serves_and_the_pose_moves_the_hand(make_app, model):
    app = make_app(Backends(missing={"depth": "depth input: not in this build"}))
    assert _http_ok(app)
    assert "not in this build" in app.playback.note.content
    assert app.fitting.fit.disabled
    app.store.set_values({"pip_I": 60.0, "x": 25.0}, "test")
    frames = model.forward(app.store.theta).frame_array
    for (handle, _, _), (wxyz, pos) in zip(
        app.scene.hand._groups, app.scene.hand.placements(frames), strict=True
    ):
        np.testing.assert_allclose(handle.batched_positions, pos, atol=1e-4)
        np.testing.assert_allclose(np.abs(handle.batched_wxyzs), np.abs(wxyz), atol=1e-5)
    # the widgets follow the store
    assert app.pose_panel.sliders["pip_I"].value == 60.0
    assert app.pose_panel.dip_boxes["I"].value == 40.0
    assert json.loads(app.pose_panel.body.value)["theta"]["x"] == 25.0


def test_recording_frames_reach_the_scene_with_ground_truth(make_app, model):
    rec = FakeRecording(model, n_frames=6, n_points=400)
    app = make_app(fake_backends(model, recording=rec))
    assert app.open_recording("demo.npz")
    app.player.pause()
    app.player.seek(4)
    assert wait_until(lambda: app.current is not None and app.current.index == 4)
    assert wait_until(lambda: len(app.scene.cloud.points) == 400)
    np.testing.assert_array_equal(app.scene.cloud.points, rec[4].points().astype(np.float32))
    assert app.scene.cloud.colors.shape == (400, 3)
    # the ghost shows this frame's ground truth, the frustum the sensor
    assert app.scene.ghost.visible and app.scene.sensor is not None
    assert "frame 4" in app.fitting.truth_text.content
    assert "frame 4 / 5" in app.playback.status.content
    # the hand was placed where the recording's hand is
    np.testing.assert_allclose(app.store.theta[:3], rec.theta[0, :3])


def test_distance_colours_follow_the_pose(make_app, model):
    rec = FakeRecording(model, n_frames=2, n_points=300)
    app = make_app(fake_backends(model, recording=rec))
    app.open_recording("demo.npz")
    app.player.pause()
    assert wait_until(lambda: app.current is not None)
    app.store.set(rec.theta[app.current.index], "test")
    assert app._colour_runner.idle(5)
    on_model = app.scene.cloud.colors.copy()
    # surface samples of the true pose lie on the model: all green
    assert (on_model[:, 1] > on_model[:, 0]).all()
    far = rec.theta[app.current.index].copy()
    far[0] += 200.0
    app.store.set(far, "test")
    assert app._colour_runner.idle(5)
    off = app.scene.cloud.colors
    assert (off[:, 0] > off[:, 1]).all()  # far away: red


def test_recording_that_will_not_load_leaves_a_clear_notice(make_app, model):
    app = make_app(fake_backends(model, recording=FakeRecording(model, 2, 50)))
    assert not app.open_recording("missing.npz")
    title, body = app.notices[-1]
    assert "missing.npz" in title and "no such recording" in body
    assert _http_ok(app)
    assert app.open_recording("demo.npz")  # and it can load another one


def test_fit_runs_in_the_worker_one_at_a_time_and_moves_the_sliders(make_app, model):
    rec = FakeRecording(model, n_frames=4, n_points=200)
    fitter = FakeFitter(model, rec)
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    app.open_recording("demo.npz")
    app.player.pause()
    app.player.seek(3)
    assert wait_until(lambda: app.current is not None and app.current.index == 3)
    fitter.gate.clear()
    assert app.fit_current() == "started"
    assert wait_until(lambda: fitter.calls)
    assert [app.fit_current() for _ in range(5)] == ["busy"] * 5
    assert "already running" in app.fitting.status.content
    app.store.set_values({"pip_M": 12.0}, "slider")  # the pose stays editable meanwhile
    assert app.pose_panel.sliders["pip_M"].value == 12.0
    fitter.gate.set()
    assert app.fit_worker.idle(10)
    assert fitter.calls == [3]
    np.testing.assert_allclose(app.store.theta, rec.theta[3])
    assert app.pose_panel.sliders["pip_I"].value == rec.theta[3, 11]
    assert "residual mean **1.50 mm**" in app.fitting.status.content


def test_tracking_fits_new_frames_without_piling_up(make_app, model):
    rec = FakeRecording(model, n_frames=30, n_points=100, fps=60.0)
    fitter = FakeFitter(model, rec, delay=0.05)  # slower than the frames come
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    app.fitting.track.value = True
    app.player.loop = False
    app.open_recording("demo.npz")
    assert wait_until(lambda: not app.player.playing and app.current.index == 29, 10)
    assert app.fit_worker.idle(10)
    assert fitter.max_concurrent == 1
    assert len(fitter.calls) < 30 and app.fit_worker.dropped > 0
    assert fitter.calls[-1] == 29  # the newest frame was fitted last
    np.testing.assert_allclose(app.store.theta, rec.theta[29])


def test_failing_source_stops_with_a_notice_and_the_viewer_keeps_serving(make_app, model):
    source = FailingSource(model, n_good=3)
    app = make_app(fake_backends(model, recording=FakeRecording(model, 2, 50), source=source))
    assert app.open_source("realsense")
    assert wait_until(lambda: "stopped" in app.playback.status.content, 10)
    assert "unplugged" in app.playback.status.content
    assert app.current.index == 2 and source.closed
    assert _http_ok(app)
    assert app.open_recording("demo.npz")
    assert wait_until(lambda: app.current.raw.__class__.__name__ == "FakeFrame" and app.feed)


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
    app.store.set_values({"pip_I": 50.0, "mcp_x_I": 20.0, "x": 30.0, "pitch": 15.0}, "test")
    assert app._teach_runner.idle(5)
    t = app.teaching
    assert not t.segment_node.visible  # off until the student uses it
    t.show.value = True
    t.step.value = 2  # I_middle: P1, then P2 = Rx(pip_I)
    steps = t.steps
    np.testing.assert_allclose(t.segment_node.position, steps[2].partial[:3, 3], atol=1e-6)
    assert t.origin_frame.visible and t.posed_frame.visible
    # the PIP frame in the posed hand: at the posed PIP joint
    pip = model.forward(app.store.theta).joints["I_pip"]
    np.testing.assert_allclose(t.posed_frame.position, pip, atol=1e-6)
    np.testing.assert_allclose(t.axis_node.points[0], [[-70, 0, 0], [70, 0, 0]], atol=1e-6)
    # the point markers: the applied steps' points
    np.testing.assert_allclose(t.markers.batched_positions[2], steps[2].point, atol=1e-4)
    assert "Step 2: **P2 = Rx(pip_I)**" in t.text.content
    t.step.value = 3  # P3 = Tr(0, Ln, 0): a translation, no frame to turn about
    assert not t.origin_frame.visible and not t.posed_frame.visible
    t.step.value = len(steps) - 1
    np.testing.assert_allclose(
        t.segment_node.position, model.forward(app.store.theta).frames["I_middle"][:3, 3], atol=1e-6
    )
    assert "the segment's world frame" in t.text.content
