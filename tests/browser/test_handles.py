"""Handles in headless Chromium: a fingertip dragged with the mouse (real pointer events on the
handle's arrow) bends its finger in the served pose and in every tab's sliders; Undo gives the
pose before the drag back exactly."""

from __future__ import annotations

import numpy as np
import pytest

from handviz import HandModel
from handviz.model.fingers import finger_of
from handviz.model.parameters import INDEX, PARAMETER_NAMES, PARAMETERS
from handviz.viewer.pose import PosePanel
from tests.browser.conftest import (
    open_folder,
    open_viewer,
    paused_viewer,
    slider_number_box,
    slider_thumb,
    wait_camera_still,
    wait_until,
)
from tests.support.browser import drag_handle, node_pixels
from tests.viewer.fakes import FakeRecording, fake_backends

#: wide enough that the hand stands clear of the GUI panel
WIDE = {"width": 1200, "height": 800}


@pytest.fixture(scope="module")
def model():
    return HandModel()


@pytest.fixture(scope="module")
def viewer(model, tmp_path_factory):
    backends = fake_backends(model, recording=FakeRecording(model, n_frames=4, n_points=600))
    with paused_viewer(backends, tmp_path_factory.mktemp("no-demo"), "demo.npz") as app:
        yield app


def _slider_value(page, name: str) -> float:
    return float(slider_thumb(page, name).get_attribute("aria-valuenow"))


def _shows(page, theta: np.ndarray, names) -> bool:
    """The page's sliders show ``theta``'s values (to their step) for ``names``."""
    return all(abs(_slider_value(page, n) - theta[INDEX[n]]) <= 0.25 for n in names)


def test_a_mouse_drag_of_a_fingertip_bends_its_finger_in_every_tab_and_undo_undoes_it(
    browser_context, viewer, model
):
    store, handles = viewer.store, viewer.panel(PosePanel).handles
    index = finger_of("I_tip").parameters
    tab, other = open_viewer(browser_context, viewer.url, WIDE), None
    try:
        other = open_viewer(browser_context, viewer.url, WIDE)
        for page in (tab, other):
            open_folder(page, "Index (I)", "pip_I")
        assert wait_camera_still(tab)
        before, steps = store.theta, store.history.undo_steps
        on_screen = node_pixels(tab, "/handles/I_tip", [np.zeros(3)])[0]
        # the arrow that points out of the palm: dragged along it, the finger bends
        drag_handle(tab, "I_tip", axis=2, pixels=70)
        assert wait_until(lambda: handles.solves > 0 and handles.idle(0.1))
        assert wait_until(lambda: not handles._dragging)
        after = store.theta
        moved = {n for n, a, b in zip(PARAMETER_NAMES, before, after, strict=True) if a != b}
        assert moved and moved <= set(index)  # the index finger alone
        assert store.history.undo_steps == steps + 1  # the whole drag: one step
        ranges = {p.name: (p.min, p.max) for p in PARAMETERS}
        for name in index:
            lo, hi = ranges[name]
            assert lo <= after[INDEX[name]] <= hi
        # both tabs' sliders and number boxes show the dragged pose, inside their ranges
        for page in (tab, other):
            assert wait_until(lambda p=page: _shows(p, after, index))
            for name in index:
                thumb = slider_thumb(page, name)
                lo, hi = (float(thumb.get_attribute(a)) for a in ("aria-valuemin", "aria-valuemax"))
                assert lo <= _slider_value(page, name) <= hi
            box = float(slider_number_box(page, "mcp_x_I").input_value())
            assert abs(box - after[INDEX["mcp_x_I"]]) <= 0.25
        # the handle sits on the dragged fingertip in the page
        tip = model.forward(after).joints["I_tip"]
        assert wait_until(lambda: np.allclose(handles.controls["I_tip"].position, tip, atol=1e-3))
        moved_to = node_pixels(tab, "/handles/I_tip", [np.zeros(3)])[0]
        assert np.linalg.norm(moved_to - on_screen) > 10  # pixels: the page's handle went along
        # Undo, pressed in the other tab: exactly the pose before the drag, in both tabs
        other.get_by_role("button", name="Undo").click()
        assert wait_until(lambda: np.array_equal(store.theta, before))
        for page in (tab, other):
            assert wait_until(lambda p=page: _shows(p, before, index))
        start = model.forward(before).joints["I_tip"]
        assert wait_until(lambda: np.allclose(handles.controls["I_tip"].position, start, atol=1e-3))
        # and the page's handle is back where it was on the screen
        assert wait_until(
            lambda: (
                np.linalg.norm(node_pixels(tab, "/handles/I_tip", [np.zeros(3)])[0] - on_screen)
                < 1.0
            )
        )
    finally:
        tab.close()
        if other is not None:
            other.close()
