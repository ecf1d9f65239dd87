"""A newcomer's first minute (issue 16): an idle server costs nothing; the first screen shows
the hand large, paused, the points beside it; the camera, points and sliders answer the mouse;
tracking says which frame it fitted and how far behind it is; a fitting process that dies is
replaced; the teaching view is in view; every panel says what it does.
"""

from __future__ import annotations

import os
import re
import signal
import threading

import numpy as np
import pytest

from handviz import HandModel
from handviz.model.geometry import SEGMENT_NAMES
from handviz.viewer.app import ViewerApp
from handviz.viewer.backends import Backends
from handviz.viewer.fitproc import ProcessFitRunner
from handviz.viewer.fitting import FitPanel
from handviz.viewer.scene import SceneDrawing
from handviz.viewer.teaching import TeachPanel
from tests.browser.conftest import (
    camera_position,
    close_notification,
    label_for,
    open_viewer,
    paused_viewer,
    projected,
    to_pixels,
    wait_camera_still,
    wait_until,
)
from tests.conftest import free_port
from tests.support.serve import cpu_share, serve_process
from tests.viewer.fakes import FakeFitter, FakeRecording, fake_backends

SMALL = {"width": 900, "height": 640}
N_CYLINDERS, N_BOXES = 14, 2  # the hand's two batched meshes
#: the cylinders' instances in the model's order: T_proximal, T_distal, I_proximal, I_middle..
CYLINDER_SEGMENTS = [s for s in SEGMENT_NAMES if s != "palm"]


def _panel_text(page) -> str:
    """The text shown (the open tab's)."""
    return page.evaluate("() => document.body.innerText")


def _visible(page, label: str) -> bool:
    return page.locator(f'[id="{label_for(page, label)}"]').is_visible()


# -- the real thing, as `make serve` starts it ---------------------------------------------------
def test_idle_server_runs_nothing_and_a_new_tab_sees_the_demo_paused_beside_the_model(
    browser_context,
):
    with serve_process(free_port(), free_port()) as served:
        assert wait_until(lambda: cpu_share(served.process.pid, 1.0) < 0.05, 30)  # settled
        # no tab open: the player and the fitting process do nothing (a behaviour check, the
        # figure is benchmarks/viewer.py's)
        assert cpu_share(served.process.pid, 4.0) < 0.05
        # the demo's scene renders slowly in software WebGL on a busy machine: time enough
        browser_context.set_default_timeout(120_000)
        try:
            page = open_viewer(browser_context, served.url, {"width": 760, "height": 520})
            page.get_by_role("tab", name="Playback").click()
        finally:
            browser_context.set_default_timeout(60_000)
        paused = re.compile(r"open_to_fist\.npz: frame 0 / 89 · .* · paused")
        assert wait_until(lambda: paused.search(_panel_text(page)), 60)
        page.wait_for_timeout(2000)
        assert paused.search(_panel_text(page))  # still frame 0: it does not play by itself
        # the points beside the model, not over it: the cloud's box and the hand's do not
        # overlap across (three.js's world, which viser turns for its +y up)
        hand = page.evaluate(
            """() => { const m = window.__viserMutable, V = m.camera.position.constructor;
              let im = null; m.nodeRefFromName['/hand/cylinders'].traverse(
                c => { if (c.isInstancedMesh2) im = c; });
              const M = new im.matrixWorld.constructor(), xs = [];
              for (let i = 0; i < 14; i++) { im.getMatrixAt(i, M);
                xs.push(new V().setFromMatrixPosition(M).applyMatrix4(im.matrixWorld).x); }
              return [Math.min(...xs), Math.max(...xs)]; }"""
        )
        cloud = page.evaluate(
            """() => { const n = window.__viserMutable.nodeRefFromName['/cloud']; let p = null;
              n.traverse(c => { if (c.isPoints) p = c; });
              p.geometry.computeBoundingBox(); p.updateMatrixWorld(true);
              const b = p.geometry.boundingBox.clone().applyMatrix4(p.matrixWorld);
              return [n.visible, n.position.x, b.min.x, b.max.x]; }"""
        )
        visible, offset, cloud_lo, cloud_hi = cloud
        assert visible and offset == SceneDrawing.CLOUD_APART_OFFSET[0]
        assert cloud_hi < hand[0] or cloud_lo > hand[1]
        page.close()


