"""In headless Chromium: a keyframe animation set and played (the page's hand follows the
animation's samples), the trust badge after "Fit this frame", and a click on the points that
says where the hand is (the next fit gets that hand).

One viewer with stand-ins: a recording of two hands (the segmentation finds the first by
itself), and a fitter that keeps the points it was given.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from handviz import HandModel
from handviz.fitting.quality import FitQuality
from handviz.viewer.animate import AnimatePanel
from handviz.viewer.scene import frame_client
from tests.browser.conftest import (
    close_notification,
    label_for,
    open_viewer,
    paused_viewer,
    slider_number_box,
    sliders,
    to_pixels,
    wait_camera_still,
    wait_until,
)
from tests.viewer.fakes import PointsFitter, TwoHandsRecording, fake_backends

SHOTS = os.environ.get("HANDVIZ_SCREENSHOTS")
N_CYLINDERS = 14


@pytest.fixture(scope="module")
def model():
    return HandModel()


@pytest.fixture(scope="module")
def rec(model):
    return TwoHandsRecording(model, n_frames=3, n_points=300)


@pytest.fixture(scope="module")
def fitter(model, rec):
    return PointsFitter(model, rec.theta[0])


@pytest.fixture(scope="module")
def viewer(model, rec, fitter, tmp_path_factory):
    backends = fake_backends(model, recording=rec, fitter=fitter)
    with paused_viewer(backends, tmp_path_factory.mktemp("no-demo"), "two-hands.npz") as app:
        yield app


@pytest.fixture(scope="module")
def page(browser_context, viewer):
    page = open_viewer(browser_context, viewer.url)
    yield page
    page.close()


def _shot(page, name: str) -> None:
    if SHOTS:
        page.screenshot(path=str(Path(SHOTS) / name))


_STATE = """(n) => {
  let im = null;
  window.__viserMutable.nodeRefFromName['/hand/cylinders'].traverse(c => {
    if (c.isInstancedMesh2) im = c; });
  const m = new im.matrixWorld.constructor(), out = [];
  for (let i = 0; i < n; i++) { im.getMatrixAt(i, m); out.push(m.elements.slice(12, 15)); }
  let time = null;
  for (const label of document.querySelectorAll('label')) {
    if (label.innerText.trim() !== 'Time (s)') continue;
    const thumb = document.getElementById(label.getAttribute('for'))
      .querySelector('[role=slider]');
    time = parseFloat(thumb.getAttribute('aria-valuenow'));
  }
  return [time, out];
}"""


def _shown(page) -> tuple[float, np.ndarray]:
    """The time the page shows and where its hand's cylinders are, read at once."""
    t, positions = page.evaluate(_STATE, N_CYLINDERS)
    return t, np.array(positions)


def _cylinders(viewer, model, theta) -> np.ndarray:
    return viewer.scene.hand.placements(model.forward(theta).frame_array)[1][1]


def test_two_keys_played_the_page_follows_the_animation(page, viewer, model):
    panel = viewer.panel(AnimatePanel)
    page.get_by_role("tab", name="Animate").click()
    page.get_by_role("button", name="Add key").click()
    assert wait_until(lambda: panel.timeline.animation is not None)
    box = slider_number_box(page, "Time (s)")
    box.fill("1")
    box.press("Enter")
    assert wait_until(lambda: panel.timeline.time == 1.0)
    page.get_by_role("tab", name="Pose").click()
    page.get_by_role("button", name="fist").click()
    assert wait_until(lambda: viewer.store.value("pip_I") > 45)
    page.get_by_role("tab", name="Animate").click()
    page.get_by_role("button", name="Add key").click()
    assert wait_until(lambda: len(panel.timeline.animation or ()) == 2)
    page.get_by_text("2 keys over 1 s").wait_for()
    anim = panel.timeline.animation
    assert sliders(page)["Time (s)"][:2] == (0.0, 2.0)
    page.get_by_role("button", name="Play animation").click()
    # while it plays, the page's hand is the animation's at a time near the one it shows
    # (the page draws a few frames a second here; the two can be a frame or two apart)
    frames = anim.frame_times()
    placed = np.array([_cylinders(viewer, model, theta) for theta in anim.frames()])
    seen_times = set()
    end = time.monotonic() + 20
    while time.monotonic() < end and len(seen_times) < 4:
        t, cylinders = _shown(page)
        k = int(round(t * anim.fps))
        err = np.abs(placed - cylinders[None]).max(axis=(1, 2))
        assert err.min() < 0.05, "the page's hand is at no pose of the animation"
        assert abs(int(np.argmin(err)) - k) <= 4, (t, frames[np.argmin(err)])
        seen_times.add(k)
        time.sleep(0.2)
    assert len(seen_times) >= 4  # it moved on
    _shot(page, "animate-playing.png")
    page.get_by_role("button", name="Pause animation").click()
    assert wait_until(lambda: not panel.timeline.playing)
    # paused: the pose shown is the animation's sample at the frame of the time shown (a
    # frame's time to 0.1 ms)
    t0 = panel.timeline.time

    def settled() -> bool:
        t, cylinders = _shown(page)
        frame_time = round(t * anim.fps) / anim.fps
        expected = _cylinders(viewer, model, anim.sample(frame_time))
        return frame_time == t0 and np.abs(cylinders - expected).max() < 0.02

    assert wait_until(settled)
    np.testing.assert_allclose(viewer.store.theta, anim.sample(t0), atol=1e-9)


