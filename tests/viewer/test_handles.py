"""Handles on the hand: what a drag does to the pose (inverse kinematics), and the viewer's
drags as a tab sends them (a protocol-level client: start, updates, end)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handviz.model import HandModel
from handviz.model.fingers import FINGERTIPS, finger_of
from handviz.model.parameters import INDEX, LOWER, ORIENTATION, PARAMETER_NAMES, POSITION, UPPER
from handviz.viewer.handles import PALM, follow_joint, handle_poses, palm_pose
from handviz.viewer.pose import PosePanel
from tests.conftest import wait_until
from tests.support.probe import Probe
from tests.viewer.fakes import fake_backends

START = np.zeros(21)
START[:6] = (10.0, -60.0, -500.0, 5.0, 20.0, 10.0)
START[INDEX["pip_M"]] = 30.0
START[INDEX["mcp_x_R"]] = 25.0


def _moved(before: np.ndarray, after: np.ndarray) -> set[str]:
    return {name for name, a, b in zip(PARAMETER_NAMES, before, after, strict=True) if a != b}


@pytest.mark.parametrize("side", ["right", "left"])
def test_a_fingertip_drag_moves_its_finger_alone_onto_the_handle(model, side):
    hand = model.with_side(side)
    bent = START.copy()
    bent[[INDEX["mcp_x_I"], INDEX["mcp_z_I"], INDEX["pip_I"]]] = (40.0, -10.0, 50.0)
    target = hand.forward(bent).joints["I_tip"]  # reachable: a pose puts it there
    result = follow_joint(hand, START, "I_tip", target, move_hand=False)
    assert np.linalg.norm(hand.forward(result.theta).joints["I_tip"] - target) < 0.05
    assert _moved(START, result.theta) <= set(finger_of("I_tip").parameters)
    assert ((result.theta >= LOWER) & (result.theta <= UPPER)).all()


def test_out_of_reach_the_palm_follows_only_when_asked(model):
    tip = model.forward(START).joints["M_tip"]
    far = tip + [0.0, 60.0, 0.0]  # beyond the straight finger
    alone = follow_joint(model, START, "M_tip", far, move_hand=False)
    assert _moved(START, alone.theta) <= set(finger_of("M_tip").parameters)
    along = follow_joint(model, START, "M_tip", far, move_hand=True)
    assert _moved(START, along.theta) & {"x", "y", "z"}  # the hand moved towards it
    assert along.reach["M_tip"] < 0.05 < alone.reach["M_tip"]


def test_an_mcp_drag_turns_the_palm_about_the_wrist(model):
    joints = model.forward(START).joints
    mcp, wrist = joints["I_mcp"], joints["wrist"]
    # on the sphere the MCP can reach about the wrist: a few degrees of turn away
    turned = Rotation.from_euler("z", 8.0, degrees=True).apply(mcp - wrist) + wrist
    result = follow_joint(model, START, "I_mcp", turned, move_hand=False)
    assert _moved(START, result.theta) <= {"yaw", "pitch", "roll"}
    assert np.linalg.norm(model.forward(result.theta).joints["I_mcp"] - turned) < 0.1
    np.testing.assert_array_equal(result.theta[POSITION], START[POSITION])


def test_the_palm_handle_sets_the_six_and_stays_in_the_ranges(model):
    poses = handle_poses(model, START)
    position, wxyz = poses[PALM]
    # the palm's own frame and wrist give back the pose's six
    np.testing.assert_allclose(palm_pose(model, START, wxyz, position), START, atol=1e-6)
    # turned far outside the ranges: the nearest reachable orientation, every angle in range
    wild = Rotation.from_euler("x", 170.0, degrees=True) * Rotation.from_quat(
        wxyz, scalar_first=True
    )
    theta = palm_pose(model, START, wild.as_quat(scalar_first=True), position + [30, 0, 0])
    assert (
        (theta[ORIENTATION] >= LOWER[ORIENTATION]) & (theta[ORIENTATION] <= UPPER[ORIENTATION])
    ).all()
    np.testing.assert_allclose(theta[POSITION], position + [30, 0, 0])
    np.testing.assert_array_equal(theta[6:], START[6:])  # the fingers keep their angles


def test_handles_sit_on_their_joints(model):
    for side in ("right", "left"):
        hand = model.with_side(side)
        poses, joints = handle_poses(hand, START), hand.forward(START).joints
        for tip in FINGERTIPS:
            np.testing.assert_array_equal(poses[tip][0], joints[tip])
        np.testing.assert_allclose(poses[PALM][0], joints["wrist"])


# -- the viewer, dragged as a tab drags --------------------------------------------------------
@pytest.fixture
def viewer(make_app, model):
    app = make_app(fake_backends(model))
    app.store.set(START, "test")
    return app


def _probe(app) -> Probe:
    """A tab, once the viewer knows it (its messages carry it as their client)."""
    tabs = len(app.server.get_clients())
    probe = Probe(app.url)
    assert probe.wait(lambda p: p.value("pip_I") is not None)
    assert wait_until(lambda: len(app.server.get_clients()) > tabs)
    return probe


def test_a_drag_is_one_step_moves_the_sliders_and_snaps_the_handles(viewer, model):
    pose, store = viewer.panel(PosePanel), viewer.store
    probe, other = _probe(viewer), _probe(viewer)
    try:
        before, steps = store.theta, store.history.undo_steps
        tip = model.forward(before).joints["I_tip"]
        path = [tip + [0.0, -3.0 * k, 3.5 * k] for k in range(1, 11)]
        probe.drag("/handles/I_tip", path, interval=0.02)
        assert wait_until(lambda: pose.handles.idle(0.1) and not pose.handles._dragging)
        after = store.theta
        assert _moved(before, after) and _moved(before, after) <= {"mcp_x_I", "mcp_z_I", "pip_I"}
        assert store.history.undo_steps == steps + 1  # the whole drag, one step
        # the sliders, in both tabs, show the new pose
        assert pose.sliders["pip_I"].value == after[INDEX["pip_I"]]
        for tab in (probe, other):
            assert tab.wait(lambda p: p.value("pip_I") == after[INDEX["pip_I"]])
        # every handle shown where its joint is
        poses = handle_poses(model, after)
        for name in pose.handles.shown:
            np.testing.assert_allclose(
                pose.handles.controls[name].position, poses[name][0], atol=1e-4
            )
        # undo from the other tab: exactly the pose before the drag
        other.click("Undo")
        assert wait_until(lambda: np.array_equal(store.theta, before))
        assert other.wait(lambda p: p.value("pip_I") == before[INDEX["pip_I"]])
        np.testing.assert_allclose(
            pose.handles.controls["I_tip"].position, tip, atol=1e-4
        )  # snapped back with the pose
    finally:
        probe.close()
        other.close()


def test_a_palm_drag_out_of_range_leaves_every_slider_inside_its_range(viewer, model):
    pose, store = viewer.panel(PosePanel), viewer.store
    probe = _probe(viewer)
    try:
        position, wxyz = handle_poses(model, store.theta)[PALM]
        start = Rotation.from_quat(wxyz, scalar_first=True)
        turns = [Rotation.from_euler("y", 25.0 * k, degrees=True) * start for k in range(1, 9)]
        probe.drag(
            "/handles/palm",
            [position + [2.0 * k, 0.0, 0.0] for k in range(1, 9)],
            [t.as_quat(scalar_first=True) for t in turns],
            interval=0.02,
        )
        assert wait_until(lambda: pose.handles.idle(0.1) and not pose.handles._dragging)
        theta = store.theta
        assert ((theta >= LOWER) & (theta <= UPPER)).all()
        np.testing.assert_allclose(theta[POSITION], position + [16.0, 0.0, 0.0], atol=1e-9)
        for name, slider in pose.sliders.items():
            assert slider.min <= slider.value <= slider.max, name
        assert probe.wait(lambda p: p.value("yaw") == theta[INDEX["yaw"]])
    finally:
        probe.close()


def test_slider_messages_close_together_are_one_step(viewer, monkeypatch):
    import handviz.viewer.pose as pose_module

    monkeypatch.setattr(pose_module, "SLIDER_PAUSE_S", 0.4)
    store = viewer.store
    probe = _probe(viewer)
    try:
        before, steps = store.theta, store.history.undo_steps
        for v in (10.0, 20.0, 30.0, 40.0):  # one drag of the thumb
            probe.set_value("pip_L", v)
            assert wait_until(lambda v=v: store.value("pip_L") == v)
        assert store.history.undo_steps == steps + 1
        wait_until(lambda: False, 0.5)  # let go, then a new drag
        probe.set_value("pip_L", 50.0)
        assert wait_until(lambda: store.value("pip_L") == 50.0)
        assert store.history.undo_steps == steps + 2
        probe.click("Undo")
        assert wait_until(lambda: store.value("pip_L") == 40.0)
        probe.click("Undo")
        assert wait_until(lambda: np.array_equal(store.theta, before))
    finally:
        probe.close()


def test_each_kind_of_change_from_a_tab_is_one_step_back(viewer):
    from handviz.viewer.pose import pose_text

    store, pose = viewer.store, viewer.panel(PosePanel)
    probe = _probe(viewer)
    try:
        seen = [store.theta]

        def changes(act) -> None:
            version = store.version
            act()
            assert wait_until(lambda: store.version > version)
            seen.append(store.theta)

        changes(lambda: probe.set_value("Preset", "fist"))
        other = START.copy()
        other[INDEX["pip_R"]] = 33.25
        changes(lambda: probe.set_value("JSON", pose_text(other)))  # a paste of the /fk body
        np.testing.assert_array_equal(seen[-1], other)
        changes(lambda: probe.click("Reset"))
        changes(lambda: probe.set_value("Hand", "left"))
        assert store.side == "left"
        for expected in reversed(seen[:-1]):
            version = store.version
            probe.click("Undo")
            assert wait_until(lambda v=version: store.version > v)
            np.testing.assert_array_equal(store.theta, expected)
            assert store.side == "right"
            # the widgets heard of it (the listeners ran to the end)
            assert wait_until(lambda e=expected: pose.body.value == pose_text(e))
    finally:
        probe.close()


def test_refine_from_here_keeps_the_dragged_joints(make_app, model):
    from handviz.viewer.fitting import FitPanel
    from tests.viewer.fakes import FakeRecording

    rec = FakeRecording(model, n_frames=2, n_points=200)
    got = []

    def fitter(points, hand, depth=None, init=None, targets=None):
        got.append((hand.side, None if init is None else init.copy(), targets))
        from tests.viewer.fakes import FakeFitResult

        theta = init.copy()
        theta[INDEX["pip_M"]] += 1.0  # the fit changes the pose a little
        return FakeFitResult(theta, hand.forward(theta).joint_array, 1.0, 1.0, 1.0, True)

    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    app.session.open_recording("demo.npz", play=False)
    assert wait_until(lambda: app.session.current is not None)
    pose, fit = app.panel(PosePanel), app.panel(FitPanel)
    theta = app.store.theta
    tip = model.forward(theta).joints["R_tip"]
    probe = _probe(app)
    try:
        probe.drag("/handles/R_tip", [tip + [0.0, -10.0, 12.0]], interval=0.02)
        assert wait_until(lambda: pose.handles.idle(0.1) and app.context.placed.names)
        assert app.context.placed.names == ("R_tip",)
        dragged = app.store.theta
        assert fit.fit_current(refine=True) == "started"
        assert fit.worker.idle(10)
        side, init, targets = got[-1]
        np.testing.assert_array_equal(init, dragged)  # from the pose shown
        assert list(targets) == ["R_tip"]  # where the drag left it
        np.testing.assert_allclose(targets["R_tip"], model.forward(dragged).joints["R_tip"])
        assert "kept near where you put them: R_tip" in fit.status.content
        # the fit's pose replaces the edit: nothing is placed any more; it is one step
        assert app.context.placed.names == ()
        assert app.store.undo()
        np.testing.assert_array_equal(app.store.theta, dragged)
        assert app.store.undo()
        np.testing.assert_array_equal(app.store.theta, theta)  # before the drag
        app.store.set_side("left")
        assert fit.fit_current(refine=True) == "started" and fit.worker.idle(10)
        assert got[-1][0] == "left" and got[-1][2] is None
    finally:
        probe.close()


def test_every_joints_handles_on_request(viewer, model):
    pose = viewer.panel(PosePanel)
    probe = _probe(viewer)
    try:
        controls = pose.handles.controls
        assert {n for n, c in controls.items() if c.visible} == {*FINGERTIPS, PALM}
        probe.set_value("Handles", "every joint")
        assert wait_until(lambda: all(c.visible for c in controls.values()))
        poses = handle_poses(model, viewer.store.theta)
        for name, control in controls.items():  # placed before they were shown
            np.testing.assert_allclose(control.position, poses[name][0], atol=1e-4)
        probe.set_value("Handles", "none")
        assert wait_until(lambda: not any(c.visible for c in controls.values()))
    finally:
        probe.close()


def _drawn(scene_hand) -> np.ndarray:
    return np.concatenate([handle.batched_positions for handle, _, _ in scene_hand._groups])


def _expected(scene_hand, model: HandModel, theta: np.ndarray) -> np.ndarray:
    drawing = type(scene_hand).__new__(type(scene_hand))
    drawing._groups = [(None, segs, rest) for _, segs, rest in scene_hand._groups]
    drawing.set_model(model)
    frames = model.forward(theta).frame_array
    return np.concatenate([pos for _, pos in drawing.placements(frames)])


def test_the_side_switch_draws_solves_and_teaches_a_left_hand(make_app, model):
    from handviz.viewer.teaching import TeachPanel
    from tests.viewer.fakes import FakeRecording

    rec = FakeRecording(model, n_frames=3, n_points=100)
    rec.meta = {"side": "right", "frames": [{"side": "left"}, {}, {"side": "right"}]}
    app = make_app(fake_backends(model, recording=rec))
    app.session.open_recording("demo.npz", play=False)
    assert wait_until(lambda: app.session.current is not None)
    left = model.with_side("left")
    theta = app.store.theta
    theta[INDEX["pip_I"]] = 40.0
    app.store.set(theta, "test")
    scene = app.scene
    np.testing.assert_allclose(_drawn(scene.hand), _expected(scene.hand, model, theta), atol=1e-4)
    # the ghost of frame 0 is a left hand: its meta says so
    np.testing.assert_allclose(
        _drawn(scene.ghost), _expected(scene.ghost, left, rec.theta[0]), atol=1e-4
    )
    app.store.set_side("left")
    assert app.context.model is app.model.with_side("left")
    np.testing.assert_allclose(_drawn(scene.hand), _expected(scene.hand, left, theta), atol=1e-4)
    # the handles sit on the left hand's joints, and a drag solves for it
    pose = app.panel(PosePanel)
    tips = left.forward(theta).joints
    np.testing.assert_allclose(pose.handles.controls["I_tip"].position, tips["I_tip"], atol=1e-4)
    bent = theta.copy()
    bent[INDEX["pip_M"]] = 60.0
    target = left.forward(bent).joints["M_tip"]
    assert pose.handles.drag_to("M_tip", target, np.array([1.0, 0, 0, 0]))
    assert np.linalg.norm(left.forward(app.store.theta).joints["M_tip"] - target) < 0.05
    # the teaching chain is the left hand's: its two mirrors around the right hand's factors
    teach = app.panel(TeachPanel)
    assert wait_until(lambda: teach.runner.idle(1))
    names = [s.factor.name for s in teach.steps[1:]]
    assert names[0] == "S" and names[-1] == "Sw"
    # frame 2's ground truth is a right hand again
    app.player.seek(2)
    assert wait_until(lambda: app.session.current.index == 2)
    assert wait_until(lambda: scene.ghost.side == "right")