# -- one viewer with stand-ins for the rest ------------------------------------------------------
@pytest.fixture(scope="module")
def model():
    return HandModel()


@pytest.fixture(scope="module")
def rec(model):
    return FakeRecording(model, n_frames=12, n_points=800, fps=10.0)


@pytest.fixture(scope="module")
def fitter(model, rec):
    return FakeFitter(model, rec, delay=0.05)


@pytest.fixture(scope="module")
def viewer(model, rec, fitter, tmp_path_factory):
    backends = fake_backends(model, recording=rec, fitter=fitter)
    with paused_viewer(backends, tmp_path_factory.mktemp("no-demo"), "demo.npz") as app:
        yield app


@pytest.fixture(scope="module")
def page(browser_context, viewer):
    page = open_viewer(browser_context, viewer.url, SMALL)
    yield page
    page.close()


def _hand_on_view(page) -> np.ndarray:
    return np.concatenate(
        [projected(page, "/hand/cylinders", N_CYLINDERS), projected(page, "/hand/boxes", N_BOXES)]
    )


def _spread(ndc: np.ndarray) -> float:
    """The larger side of the box the points make on the view (2 = the whole view)."""
    return float((ndc[:, :2].max(axis=0) - ndc[:, :2].min(axis=0)).max())


def test_every_panel_says_what_it_does_and_one_thing_to_try(page, viewer):
    for kind in viewer.panels:
        page.get_by_role("tab", name=kind.title).click()
        help_text = page.get_by_text(kind.help[:40])
        help_text.wait_for()  # shown at the top of its tab
        assert "Try:" in help_text.inner_text()


def test_frame_the_hand_brings_the_camera_back_to_a_large_hand(page, viewer):
    page.get_by_role("tab", name="View").click()
    first = _spread(_hand_on_view(page))
    assert first > 0.5  # a new tab starts on the hand (and the points beside it)
    canvas = page.locator("canvas").first.bounding_box()
    page.mouse.move(canvas["x"] + canvas["width"] * 0.3, canvas["y"] + canvas["height"] * 0.5)
    for _ in range(6):  # zoom far out with the wheel
        page.mouse.wheel(0, 400)
        page.wait_for_timeout(150)
    assert wait_until(lambda: _spread(_hand_on_view(page)) < first * 0.6)
    away = camera_position(page)
    page.get_by_role("button", name="Frame the hand").click()
    assert wait_until(lambda: _spread(_hand_on_view(page)) > 0.8)  # the hand alone, large
    assert np.linalg.norm(camera_position(page) - away) > 100.0
    hand = _hand_on_view(page)
    # all of it in view, left of the panel (which covers the right ~400 px)
    panel = 2 * 400 / SMALL["width"]
    assert (np.abs(hand[:, :2]) < 1).all() and (hand[:, 0] < 1 - panel + 0.05).all()


def test_hide_points_hides_them(page, viewer):
    page.get_by_role("tab", name="View").click()
    visible = "() => window.__viserMutable.nodeRefFromName['/cloud'].visible"
    assert page.evaluate(visible)
    page.get_by_text("Hide points").click()
    assert wait_until(lambda: not page.evaluate(visible))
    assert viewer.scene.points_hidden
    page.get_by_text("Hide points").click()
    assert wait_until(lambda: page.evaluate(visible))


