"""A chunk task reads only its frames of a native recording, and the same frames."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from handviz.cluster.task import fit_chunk, open_chunk, open_frames
from handviz.depth.recordings import RecordingError
from tests.cluster.conftest import FRAMES, LIGHT


def test_a_chunk_reads_the_same_frames_as_the_whole_recording(recordings):
    whole = open_frames(recordings[0])
    chunk = open_chunk(recordings[0], 3, 7)
    assert len(chunk) == len(whole) == FRAMES
    assert chunk.intrinsics == whole.intrinsics and chunk.name == whole.name
    np.testing.assert_array_equal(chunk.timestamps, whole.timestamps)
    np.testing.assert_array_equal(chunk.theta, whole.theta)
    for i in range(3, 7):
        a, b = chunk[i], whole[i]
        assert a.index == b.index == i and a.depth.dtype == b.depth.dtype
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.theta, b.theta)
    for outside in (2, 7):
        with pytest.raises(IndexError, match=r"outside the chunk \[3, 7\)"):
            chunk[outside]


def test_frames_after_the_chunk_are_not_read(recordings, tmp_path):
    """An uncompressed recording whose last frame is damaged: the whole-file reader finds the
    bad checksum; a chunk before it never reads that far."""
    path = tmp_path / "stored.npz"
    with np.load(recordings[0]) as npz:
        np.savez(path, **{k: npz[k] for k in npz.files})  # the same arrays, stored
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("depth.npy")
    assert info.compress_type == zipfile.ZIP_STORED
    data = bytearray(path.read_bytes())
    end = info.header_offset + len(info.FileHeader()) + info.file_size
    data[end - 100 : end - 90] = bytes(10 * [0x55])  # inside the last frame's pixels
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="stored.npz"):
        open_frames(path)
    chunk = open_chunk(path, 0, 2)
    np.testing.assert_array_equal(chunk[1].depth, open_frames(recordings[0])[1].depth)


def test_a_chunk_of_a_bad_recording_names_the_file_and_the_problem(recordings, tmp_path):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip archive at all")
    with pytest.raises(RecordingError, match="broken.npz"):
        fit_chunk(bad, 0, 2, settings=LIGHT)
    with pytest.raises(ValueError, match=f"beyond its {FRAMES} frames"):
        fit_chunk(recordings[0], 0, FRAMES + 1, settings=LIGHT)


class LateReportsEngine:
    """Runs each task in this process; its progress reports arrive after the results (as Dask
    events may: they travel apart from results)."""

    name, workers, retryable = "late", 1, ()

    def __init__(self):
        self.handles: dict[int, tuple] = {}
        self.late: list[tuple[str, int]] = []

    def submit(self, key, path, start, stop, options):
        self.handles[len(self.handles)] = (key, fit_chunk(path, start, stop, **options))
        return len(self.handles) - 1

    def wait(self, handles, timeout):
        done = set(handles)
        self.late += [(self.handles[h][0], 1) for h in done]  # each chunk's first-frame report
        return done

    def result(self, handle):
        return self.handles[handle][1]

    def progress(self):
        out, self.late = self.late, []
        return out

    def cancel(self, handle):
        pass


def test_a_report_arriving_after_its_result_does_not_step_the_count_back(recordings, tmp_path):
    from handviz.cluster.driver import fit_recordings

    seen: list[int] = []
    out = tmp_path / "late.fits.json"
    report = fit_recordings(
        recordings[:1],
        [out],
        LateReportsEngine(),
        settings=LIGHT,
        on_progress=seen.append,
        chunk_frames=5,
        overlap=1,
    )
    assert report.outcomes[0].status == "fitted"
    assert seen[-1] == FRAMES and seen == sorted(seen)
    # each task's timing is kept, without its frames (they are in the file)
    # (a second chunk whose global start disagrees with the first chunk's tracking is fitted
    # again from there: one more task, frames 5 to 10)
    assert len(report.timings) == report.tasks == 2 + report.repairs
    planned = [(0, 5, []), (4, 10, [])] + [(5, 10, [])] * report.repairs
    assert [(t.start, t.stop, t.frames) for t in report.timings] == planned
    assert report.started_at <= min(t.started_at for t in report.timings)
    assert max(t.finished_at for t in report.timings) <= report.finished_at
