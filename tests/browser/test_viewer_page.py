"""The viewer in headless Chromium: sliders, pose, fitting, teaching, export, notices.

One viewer per module, with a small recording built from the model and a stand-in fitter that
answers with the frame's ground truth (the real fitting backend has its own browser test in
test_real_backends.py).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from handviz import HandModel
from handviz.model.parameters import INDEX, PARAMETERS
from handviz.viewer.app import ViewerApp
from handviz.viewer.pose import POSITION_RANGES
from handviz.viewer.teaching import TeachPanel, chain_steps, segment_points
from tests.browser.conftest import (
    HAND_RECEIVED,
    close_notification,
    open_folder,
    open_viewer,
    slider_number_box,
    slider_thumb,
    sliders,
    wait_until,
)
from tests.conftest import free_port
from tests.viewer.fakes import FailingSource, FakeFitter, FakeRecording, fake_backends

#: set to a folder to keep the screenshots (the README's come from scripts in benchmarks/)
SHOTS = os.environ.get("HANDVIZ_SCREENSHOTS")


@pytest.fixture(scope="module")
def model():
    return HandModel()


@pytest.fixture(scope="module")
def rec(model):
    return FakeRecording(model, n_frames=8, n_points=1500)


@pytest.fixture(scope="module")
def fitter(model, rec):
    return FakeFitter(model, rec, delay=0.2)


@pytest.fixture(scope="module")
def viewer(model, rec, fitter, tmp_path_factory):
    source = FailingSource(model, n_good=2)
    app = ViewerApp(
        backends=fake_backends(model, recording=rec, fitter=fitter, source=source),
        host="127.0.0.1",
        port=free_port(),
        demo_dir=tmp_path_factory.mktemp("no-demo"),
    )
    app.session.open_recording("demo.npz")
    app.player.pause()
    app.player.seek(5)
    assert wait_until(lambda: app.session.current is not None and app.session.current.index == 5)
    yield app
    app.stop()


@pytest.fixture(scope="module")
def page(browser_context, viewer):
    page = open_viewer(browser_context, viewer.url)
    yield page
    page.close()


def _instance_translation(page, node: str, i: int) -> np.ndarray:
    """The translation of instance ``i`` of a batched mesh as three.js holds it."""
    return np.array(
        page.evaluate(
            """([node, i]) => {
              let im = null;
              window.__viserMutable.nodeRefFromName[node].traverse(c => {
                if (c.isInstancedMesh2) im = c; });
              const m = new im.matrixWorld.constructor(); im.getMatrixAt(i, m);
              return m.elements.slice(12, 15); }""",
            [node, i],
        )
    )


def test_page_loads_from_the_bundled_client_with_no_internet(browser_context, viewer):
    page = browser_context.new_page()
    outside = []

    def only_loopback(route):
        url = route.request.url
        if re.match(r"^(https?|wss?)://127\.0\.0\.1[:/]|^(data|blob):", url):
            route.continue_()
        else:
            outside.append(url)
            route.abort()

    page.route("**/*", only_loopback)
    page.goto(viewer.url)
    page.wait_for_function(HAND_RECEIVED)
    assert page.get_by_role("tab", name="Pose").is_visible()
    assert outside == []
    page.close()


def test_21_pose_sliders_with_the_documented_ranges(page):
    page.get_by_role("tab", name="Pose").click()
    found = sliders(page)
    assert len(found) == 21
    for p in PARAMETERS:
        lo, hi = (p.min, p.max) if p.unit == "deg" else POSITION_RANGES[p.name]
        assert found[p.name][:2] == (lo, hi), p.name


def test_number_box_and_keyboard_drive_the_served_pose(page, viewer, model, browser_context):
    page.get_by_role("tab", name="Pose").click()
    open_folder(page, "Index (I)", "pip_I")
    open_folder(page, "Middle (M)", "mcp_x_M")
    box = slider_number_box(page, "pip_I")
    box.fill("45")
    box.press("Enter")
    assert wait_until(lambda: viewer.store.value("pip_I") == 45.0)
    # the derived DIP is shown beside its finger
    dip = page.locator("label", has_text="dip_I = 2/3 pip").first.get_attribute("for")
    assert wait_until(lambda: page.locator(f'[id="{dip}"]').input_value() == "30")
    # the page's hand moved: the index distal cylinder sits where the served pose puts it
    frames = model.forward(viewer.store.theta).frame_array
    # node 1 holds the cylinders: T_proximal, T_distal, I_proximal, I_middle, I_distal, ...
    expected = viewer.scene.hand.placements(frames)[1][1][4]
    assert wait_until(
        lambda: np.allclose(_instance_translation(page, "/hand/cylinders", 4), expected, atol=0.01)
    )
    before = viewer.store.value("mcp_x_M")
    thumb = slider_thumb(page, "mcp_x_M")
    thumb.focus()
    for _ in range(4):
        thumb.press("ArrowRight")
    assert wait_until(lambda: viewer.store.value("mcp_x_M") == before + 4 * 0.5)
    # every tab sees the same pose
    other = open_viewer(browser_context, viewer.url)
    assert slider_thumb(other, "pip_I").get_attribute("aria-valuenow") == "45"
    assert float(slider_thumb(other, "mcp_x_M").get_attribute("aria-valuenow")) == before + 2
    other.close()


def test_preset_buttons_and_reset(page, viewer):
    page.get_by_role("tab", name="Pose").click()
    page.get_by_role("button", name="fist").click()
    assert wait_until(lambda: viewer.store.value("pip_M") == 110.0)
    assert wait_until(lambda: slider_thumb(page, "pip_M").get_attribute("aria-valuenow") == "110")
    page.get_by_role("button", name="Reset").click()
    assert wait_until(lambda: np.array_equal(viewer.store.theta, viewer.session.home))


def test_fit_this_frame_finishes_reports_a_residual_and_moves_the_sliders(page, viewer, rec):
    page.get_by_role("tab", name="Fit").click()
    page.get_by_role("button", name="Fit this frame").click()
    page.get_by_text(re.compile(r"Fitted frame 5: residual mean 1\.50 mm")).wait_for()
    np.testing.assert_allclose(viewer.store.theta, rec.theta[5])
    page.get_by_role("tab", name="Pose").click()
    want = rec.theta[5, INDEX["pip_I"]]
    thumb = slider_thumb(page, "pip_I")
    assert wait_until(lambda: abs(float(thumb.get_attribute("aria-valuenow")) - want) < 1e-6)


def _choose(page, label: str, option: str) -> None:
    ident = page.locator("label", has_text=re.compile(f"^{label}$")).first.get_attribute("for")
    page.locator(f'[id="{ident}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


def test_teaching_panel_shows_the_chain_and_steps_through_it(page, viewer, model):
    page.get_by_role("tab", name="Teach").click()
    text = page.locator(".mantine-TypographyStylesProvider-root, div").filter(has_text="T(θ) =")
    page.get_by_text(re.compile(r"T\(θ\) = T8 T5 T6 T7 T4 T2 T3 P3 P2 P1")).wait_for()
    _choose(page, "Segment", "L_distal")
    page.get_by_text(re.compile(r"T\(θ\) = T8 T5 T6 T7 T4 T2 T3 P3 P2 N3 N2 N1")).wait_for()
    assert text.count() > 0
    for _ in range(3):
        page.get_by_role("button", name="next factor ▶").click()
    assert wait_until(lambda: viewer.panel(TeachPanel).step.value == 3)
    page.get_by_text(re.compile(r"Step 3: N3 = Tr\(0, Lm, 0\)")).wait_for()
    # the segment drawn in the page is at the partial product of the last three factors,
    # in rest-pose coordinates drawn beside the hand
    chain = model.chain("L_distal", viewer.store.theta)
    point = next(iter(segment_points(model, "L_distal").values()))
    want = chain_steps(chain, point)[3].partial[:3, 3] + viewer.panel(TeachPanel).origin

    def drawn():
        node = "window.__viserMutable.nodeRefFromName['/teaching/segment']"
        return np.array(page.evaluate(f"() => {node}.position.toArray()"))

    assert wait_until(lambda: np.allclose(drawn(), want, atol=0.01))
    assert viewer.panel(TeachPanel).show.value  # stepping turned the overlay on
    if SHOTS:
        page.screenshot(path=str(Path(SHOTS) / "teaching.png"))


def test_export_downloads_the_posed_mesh(page, viewer, model, tmp_path):
    page.get_by_role("tab", name="Export").click()
    with page.expect_download() as info:
        page.get_by_role("button", name="Mesh (GLB)").click()
    path = tmp_path / "hand.glb"
    info.value.save_as(path)
    mesh = trimesh.load(path, force="mesh")
    np.testing.assert_allclose(mesh.bounds, model.mesh(viewer.store.theta).bounds, atol=1e-3)
    with page.expect_download() as info:
        page.get_by_role("button", name="Pose (JSON)").click()
    assert info.value.suggested_filename == "pose.json"


def test_screenshot_is_not_blank(page, viewer):
    page.get_by_role("tab", name="Pose").click()
    page.wait_for_timeout(1500)  # software WebGL: let a few frames render
    shot = page.screenshot()
    if SHOTS:
        Path(SHOTS, "viewer.png").write_bytes(shot)
    img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"))
    scene = img[:, : img.shape[1] // 2]  # the left half is 3D view (the panel is on the right)
    assert len(np.unique(scene.reshape(-1, 3), axis=0)) > 200
    # the hand and the points are coloured; background and grid are grey
    saturation = scene.max(axis=2).astype(int) - scene.min(axis=2)
    assert (saturation > 60).sum() > 2000


def test_failing_source_and_bad_recording_show_notices(page, viewer):
    viewer.session.open_source("realsense")
    page.locator(".mantine-Notification-root", has_text="Source 'realsense' stopped").wait_for()
    assert page.get_by_text("unplugged").count() > 0
    close_notification(page, "Source 'realsense' stopped")
    assert not viewer.session.open_recording("missing.npz")
    page.locator(".mantine-Notification-root", has_text="Recording not loaded").wait_for()
    # the viewer keeps serving: a slider still moves the pose
    page.get_by_role("tab", name="Pose").click()
    open_folder(page, "Ring (R)", "pip_R")
    box = slider_number_box(page, "pip_R")
    box.fill("33")
    box.press("Enter")
    assert wait_until(lambda: viewer.store.value("pip_R") == 33.0)


def test_load_a_pose_file_and_paste_an_fk_body(page, viewer, tmp_path):
    page.get_by_role("tab", name="Pose").click()
    good = tmp_path / "pose.json"
    good.write_text('{"theta": {"pip_I": 12.5, "mcp_x_L": 40, "x": 5, "z": -480}}')
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name="Load pose (JSON)").click()
    chooser.value.set_files(str(good))
    assert wait_until(lambda: viewer.store.value("mcp_x_L") == 40.0)
    assert viewer.store.value("pip_I") == 12.5 and viewer.store.value("z") == -480.0
    bad = tmp_path / "bad.json"
    bad.write_text('{"theta": {"pip_I": 500}}')
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name="Load pose (JSON)").click()
    chooser.value.set_files(str(bad))
    note = page.locator(".mantine-Notification-root", has_text="Pose file 'bad.json' not loaded")
    note.wait_for()
    assert "pip_I" in note.inner_text() and "[0, 120]" in note.inner_text()
    assert viewer.store.value("pip_I") == 12.5  # nothing changed
    close_notification(page, "Pose file 'bad.json' not loaded")
    # the /fk body: shown for the current pose; a pasted body is applied
    page.get_by_text("Pose as POST /fk body").click()
    body = page.locator("textarea").first
    body.wait_for()
    assert '"mcp_x_L": 40.0' in body.input_value()
    body.fill('{"theta": {"pip_R": 66}, "clamp": fal')  # half typed: said, not applied
    page.get_by_text(re.compile("Not applied: not valid JSON")).wait_for()
    body.fill('{"theta": {"pip_R": 66}, "clamp": false}')
    assert wait_until(lambda: viewer.store.value("pip_R") == 66.0)
    assert viewer.store.value("mcp_x_L") == 0.0  # a body is a whole pose: missing names are 0