def test_clicking_a_segment_opens_its_fingers_sliders(page, viewer):
    page.get_by_role("tab", name="Pose").click()
    page.get_by_role("tab", name="View").click()
    page.get_by_role("button", name="Frame the hand").click()
    assert wait_camera_still(page)
    page.get_by_role("tab", name="Pose").click()
    assert not _visible(page, "pip_M") and not _visible(page, "roll")
    middle = CYLINDER_SEGMENTS.index("M_middle")
    (xy,) = to_pixels(page, projected(page, "/hand/cylinders", N_CYLINDERS)[[middle]])
    page.mouse.click(*xy)
    # it says what it opened ...
    page.locator(".mantine-Notification-root", has_text="middle middle phalanx").wait_for()
    # ... and shows it
    page.locator(f'[id="{label_for(page, "pip_M")}"]').wait_for(state="visible")
    assert _visible(page, "mcp_x_M") and not _visible(page, "pip_L")
    # the palm opens the wrist's groups
    (xy,) = to_pixels(page, projected(page, "/hand/boxes", N_BOXES)[[0]])
    page.mouse.click(*xy)
    page.locator(".mantine-Notification-root", has_text="palm: Wrist position").wait_for()
    page.locator(f'[id="{label_for(page, "roll")}"]').wait_for(state="visible")
    assert _visible(page, "x")
    close_notification(page, "Pose tab")


def test_tracking_compares_the_fitted_frame_with_its_own_ground_truth(page, viewer, fitter):
    fit = viewer.panel(FitPanel)
    player = viewer.player
    player.seek(1)
    assert wait_until(lambda: viewer.session.current.index == 1)
    page.get_by_role("tab", name="Fit").click()
    fitter.turns = threading.Semaphore(0)  # each fit answers when the test lets it
    try:
        page.get_by_text("Track while playing").click()
        assert wait_until(lambda: fitter.calls and fitter.calls[-1] == 1)  # fitting frame 1
        for i in (2, 3, 4, 5):  # the playback moves on meanwhile
            player.seek(i)
            assert wait_until(lambda i=i: viewer.session.current.index == i)
        fitter.turns.release()  # frame 1's fit comes back, frame 5 on screen
        page.get_by_text(re.compile(r"Tracked frame 1: residual")).wait_for()
        text = _panel_text(page)
        assert "fitted frame 1, 4 frames behind the playback (frame 5 on screen)" in text
        assert "Fitting cannot keep up with the playback: 3 frames skipped" in text
        # the ground truth line is frame 1's, which the fake fitter answers exactly
        assert "Fitted pose vs ground truth of frame 1: mean joint error 0.0 mm" in text
        fitter.turns.release()  # then frame 5's (2, 3 and 4 were skipped)
        page.get_by_text(re.compile(r"Tracked frame 5: residual")).wait_for()
        page.get_by_text("ground truth of frame 5: mean joint error 0.0 mm").wait_for()
        assert "fitted frame 5, 0 frames behind" in _panel_text(page)
    finally:
        fitter.turns = None
        page.get_by_text("Track while playing").click()
    assert wait_until(lambda: not fit.track.value) and fit.worker.idle(10)


def test_fit_this_frame_while_playing_pauses_on_that_frame(page, viewer, rec):
    player = viewer.player
    page.get_by_role("tab", name="Playback").click()
    page.get_by_role("button", name="Play").click()
    start = player.frames_shown
    assert wait_until(lambda: player.frames_shown > start + 3)
    page.get_by_role("tab", name="Fit").click()
    page.get_by_role("button", name="Fit this frame").click()
    status = page.get_by_text(re.compile(r"Fitted frame \d+: residual"))
    status.wait_for()
    n = int(re.search(r"Fitted frame (\d+)", status.inner_text()).group(1))
    assert not player.playing
    assert wait_until(lambda: viewer.session.current.index == n)
    # the fit is seen against its own frame's points, and compared with its ground truth
    np.testing.assert_array_equal(viewer.scene.cloud.points, rec[n].points().astype(np.float32))
    truth = f"Fitted pose vs ground truth of frame {n}: mean joint error 0.0 mm"
    page.get_by_text(truth).wait_for()
    page.get_by_role("tab", name="Playback").click()
    page.get_by_text(re.compile(rf"frame {n} / 11 · .* · paused")).wait_for()


