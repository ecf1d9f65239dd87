"""Headless Chromium through Playwright, as the browser tests, benchmarks and screenshots use it.

Debian's Chromium (/usr/bin/chromium; Playwright's own browser download does not work here),
with the flags that keep it off the network and quiet on a machine with no GPU.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@contextmanager
def chromium(playwright, viewport: dict, **options) -> Iterator:
    """A persistent Chromium context on a fresh profile; closed, and the profile removed, on exit.

    ``playwright`` is the object ``sync_playwright()`` yields; ``options`` go to
    ``launch_persistent_context`` (e.g. ``accept_downloads=True``).
    """
    profile = tempfile.mkdtemp(prefix="handviz-chromium-")
    try:
        context = playwright.chromium.launch_persistent_context(
            profile,
            executable_path=str(CHROMIUM),
            headless=True,
            args=CHROMIUM_ARGS,
            viewport=viewport,
            **options,
        )
        try:
            yield context
        finally:
            context.close()  # returns once Chromium has exited: nothing writes the profile after
    finally:
        shutil.rmtree(profile, ignore_errors=True)


_NODE_POINTS = """([name, points]) => {
  const m = window.__viserMutable, node = m.nodeRefFromName[name];
  if (!node) return null;
  m.camera.updateMatrixWorld();
  node.updateMatrixWorld(true);
  const V = m.camera.position.constructor, r = m.canvas.getBoundingClientRect();
  return points.map(p => {
    const v = new V(...p).applyMatrix4(node.matrixWorld).project(m.camera);
    return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
  });
}"""


def node_pixels(page, name: str, points) -> np.ndarray:
    """Where points given in scene node ``name``'s own frame are on the page (page pixels, for
    ``page.mouse``), through the page's three.js camera."""
    got = page.evaluate(_NODE_POINTS, [name, [[float(v) for v in p] for p in points]])
    if got is None:
        raise LookupError(f"the page has no scene node {name!r}")
    return np.array(got)


def drag_handle(page, name: str, axis: int, pixels: float, steps: int = 10) -> None:
    """Drag the arrow ``axis`` (0 x, 1 y, 2 z) of the viewer's handle ``name`` with the mouse,
    as a person does: press on the arrow, move ``pixels`` along it on the screen in ``steps``
    moves, let go."""
    from handviz.viewer.handles import SCALE_MM, handle_scale

    length = SCALE_MM[handle_scale(name)]
    tip = np.zeros(3)
    tip[axis] = 0.8 * length  # on the arrow's shaft, short of its cone
    origin, grip = node_pixels(page, f"/handles/{name}", [np.zeros(3), tip])
    direction = (grip - origin) / np.linalg.norm(grip - origin)
    page.mouse.move(*grip)
    page.mouse.down()
    for k in range(1, steps + 1):
        page.mouse.move(*(grip + direction * pixels * k / steps))
        page.wait_for_timeout(60)  # a person's pace: each move one drag message
    page.mouse.up()