def test_the_badge_says_how_far_to_trust_the_fit(page, viewer, fitter):
    fitter.quality = FitQuality(
        0.9, 0.62, 0.05, 0.1, 0.9, "doubtful", "the model covers 62 % of the hand"
    )
    try:
        page.get_by_role("tab", name="Fit").click()
        page.get_by_role("button", name="Fit this frame").click()
        badge = page.locator('.handviz-verdict[data-verdict="doubtful"]')
        badge.wait_for()
        assert badge.inner_text() == "DOUBTFUL"
        colour = badge.evaluate("b => getComputedStyle(b).backgroundColor")
        assert colour == "rgb(232, 163, 23)"  # amber
        page.get_by_text("fit of frame 0: the model covers 62 % of the hand").wait_for()
        _shot(page, "fit-badge.png")
    finally:
        fitter.quality = None


_CLOUD_POINT = """(i) => {
  const node = window.__viserMutable.nodeRefFromName['/cloud'];
  let pts = null; node.traverse(c => { if (c.isPoints) pts = c; });
  pts.updateMatrixWorld(true);
  const a = pts.geometry.attributes.position, m = window.__viserMutable;
  const p = new m.camera.position.constructor(a.getX(i), a.getY(i), a.getZ(i));
  p.applyMatrix4(pts.matrixWorld).project(m.camera);
  return [p.x, p.y, p.z];
}"""


def test_a_click_on_the_points_says_where_the_hand_is(page, viewer, rec, fitter):
    session = viewer.session
    page.get_by_role("tab", name="View").click()
    page.locator(f'[id="{label_for(page, "Hand points only")}"]').click()  # both hands shown
    first, second = session.current.raw.hands
    assert wait_until(lambda: len(viewer.scene.drawn_cloud()[0]) == len(first) + len(second))
    for client in viewer.server.get_clients().values():  # the camera on the hand and its points
        frame_client(client, viewer.scene.hand_extent(with_points=True))
    assert wait_camera_still(page)
    page.get_by_role("tab", name="Fit").click()
    # the second hand's point nearest the middle of that hand, where the page draws it
    centre = second.mean(axis=0)
    k = len(first) + int(np.argmin(np.linalg.norm(second - centre, axis=1)))
    assert wait_until(lambda: page.evaluate(_CLOUD_POINT, k)[2] < 1)
    (xy,) = to_pixels(page, np.array([page.evaluate(_CLOUD_POINT, k)]))
    page.mouse.click(*xy)
    assert wait_until(lambda: session.hand_at is not None)
    page.locator(".mantine-Notification-root", has_text="The hand is here").wait_for()
    marker = "() => window.__viserMutable.nodeRefFromName['/hand_point'].visible"
    assert wait_until(lambda: page.evaluate(marker))
    page.get_by_text("The points shown and fitted are the hand there").wait_for()
    np.testing.assert_array_equal(session.current.hand.points, second)
    assert wait_until(lambda: len(viewer.scene.drawn_cloud()[0]) == len(second))
    _shot(page, "hand-is-here.png")
    close_notification(page, "The hand is here")
    n = len(fitter.got)
    page.get_by_role("button", name="Fit this frame").click()
    assert wait_until(lambda: len(fitter.got) > n)
    np.testing.assert_array_equal(fitter.got[-1], second)  # the next fit got that hand
    # Clear: the segmentation chooses again (and the View's options hold again)
    page.get_by_role("button", name="Clear the hand's point").click()
    assert wait_until(lambda: session.hand_at is None and not page.evaluate(marker))
