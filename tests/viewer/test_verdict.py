"""How far to trust a fit, in the Fit tab: the badge for each verdict, after a fit and while
tracking."""

from __future__ import annotations

import re

import numpy as np

from handviz.fitting.quality import FitQuality
from handviz.viewer.fitting import FitPanel
from handviz.viewer.verdict import VERDICT_COLOURS, verdict_badge, verdict_text
from tests.conftest import wait_until
from tests.viewer.fakes import FakeFitResult, FakeFitter, FakeRecording, fake_backends

REASONS = {
    "ok": "the model and the frame agree",
    "doubtful": "the sensor sees through 22 % of the model",
    "failed": "only 31 % of the points lie on the model; the model covers 60 % of the hand",
}


def quality(verdict: str) -> FitQuality:
    return FitQuality(0.9, 0.8, 0.05, 0.1, 0.9, verdict, REASONS[verdict])


def result(q: FitQuality | None) -> FakeFitResult:
    return FakeFitResult(np.zeros(21), np.zeros((20, 3)), 1.0, 1.0, 5.0, True, q)


def test_the_badge_says_each_verdict_in_its_colour_with_the_reason():
    seen = set()
    for verdict in ("ok", "doubtful", "failed"):
        badge = verdict_badge(result(quality(verdict)), 7)
        assert re.search(rf'data-verdict="{verdict}"[^>]*>{verdict}</span>', badge)
        assert f"background:{VERDICT_COLOURS[verdict]}" in badge
        assert f"fit of frame 7: {REASONS[verdict]}" in badge
        seen.add(VERDICT_COLOURS[verdict])
    assert len(seen) == 3  # three colours
    # a result without a quality says so rather than guessing
    assert verdict_text(result(None))[0] == "not measured"
    assert "not measured" in verdict_badge(result(None), 2)
    # the reason is text, not markup
    odd = FitQuality(0.9, 0.8, 0.05, 0.1, 0.9, "ok", "<b>x</b> & y")
    assert "&lt;b&gt;x&lt;/b&gt; &amp; y" in verdict_badge(result(odd), 1)


def test_the_fit_tab_shows_the_verdict_of_a_fit_and_of_each_tracked_frame(make_app, model):
    rec = FakeRecording(model, n_frames=6, n_points=150)
    fitter = FakeFitter(model, rec)
    app = make_app(fake_backends(model, recording=rec, fitter=fitter))
    fit = app.panel(FitPanel)
    app.session.open_recording("demo.npz", play=False)
    assert wait_until(lambda: app.session.current is not None)
    assert fit.verdict.content == ""  # no fit, no badge
    fitter.quality = quality("ok")
    assert fit.fit_current() == "started" and fit.worker.idle(10)
    assert 'data-verdict="ok"' in fit.verdict.content
    assert "fit of frame 0: the model and the frame agree" in fit.verdict.content
    # tracking: a doubtful frame shows it, with its reason
    fitter.quality = quality("doubtful")
    fit.track.value = True
    app.player.seek(3)
    assert wait_until(lambda: "fit of frame 3" in fit.verdict.content)
    assert 'data-verdict="doubtful"' in fit.verdict.content
    assert REASONS["doubtful"] in fit.verdict.content
    fit.track.value = False
    assert fit.worker.idle(10)