def test_look_at_the_whole_path_frames_the_teaching_geometry(page, viewer):
    page.get_by_role("tab", name="Teach").click()
    for _ in range(2):
        page.get_by_role("button", name="next factor ▶").click()
    assert wait_until(lambda: viewer.panel(TeachPanel).step.value == 2)
    sensor = "() => window.__viserMutable.nodeRefFromName['/sensor'].visible"
    assert wait_until(lambda: not page.evaluate(sensor))  # the frustum is out of the way
    page.get_by_role("button", name="Look at the whole path").click()

    def teaching_on_view() -> np.ndarray:
        return np.concatenate(
            [
                projected(page, "/teaching/rest_hand/cylinders", N_CYLINDERS),
                projected(page, "/teaching/segment"),
                projected(page, "/teaching/points", 3),  # the rest point and two steps
                projected(page, "/teaching/current_frame"),
                projected(page, "/teaching/posed_frame"),
            ]
        )

    assert wait_until(lambda: _spread(teaching_on_view()) > 0.7, 60) and wait_camera_still(page)
    on_view = teaching_on_view()
    assert _spread(on_view) > 0.7
    panel = 2 * 400 / SMALL["width"]
    assert (np.abs(on_view[:, :2]) < 1).all() and (on_view[:, 0] < 1 - panel + 0.05).all()
    page.get_by_text("Show in scene").click()  # off again: the frustum comes back
    assert wait_until(lambda: page.evaluate(sensor))


# -- the real fitting process, killed ------------------------------------------------------------
def test_a_killed_fitting_process_is_reported_and_replaced(browser_context, model, tmp_path):
    rec = FakeRecording(model, n_frames=3, n_points=400, arrays=True)
    app = ViewerApp(
        backends=Backends(open_recording=lambda path: rec),
        host="127.0.0.1",
        port=free_port(),
        demo_dir=tmp_path,
    )
    try:
        app.session.open_recording("cloud.npz", play=False)
        page = open_viewer(browser_context, app.url, SMALL)
        page.get_by_role("tab", name="Fit").click()
        runner = app.panel(FitPanel).runner
        assert isinstance(runner, ProcessFitRunner)
        assert runner.wait_ready(120)  # started when the tab opened
        # killed between fits: every tab hears of it, a new process is ready at once
        old = runner.pid
        os.kill(old, signal.SIGKILL)
        notice = page.locator(".mantine-Notification-root", has_text="fitting process stopped")
        notice.wait_for()
        assert "SIGKILL" in notice.inner_text() and "between fits" in notice.inner_text()
        assert wait_until(lambda: runner.pid not in (None, old), 30)
        page.get_by_text("A new fitting process is ready").wait_for(timeout=120_000)
        close_notification(page, "fitting process stopped")
        # killed during a fit: that fit is lost, said in every tab, not left as if current
        page.get_by_role("button", name="Fit this frame").click()
        assert wait_until(lambda: runner.fitting is not None, 60)
        os.kill(runner.pid, signal.SIGKILL)
        page.locator(".mantine-Notification-root", has_text="Fit of frame 0 lost").wait_for()
        page.get_by_text(re.compile(r"Fit of frame 0 lost: the fitting process")).wait_for()
        page.get_by_text("A new fitting process is ready").wait_for(timeout=120_000)
        close_notification(page, "Fit of frame 0 lost")
        # and the new one fits
        page.get_by_role("button", name="Fit this frame").click()
        page.get_by_text(re.compile(r"Fitted frame 0: residual")).wait_for(timeout=120_000)
        page.close()
    finally:
        app.stop()
