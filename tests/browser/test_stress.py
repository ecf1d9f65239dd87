"""Behaviour under stress: ten tabs, a tab closed during a fit, a slider dragged continuously."""

from __future__ import annotations

import numpy as np
import pytest

from handviz import HandModel
from handviz.viewer.app import ViewerApp
from handviz.viewer.fitting import FitPanel
from tests.browser.conftest import (
    label_for,
    open_folder,
    open_viewer,
    slider_number_box,
    slider_thumb,
    sliders,
    wait_until,
)
from tests.conftest import free_port
from tests.support.probe import Probe
from tests.viewer.fakes import FakeFitter, FakeRecording, fake_backends

SMALL = {"width": 760, "height": 560}


@pytest.fixture(scope="module")
def model():
    return HandModel()


@pytest.fixture(scope="module")
def rec(model):
    return FakeRecording(model, n_frames=4, n_points=300)


@pytest.fixture(scope="module")
def fitter(model, rec):
    return FakeFitter(model, rec)


@pytest.fixture(scope="module")
def viewer(model, rec, fitter, tmp_path_factory):
    app = ViewerApp(
        backends=fake_backends(model, recording=rec, fitter=fitter),
        host="127.0.0.1",
        port=free_port(),
        demo_dir=tmp_path_factory.mktemp("no-demo"),
    )
    app.session.open_recording("demo.npz")
    app.player.pause()
    app.player.seek(2)
    assert wait_until(lambda: app.session.current is not None and app.session.current.index == 2)
    yield app
    app.stop()


def test_ten_clients_see_one_pose_and_leave_the_server_serving(browser_context, viewer):
    # One browser tab and nine protocol-level clients (tests.support.probe): each takes the
    # same websocket messages as a tab; ten rendering tabs do not fit on a 2-core test machine.
    page = open_viewer(browser_context, viewer.url, SMALL)
    probes = [Probe(viewer.url) for _ in range(9)]
    assert wait_until(lambda: len(viewer.server.get_clients()) == 10)
    viewer.store.set_values({"pip_L": 42.0}, "test")
    for probe in probes:
        assert probe.wait(lambda p: p.value("pip_L") == 42.0), "a client missed the pose"
    assert wait_until(lambda: sliders(page)["pip_L"][2] == 42.0)
    # one client moves a slider, the nine others (and the tab) follow
    probes[4].set_value("mcp_x_R", 21.0)
    assert wait_until(lambda: viewer.store.value("mcp_x_R") == 21.0)
    for probe in probes:
        assert probe.wait(lambda p: p.value("mcp_x_R") == 21.0)
    assert wait_until(lambda: sliders(page)["mcp_x_R"][2] == 21.0)
    # and the tab moves one for everyone
    open_folder(page, "Thumb (T)", "dip_T")
    box = slider_number_box(page, "dip_T")
    box.fill("12")
    box.press("Enter")
    for probe in probes:
        assert probe.wait(lambda p: p.value("dip_T") == 12.0)
    for probe in probes:
        probe.close()
    page.close()
    assert wait_until(lambda: len(viewer.server.get_clients()) == 0)
    page = open_viewer(browser_context, viewer.url, SMALL)
    assert sliders(page)["mcp_x_R"][2] == 21.0
    page.close()


def test_tab_closed_during_a_fit(browser_context, viewer, fitter, rec):
    page = open_viewer(browser_context, viewer.url, SMALL)
    fitter.gate.clear()
    calls = len(fitter.calls)
    page.get_by_role("tab", name="Fit").click()
    page.get_by_role("button", name="Fit this frame").click()
    assert wait_until(lambda: len(fitter.calls) == calls + 1)
    page.close()  # the tab goes away while the fit runs
    assert wait_until(lambda: len(viewer.server.get_clients()) == 0)
    fitter.gate.set()
    assert viewer.panel(FitPanel).worker.idle(10)
    np.testing.assert_allclose(viewer.store.theta, rec.theta[2])
    assert "Fitted frame 2" in viewer.panel(FitPanel).status.content
    # a client that connects now sees the fitted pose
    probe = Probe(viewer.url)
    assert probe.wait(lambda p: abs(p.value("pip_I") - rec.theta[2, 11]) < 1e-9)
    probe.close()


def test_slider_dragged_continuously(browser_context, viewer, fitter):
    page = open_viewer(browser_context, viewer.url, SMALL)
    changes = []
    viewer.store.subscribe(lambda theta, source: changes.append(source))
    calls = len(fitter.calls)
    open_folder(page, "Middle (M)", "pip_M")
    thumb = slider_thumb(page, "pip_M")
    root = page.locator(f'[id="{label_for(page, "pip_M")}"]')
    root.scroll_into_view_if_needed()
    track = root.bounding_box()
    y = track["y"] + track["height"] / 2
    page.mouse.move(track["x"] + 2, y)
    page.mouse.down()
    for k in range(1, 13):  # a continuous drag over most of the track
        page.mouse.move(track["x"] + track["width"] * 0.9 * k / 12, y)
    page.mouse.up()
    final = float(thumb.get_attribute("aria-valuenow"))
    assert final > 60
    # the server ends on the value the page shows, after many intermediate updates
    assert wait_until(lambda: viewer.store.value("pip_M") == final)
    assert changes.count("slider") >= 3
    # moving a slider never starts a fit
    assert len(fitter.calls) == calls
    # and the page's hand followed
    assert wait_until(lambda: sliders(page)["pip_M"][2] == final)
    page.close()
