"""Propagation from annotated frames (stops at the next annotation and at a doubtful frame, fits
a stretch from both ends and keeps the more trusted fit, can be stopped from another thread),
and the export of a recording with its annotations as theta."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from handviz.depth.recordings import open_recording, save_recording
from handviz.fitting.results import trust
from handviz.pipeline.annotations import AnnotationError, Annotations, FittedPose
from handviz.pipeline.export import export_annotated
from handviz.pipeline.propagation import propagate, propagate_all
from handviz.pipeline.truth import recording_side
from tests.pipeline.conftest import DAMAGED, N_FRAMES


def opened(path):
    rec = open_recording(path)
    return rec, Annotations.beside(path, len(rec))


def test_propagation_stops_at_the_next_annotated_frame_and_fits_from_both_ends(fist_npz):
    rec, store = opened(fist_npz)
    store.set(0, rec.theta[0])
    store.set(5, rec.theta[5])
    calls, made = [], []
    result = propagate(
        store, rec, 0, progress=lambda done, total: calls.append((done, total)), on_fit=made.append
    )
    assert result.stretch == range(1, 5) and result.other_end == 5
    forwards, backwards = result.passes
    assert (forwards.seed, forwards.direction, forwards.end) == (0, "forwards", "annotation")
    assert (backwards.seed, backwards.direction, backwards.end) == (5, "backwards", "annotation")
    assert [f.index for f in forwards.frames] == [1, 2, 3, 4]
    assert [f.index for f in backwards.frames] == [4, 3, 2, 1]
    assert calls == [(k, 8) for k in range(1, 9)]
    assert made == [*forwards.frames, *backwards.frames]  # each fit as it was made
    # each frame keeps the more trusted of its two fits, and that one is in the file
    fitted = store.fitted()
    for i in range(1, 5):
        a, b = (next(f for f in p.frames if f.index == i) for p in result.passes)
        best = a if trust(a.fit) <= trust(b.fit) else b
        assert result.kept[i] is best
        assert np.array_equal(fitted[i].theta, best.fit.theta)
        assert fitted[i].seed == (0 if best is a else 5)
        assert result.kept[i].truth == "recording" and result.kept[i].joint_error_mm.mean() < 10
    assert store.states() == ["annotated"] + ["fitted"] * 4 + ["annotated"] + ["empty"] * 2
    assert store.annotations().keys() == {0, 5}  # fits are never annotations
    # from the last annotation on: one pass, to the recording's end
    tail = propagate(store, rec, 5)
    assert [p.direction for p in tail.passes] == ["forwards"] and tail.passes[0].end == "end"
    assert sorted(tail.kept) == [6, 7] and store.states()[6:] == ["fitted", "fitted"]
    # backwards from 0 there is nothing to fit
    assert propagate(store, rec, 0, backwards=True).passes == ()


def test_propagation_stops_at_a_doubtful_frame_and_the_other_end_takes_over(damaged_npz):
    rec, store = opened(damaged_npz)
    store.set(0, rec.theta[0])
    store.set(7, rec.theta[7])
    result = propagate(store, rec, 0)
    forwards, backwards = result.passes
    assert [f.index for f in forwards.frames] == [1, 2, DAMAGED]
    assert [f.index for f in backwards.frames] == [6, 5, 4, DAMAGED]
    for p in result.passes:  # each stopped there and said so
        assert p.end == "doubtful" and f"frame {DAMAGED} is doubtful" in p.message
        assert p.frames[-1].fit.verdict == "doubtful"
    assert all(f.fit.verdict == "ok" for p in result.passes for f in p.frames[:-1])
    fitted = store.fitted()
    assert [fitted[i].seed for i in (1, 2, 4, 5, 6)] == [0, 0, 7, 7, 7]
    kept = result.kept[DAMAGED]
    other = forwards.frames[-1] if kept is backwards.frames[-1] else backwards.frames[-1]
    assert trust(kept.fit) <= trust(other.fit)  # the better of its two doubtful fits
    assert store.states()[DAMAGED] == "doubtful"
    assert fitted[DAMAGED].verdict == "doubtful" and fitted[DAMAGED].reason
    assert "doubtful" in result.message()
    # one-ended, from the frame before the damaged one: it stops there too
    store.remove(7)
    alone = propagate(store, rec, 0)
    assert len(alone.passes) == 1 and alone.passes[0].end == "doubtful"
    assert alone.unfitted == [4, 5, 6, 7]


def test_a_frame_without_a_hand_ends_the_pass(fist_npz, tmp_path):
    rec = open_recording(fist_npz)
    depth = rec.depth_array()
    depth[2] = 0  # nothing seen
    path = save_recording(tmp_path / "gap.npz", depth, rec.intrinsics, rec.timestamps, rec.theta)
    rec, store = opened(path)
    store.set(0, rec.theta[0])
    result = propagate(store, rec, 0)
    assert result.passes[0].end == "no hand" and "frame 2: no hand" in result.passes[0].message
    assert store.states()[:4] == ["annotated", "fitted", "failed", "empty"]
    assert store.fitted()[2].theta is None and store.fitted()[2].error


def test_propagation_can_be_stopped_from_another_thread(fist_npz):
    rec, store = opened(fist_npz)
    store.set(0, rec.theta[0])
    old = FittedPose(6, rec.theta[6], "right", "ok", "from before", 0, "forwards")
    store.set_fitted([old])
    stop, reached, stopped = threading.Event(), threading.Event(), threading.Event()

    def progress(done: int, total: int) -> None:
        if done == 2:  # let the other thread stop it here
            reached.set()
            assert stopped.wait(30)

    out = {}
    worker = threading.Thread(
        target=lambda: out.setdefault("r", propagate(store, rec, 0, progress=progress, stop=stop))
    )
    worker.start()
    assert reached.wait(120)
    stop.set()
    stopped.set()
    worker.join(120)
    result = out["r"]
    assert result.stopped and result.passes[0].end == "stopped"
    assert sorted(result.kept) == [1, 2] and result.fits == 2
    # what it fitted is kept, and so is the fit from before in the part it did not reach
    assert store.states() == ["annotated", "fitted", "fitted"] + ["empty"] * 3 + ["fitted", "empty"]
    assert store.fitted()[6].reason == "from before"
    # run to the end, the stretch's old fits give way to the new
    done = propagate(store, rec, 0)
    assert not done.stopped and store.fitted()[6].reason != "from before"


def test_propagate_all_fills_every_stretch(fist_npz):
    rec, store = opened(fist_npz)
    store.set(3, rec.theta[3])
    store.set(4, rec.theta[4])
    calls = []
    results = propagate_all(store, rec, progress=lambda d, t: calls.append((d, t)))
    assert [(r.start, r.direction) for r in results] == [
        (3, "backwards"), (3, "forwards"), (4, "forwards"),
    ]  # fmt: skip
    assert results[1].passes == ()  # 3 and 4 are neighbours
    assert store.states() == ["fitted"] * 3 + ["annotated"] * 2 + ["fitted"] * 3
    assert calls[-1][0] == calls[-1][1] == 3 + 3


def test_propagation_errors_name_the_problem(fist_npz):
    rec, store = opened(fist_npz)
    with pytest.raises(AnnotationError, match="no annotated frames to propagate from"):
        propagate_all(store, rec)
    store.set(1, rec.theta[1])
    with pytest.raises(AnnotationError, match=r"frame 2 has no annotation .*annotated frames: 1"):
        propagate(store, rec, 2)
    with pytest.raises(AnnotationError, match=f"frame 9 is out of range: fist.npz has {N_FRAMES}"):
        propagate(store, rec, 9)
    other = Annotations(store.path.with_name("other.poses.json"), 3)
    with pytest.raises(AnnotationError, match="annotations of 3 frames; the recording has 8"):
        propagate(other, rec, 0)


def test_export_writes_the_annotations_as_theta(fist_npz, tmp_path):
    rec, store = opened(fist_npz)
    poses = rec.theta + 1.5  # not the recording's own
    store.set_many({i: poses[i] for i in range(N_FRAMES)}, side={3: "left"})
    out = tmp_path / "out" / "annotated.npz"
    report = export_annotated(rec, store, out)
    assert report.sources["annotation"] == list(range(N_FRAMES))
    again = open_recording(out)
    assert np.array_equal(again.theta, poses)  # exactly
    assert np.array_equal(again.depth_array(), rec.depth_array())
    assert np.array_equal(again.timestamps, rec.timestamps)
    assert [recording_side(again, i) for i in range(4)] == ["right", "right", "right", "left"]
    assert again.meta["theta_source"]["annotations"] == "fist.poses.json"
    assert again.meta["frames"][0]["theta_source"] == "annotation"


def test_export_refuses_frames_without_annotation_unless_told_where_to_fill_them(
    fist_npz, tmp_path
):
    rec, store = opened(fist_npz)
    store.set_many({0: rec.theta[0], 7: rec.theta[7]})
    fake = rec.theta[2] + 2.0
    store.set_fitted(
        [
            FittedPose(1, rec.theta[1], "right", "ok", "", 0, "forwards"),
            FittedPose(2, fake, "left", "ok", "", 0, "forwards"),
            FittedPose(3, rec.theta[3], "right", "doubtful", "", 0, "forwards"),
        ]
    )
    out = tmp_path / "x.npz"
    with pytest.raises(AnnotationError) as refused:
        export_annotated(rec, store, out)
    message = str(refused.value)
    assert "6 of 8 frames have no annotation" in message
    assert "1-2 (fitted)" in message and "3 (doubtful)" in message and "4-6 (empty)" in message
    assert "--fill fitted" in message and not out.exists()
    with pytest.raises(AnnotationError, match=r"nor a pose to fill in: 3 \(doubtful\); 4-6"):
        export_annotated(rec, store, out, fill=["fitted"])
    assert not out.exists()
    report = export_annotated(rec, store, out, fill=["fitted", "recording"])
    assert report.sources == {"annotation": [0, 7], "fitted": [1, 2], "recording": [3, 4, 5, 6]}
    again = open_recording(out)
    assert np.array_equal(again.theta[2], fake) and recording_side(again, 2) == "left"
    assert np.array_equal(again.theta[3:7], rec.theta[3:7])
    with pytest.raises(AnnotationError, match="is the recording itself"):
        export_annotated(rec, store, fist_npz, fill=["recording"])
    with pytest.raises(AnnotationError, match="fill takes fitted and recording"):
        export_annotated(rec, store, out, fill=["guess"])
