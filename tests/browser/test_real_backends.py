"""The viewer with the real depth input and fitting backend on the bundled demo recording."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from handviz.viewer.app import ViewerApp
from handviz.viewer.feeds import demo_recordings
from tests.browser.conftest import open_viewer, wait_until
from tests.conftest import free_port

SHOTS = os.environ.get("HANDVIZ_SCREENSHOTS")


@pytest.fixture(scope="module")
def viewer():
    demos = demo_recordings()
    if not demos:
        pytest.skip("no demo recording in demo_data/")
    app = ViewerApp(host="127.0.0.1", port=free_port())
    assert app.session.open_recording(demos[0])
    app.player.pause()
    app.player.seek(30)
    session = app.session
    assert wait_until(lambda: session.current is not None and session.current.index == 30, 30)
    yield app
    app.stop()


def test_fit_this_frame_on_the_demo_recording(browser_context, viewer):
    page = open_viewer(browser_context, viewer.url)
    page.get_by_role("tab", name="Fit").click()
    page.get_by_role("button", name="Fit this frame").click()
    status = page.get_by_text(re.compile(r"Fitted frame 30: residual mean [0-9.]+ mm"))
    status.wait_for(timeout=90_000)
    residual = float(re.search(r"residual mean ([0-9.]+) mm", status.inner_text()).group(1))
    assert residual < 10.0  # the model lies on the points (the fit's accuracy is not the
    # viewer's to test: tests/fitting does that)
    # the demo recording has ground truth: the panel compares the pose with it
    compared = re.compile(r"ground truth of frame 30: mean joint error [0-9.]+ mm")
    page.get_by_text(compared).wait_for()
    assert viewer.scene.ghost.visible
    if SHOTS:  # the points are beside the model by default
        page.wait_for_timeout(2000)
        page.screenshot(path=str(Path(SHOTS) / "viewer-fitted.png"))
    page.close()


def test_playback_plays_and_pauses(browser_context, viewer):
    page = open_viewer(browser_context, viewer.url)
    page.get_by_role("tab", name="Playback").click()
    start = viewer.player.frames_shown
    page.get_by_role("button", name="Play").click()
    assert wait_until(lambda: viewer.player.frames_shown > start + 10, 20)
    page.get_by_role("button", name="Pause").click()
    assert wait_until(lambda: not viewer.player.playing)
    shown = viewer.session.current.index
    page.get_by_text(re.compile(rf"frame {shown} / \d+ · .* · paused")).wait_for()
    page.close()
