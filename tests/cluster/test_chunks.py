"""Planning chunks and stitching them: every frame once, the better fit where two disagree."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.cluster.chunks import needs_repair, plan_chunks, stitch
from handviz.cluster.driver import expand_recordings
from handviz.cluster.task import ChunkResult
from handviz.fitting.results import FitResult
from handviz.pipeline import FrameFit


@pytest.mark.parametrize(
    "n, size, overlap",
    [(10, 5, 2), (11, 4, 3), (7, None, 2), (7, 0, 2), (3, 10, 1), (9, 1, 4), (400, 300, 4)],
)
def test_chunks_own_every_frame_once_and_start_overlap_early(n, size, overlap):
    chunks = plan_chunks(n, size, overlap)
    owned = [i for c in chunks for i in range(c.core_start, c.stop)]
    assert owned == list(range(n))
    for c in chunks:
        assert c.start == max(0, c.core_start - overlap)
        assert c.owned <= (size or n)
    # as few chunks as the size allows, of equal length (none left short to idle a worker)
    assert len(chunks) == -(-n // (size or n))
    assert max(c.owned for c in chunks) - min(c.owned for c in chunks) <= 1


@pytest.mark.parametrize("args", [(0, 5, 1), (10, -1, 1), (10, 5, -1)])
def test_bad_chunk_plans_are_refused(args):
    with pytest.raises(ValueError):
        plan_chunks(*args)


def _fit(offset_mm: float, residual: float) -> FitResult:
    joints = np.zeros((20, 3)) + offset_mm
    return FitResult(np.zeros(21), joints, residual, residual, 1, 1.0, True)


def _result(start: int, stop: int, fits: dict[int, FrameFit]) -> ChunkResult:
    frames = [fits.get(i, FrameFit(i, _fit(0.0, 1.0))) for i in range(start, stop)]
    return ChunkResult("rec", start, stop, frames)


def test_stitch_drops_agreeing_warmup_frames_and_keeps_the_better_of_disagreeing_ones():
    chunks = plan_chunks(8, 4, 2)  # fitted [0, 4) and [2, 8); chunk 1 owns [4, 8)
    first = _result(0, 4, {2: FrameFit(2, _fit(0.0, 3.0)), 3: FrameFit(3, _fit(0.0, 3.0))})
    second = _result(
        2,
        8,
        {
            2: FrameFit(2, _fit(1.0, 1.0)),  # agrees (1.7 mm away): the owner's fit stays
            3: FrameFit(3, _fit(20.0, 1.0)),  # disagrees and explains the points better: wins
        },
    )
    frames, replaced = stitch(chunks, [first, second])
    assert [f.index for f in frames] == list(range(8))
    assert frames[2] is first.frames[2]
    assert frames[3] is second.frames[1]
    assert replaced == 1


def test_stitch_prefers_a_fit_to_a_frame_without_one():
    chunks = plan_chunks(6, 3, 1)
    first = _result(0, 3, {2: FrameFit(2, error="no hand")})
    second = _result(2, 6, {})
    frames, replaced = stitch(chunks, [first, second])
    assert frames[2].fit is not None and replaced == 1


def test_stitch_refuses_a_chunk_with_missing_frames():
    chunks = plan_chunks(6, 3, 1)
    first = _result(0, 3, {})
    second = ChunkResult("rec", 2, 6, first.frames[:1])
    with pytest.raises(ValueError, match="incomplete"):
        stitch(chunks, [first, second])


def test_a_warmup_that_ends_on_another_pose_and_no_better_fit_needs_a_repair():
    owner = FrameFit(4, _fit(0.0, 2.0))
    assert not needs_repair(owner, FrameFit(4, _fit(1.0, 2.5)))  # agrees
    assert needs_repair(owner, FrameFit(4, _fit(30.0, 2.5)))  # elsewhere, explains no better
    assert needs_repair(owner, FrameFit(4, error="no hand"))
    assert not needs_repair(owner, FrameFit(4, _fit(30.0, 1.0)))  # elsewhere and better
    assert not needs_repair(FrameFit(4, error="no hand"), FrameFit(4, _fit(0.0, 1.0)))


def test_a_folder_expands_to_its_recordings_but_a_folder_of_frames_is_one(tmp_path):
    (tmp_path / "b.npz").write_bytes(b"")
    (tmp_path / "a.npz").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("not a recording")
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "1.png").write_bytes(b"")
    (tmp_path / "empty").mkdir()
    expected = [str(tmp_path / n) for n in ("a.npz", "b.npz", "frames")]
    assert expand_recordings([str(tmp_path)]) == expected
    assert expand_recordings([str(frames), "missing.npz"]) == [str(frames), "missing.npz"]
    with pytest.raises(ValueError, match="holds no recordings"):
        expand_recordings([str(tmp_path / "empty")])
