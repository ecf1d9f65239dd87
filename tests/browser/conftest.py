"""Headless Chromium (Debian's, /usr/bin/chromium) driven by Playwright, and page helpers.

Software WebGL renders a few frames a second here, so the pages are small and the scenes light.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from handviz.viewer.app import ViewerApp
from handviz.viewer.backends import Backends
from tests.conftest import free_port
from tests.conftest import wait_until as shared_wait_until
from tests.support.browser import CHROMIUM, chromium

HAND_RECEIVED = (
    "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/hand/cylinders']"
)
VIEWPORT = {"width": 900, "height": 640}


@contextmanager
def paused_viewer(backends: Backends, demo_dir: Path, recording: str) -> Iterator[ViewerApp]:
    """A viewer on a free port with the fake backends' ``recording`` open, paused on its first
    frame; stopped afterwards."""
    app = ViewerApp(backends=backends, host="127.0.0.1", port=free_port(), demo_dir=demo_dir)
    try:
        app.session.open_recording(recording, play=False)
        assert shared_wait_until(lambda: app.session.current is not None)
        yield app
    finally:
        app.stop()


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/browser/" in str(item.fspath):
            item.add_marker(pytest.mark.browser)


@pytest.fixture(scope="module")
def browser_context():
    playwright_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.exists():
        pytest.skip("browser tests need /usr/bin/chromium (scripts/ensure-chromium.sh)")
    with (
        playwright_api.sync_playwright() as p,
        chromium(p, VIEWPORT, accept_downloads=True) as context,
    ):
        context.set_default_timeout(60_000)  # software WebGL on a busy machine: slow pages
        yield context


def open_viewer(context, url: str, viewport: dict | None = None, scene: bool = True):
    """A new tab on the viewer: connected, the GUI there; with ``scene`` also the 3D scene
    received and the WebGL notice closed."""
    page = context.new_page()
    if viewport:
        page.set_viewport_size(viewport)
    page.goto(url)
    wait_ready(page, scene)
    return page


def wait_ready(page, scene: bool = True) -> None:
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')")
    page.get_by_role("tab", name="Pose").wait_for()
    if scene:
        page.wait_for_function(HAND_RECEIVED)
        close_notification(page, "Software WebGL rendering detected", wait=2.0)


_CLOSE_NOTIFICATIONS = """(text) => {
  let n = 0;
  for (const root of document.querySelectorAll('.mantine-Notification-root')) {
    if (!root.innerText.includes(text)) continue;
    const button = root.querySelector('button');
    if (button) { button.click(); n += 1; }
  }
  return n;
}"""


def close_notification(page, text: str, wait: float = 0.0) -> bool:
    """Close the notifications containing ``text`` (waiting up to ``wait`` s for one).

    A click from script: Playwright's own click waits for the sliding notification to stand
    still, which takes seconds at software-WebGL frame rates.
    """
    end = time.monotonic() + wait
    while True:
        if page.evaluate(_CLOSE_NOTIFICATIONS, text):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.1)


def label_for(page, label: str) -> str:
    """The id of the input labelled exactly ``label``."""
    exact = re.compile(f"^{re.escape(label)}$")
    return page.locator("label", has_text=exact).first.get_attribute("for")


def slider_thumb(page, label: str):
    """The ``[role=slider]`` thumb of the viser slider labelled ``label``."""
    return page.locator(f'[id="{label_for(page, label)}"] [role=slider]')


_SLIDERS = """() => {
  const out = {};
  for (const label of document.querySelectorAll('label')) {
    const id = label.getAttribute('for');
    if (!id) continue;
    const root = document.getElementById(id);
    const thumb = root && root.querySelector('[role=slider]');
    if (!thumb) continue;
    out[label.innerText.trim()] = ['aria-valuemin', 'aria-valuemax', 'aria-valuenow'].map(
      a => parseFloat(thumb.getAttribute(a)));
  }
  return out;
}"""


def sliders(page) -> dict[str, tuple[float, float, float]]:
    """Every slider on the page: label -> (min, max, value), read in one go."""
    return {k: tuple(v) for k, v in page.evaluate(_SLIDERS).items()}


def open_folder(page, title: str, inside: str) -> None:
    """Open the GUI folder titled ``title`` (by its header, as a person does) unless the
    element labelled ``inside`` it shows already."""
    if not page.locator(f'[id="{label_for(page, inside)}"]').is_visible():
        page.get_by_text(title, exact=True).click()
        page.locator(f'[id="{label_for(page, inside)}"]').wait_for(state="visible")


def slider_number_box(page, label: str):
    """The number box beside a slider (in the same row)."""
    row = page.locator(f'[id="{label_for(page, label)}"]').locator("xpath=../..")
    return row.locator("input.mantine-NumberInput-input")


def wait_until(pred, timeout: float = 15.0) -> bool:
    """:func:`tests.conftest.wait_until` with the longer default a software-rendered page needs."""
    return shared_wait_until(pred, timeout)


_PROJECT = """([name, n]) => {
  const m = window.__viserMutable, node = m.nodeRefFromName[name], out = [];
  if (!node) return out;
  m.camera.updateMatrixWorld();
  node.updateMatrixWorld(true);
  const V = m.camera.position.constructor;
  let batched = null;
  node.traverse(c => { if (c.isInstancedMesh2) batched = c; });
  if (n > 0 && batched) {
    const M = new batched.matrixWorld.constructor();
    for (let i = 0; i < n; i++) {
      batched.getMatrixAt(i, M);
      const p = new V().setFromMatrixPosition(M).applyMatrix4(batched.matrixWorld);
      out.push(p.project(m.camera));
    }
  } else {
    out.push(node.getWorldPosition(new V()).project(m.camera));
  }
  return out.map(p => [p.x, p.y, p.z]);
}"""


def projected(page, name: str, instances: int = 0) -> np.ndarray:
    """Where a node (or the first ``instances`` instances of a batched one) is on the page's
    view, in normalised device coordinates (x, y in [-1, 1] inside the view; z < 1 in front of
    the far plane), through the page's own three.js camera."""
    return np.array(page.evaluate(_PROJECT, [name, instances])).reshape(-1, 3)


def to_pixels(page, ndc: np.ndarray) -> list[tuple[float, float]]:
    """NDC (x, y) on the page's canvas, in page pixels (for ``page.mouse``)."""
    box = page.evaluate(
        "() => { const r = window.__viserMutable.canvas.getBoundingClientRect();"
        " return [r.left, r.top, r.width, r.height]; }"
    )
    left, top, width, height = box
    return [(left + (x + 1) / 2 * width, top + (1 - y) / 2 * height) for x, y in ndc[:, :2]]


def camera_position(page) -> np.ndarray:
    return np.array(page.evaluate("() => window.__viserMutable.camera.position.toArray()"))


def wait_camera_still(page, timeout: float = 30.0) -> bool:
    """Wait until the page's camera has stopped moving (a move may be animated)."""
    last = [camera_position(page)]

    def still() -> bool:
        time.sleep(0.3)
        now = camera_position(page)
        moved = not np.allclose(now, last[0], atol=1e-3)
        last[0] = now
        return not moved

    return wait_until(still, timeout)
