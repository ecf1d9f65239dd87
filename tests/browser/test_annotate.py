"""In headless Chromium: the Annotate tab. "Set as ground truth" writes the frame's pose into
the annotation file beside the recording and the page's strip colours the frame; "Propagate"
runs to the recording's end and the page's strip shows every frame fitted.

A viewer with the real recordings and segmentation (propagation fits for real) on a copy of
the pipeline tests' 8-frame synthetic recording.
"""

from __future__ import annotations

import numpy as np
import pytest

from handviz.depth.recordings import open_recording
from handviz.pipeline.annotations import ANNOTATIONS_DIR_ENV, Annotations, annotations_path
from handviz.viewer.annotate import AnnotatePanel
from handviz.viewer.app import ViewerApp
from tests.browser.conftest import open_viewer, wait_until
from tests.conftest import free_port
from tests.pipeline import conftest as synthetic
from tests.pipeline.conftest import N_FRAMES
from tests.viewer.test_annotate import real_backends

recordings_dir, fist_npz = synthetic.recordings_dir, synthetic.fist_npz

_STRIP = """() => Array.from(document.querySelectorAll('.handviz-frame'))
  .map(c => c.getAttribute('data-state'))"""


@pytest.fixture
def viewer(fist_npz, tmp_path, monkeypatch):
    monkeypatch.setenv(ANNOTATIONS_DIR_ENV, str(tmp_path / "user-annotations"))
    app = ViewerApp(
        backends=real_backends(), host="127.0.0.1", port=free_port(), demo_dir=tmp_path / "none"
    )
    assert app.session.open_recording(fist_npz, play=False)
    assert wait_until(lambda: app.session.current is not None, 30)
    yield app
    app.stop()


def test_set_ground_truth_and_propagate_in_the_page(browser_context, viewer, fist_npz):
    rec = open_recording(fist_npz)
    viewer.store.set(rec.theta[0], "slider")
    page = open_viewer(browser_context, viewer.url, scene=False)
    try:
        page.get_by_role("tab", name="Annotate").click()
        page.get_by_role("button", name="Set as ground truth").click()
        # on disk, beside the recording: frame 0's pose, as the page's editor had it
        file = annotations_path(fist_npz)
        assert wait_until(lambda: file.exists() and 0 in Annotations(file, N_FRAMES).annotations())
        saved = Annotations(file, N_FRAMES).annotations()
        assert list(saved) == [0] and saved[0].source == "user"
        np.testing.assert_array_equal(saved[0].theta, rec.theta[0])
        assert wait_until(lambda: page.evaluate(_STRIP) == ["annotated"] + ["empty"] * 7)
        # propagated forwards to the end: every frame fitted, in the page's strip and the file
        page.get_by_role("button", name="Propagate").click()
        panel = viewer.panel(AnnotatePanel)
        assert wait_until(lambda: page.evaluate(_STRIP) == ["annotated"] + ["fitted"] * 7, 120)
        assert panel.wait_propagation(60)
        assert page.get_by_text("reached the last frame").count() == 1
        assert Annotations(file, N_FRAMES).states() == ["annotated"] + ["fitted"] * 7
    finally:
        page.close()
