"""What keeps the engines' workers fitting at full speed: malloc, profiler, progress, planning."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from handviz.cluster import engines
from handviz.cluster.engines import DaskEngine, _Throttled
from handviz.cluster.task import count_frames, fit_chunk, open_frames
from handviz.depth.recordings import RecordingError
from tests.cluster.conftest import FRAMES, LIGHT

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc")


def numpy_temporary_faults() -> int:
    """Minor page faults of 50 short-lived 1.6 MB numpy arrays (a fitting frame's temporaries)."""
    import resource

    import numpy as np

    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(50):
        a = np.ones(200_000)
        a.sum()
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


REPO = Path(__file__).resolve().parents[2]
#: many, where every array is a fresh mmap (~390 faults each); a few hundred where heap is reused
MANY_FAULTS = 5_000
PROBE = """
from handviz.cluster.engines import undo_malloc_trim
from tests.cluster.test_overheads import numpy_temporary_faults
print(numpy_temporary_faults(), undo_malloc_trim(), numpy_temporary_faults())
"""


@linux_only
def test_undoing_the_malloc_trim_setting_stops_the_page_faults():
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}  # what Dask's nanny sets
    before, changed, after = _probe(env)
    assert changed == "True"
    assert int(before) > MANY_FAULTS
    assert int(after) < int(before) / 10
    # without the setting there is nothing to undo, and few faults anyway
    env.pop("MALLOC_TRIM_THRESHOLD_")
    before, changed, after = _probe(env)
    assert changed == "False" and int(before) < MANY_FAULTS


def _probe(env: dict) -> list[str]:
    run = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, cwd=REPO, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    return run.stdout.split()


def test_progress_reports_the_first_frame_then_at_most_every_interval(monkeypatch):
    sent: list[tuple[str, int]] = []
    report = _Throttled("0-1", sent.append)
    for done in range(1, 101):
        report(done)
    assert sent == [("0-1", 1)]  # 100 frames in far less than PROGRESS_INTERVAL_S
    monkeypatch.setattr(engines, "PROGRESS_INTERVAL_S", 0.0)
    report(101)
    assert sent[-1] == ("0-1", 101)


def test_frames_are_counted_without_reading_the_recording(recordings, tmp_path, monkeypatch):
    assert count_frames(recordings[0]) == len(open_frames(recordings[0])) == FRAMES
    # the depth images are not decoded: a recording whose depth is not readable still counts
    from handviz.cluster import task

    def no_open(path):
        raise AssertionError("opened")

    monkeypatch.setattr(task, "open_frames", no_open)
    assert count_frames(recordings[1]) == FRAMES
    monkeypatch.undo()
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip archive at all")
    with pytest.raises(RecordingError, match="broken.npz"):
        count_frames(bad)


def test_a_chunk_says_how_much_cpu_its_thread_and_its_process_had(recordings):
    result = fit_chunk(recordings[0], 0, 3, settings=LIGHT)
    assert 0 < result.thread_cpu_seconds <= result.cpu_seconds + 1e-3
    assert result.thread_cpu_seconds <= result.fit_seconds + 1e-2
    assert 0 < result.finished_at - result.started_at <= result.fit_seconds + 0.1
    assert result.worker.endswith(f":{os.getpid()}")


@pytest.mark.slow
@linux_only
def test_a_runs_own_cluster_has_lean_workers_and_leaves_the_environment_alone():
    pytest.importorskip("distributed")
    before = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    engine = DaskEngine(workers=1)
    try:

        def profiling() -> bool:
            import dask

            return dask.config.get("distributed.worker.profile.enabled")

        assert list(engine.client.run(profiling).values()) == [False]
        assert all(f < MANY_FAULTS for f in engine.client.run(numpy_temporary_faults).values())
    finally:
        engine.close()
    # the nanny (in this process) did not put Dask's malloc setting into our environment
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == before


@pytest.mark.slow
@linux_only
def test_joining_a_cluster_undoes_the_malloc_setting_of_its_workers(dask_cluster):
    from distributed import Client

    with Client(dask_cluster.scheduler_address) as plain:
        # the test's cluster has Dask's default nanny environment
        faults = plain.run(numpy_temporary_faults)
    assert all(f > MANY_FAULTS for f in faults.values()), faults
    engine = DaskEngine(address=dask_cluster.scheduler_address)
    try:
        after = engine.client.run(numpy_temporary_faults)
    finally:
        engine.close()
    assert all(after[w] < faults[w] / 10 for w in faults), (faults, after)
