"""The annotation file: exact round trips, the last write wins, the history keeps every write,
concurrent writers (threads, processes) lose nothing, a writer killed while saving leaves a
whole file, and errors that name the problem."""

from __future__ import annotations

import json
import multiprocessing
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from handviz.model.parameters import INDEX, PARAMETER_NAMES, ParameterError
from handviz.pipeline.annotations import (
    AnnotationError,
    Annotations,
    FittedPose,
    annotations_path,
    parse_frames,
)
from tests.conftest import REPO, random_poses, wait_until


def child_env() -> dict:
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }


def test_the_file_sits_beside_the_recording(tmp_path):
    assert annotations_path(tmp_path / "fist.npz") == tmp_path / "fist.poses.json"
    assert annotations_path(tmp_path / "seq") == tmp_path / "seq.poses.json"  # a folder
    store = Annotations.beside(tmp_path / "fist.npz", 5)
    assert store.path == tmp_path / "fist.poses.json"
    assert store.states() == ["empty"] * 5
    assert list(tmp_path.iterdir()) == []  # opening writes nothing


def test_round_trip_gives_the_exact_poses_back(tmp_path):
    poses = random_poses(6, seed=4)  # full float precision, inside the ranges
    store = Annotations.beside(tmp_path / "rec.npz", 10)
    store.set_many({i: poses[i] for i in range(3)}, side="left", source="fit file", detail="f.json")
    for i in range(3, 6):
        store.set(i + 2, dict(zip(PARAMETER_NAMES, poses[i], strict=True)))  # name-keyed
    again = Annotations.beside(tmp_path / "rec.npz", 10).annotations()
    assert sorted(again) == [0, 1, 2, 5, 6, 7]
    for k, i in enumerate([0, 1, 2, 5, 6, 7]):
        assert np.array_equal(again[i].theta, poses[k])  # exact, not close
    assert [again[i].side for i in (0, 5)] == ["left", "right"]
    assert (again[1].source, again[1].detail) == ("fit file", "f.json")
    assert again[6].source == "user" and again[6].time and ":" in again[6].writer
    raw = json.loads((tmp_path / "rec.poses.json").read_text())
    assert list(raw["annotations"][0]["theta"]) == list(PARAMETER_NAMES)  # the name-keyed shape
    assert raw["recording"] == "rec.npz" and raw["frames"] == 10
    with pytest.raises(ValueError):  # the poses read are shared: nobody changes them in place
        again[0].theta[0] = 1.0


def test_the_last_write_of_a_frame_wins_and_the_history_keeps_every_write(tmp_path):
    a = Annotations.beside(tmp_path / "rec.npz", 4)
    b = Annotations.beside(tmp_path / "rec.npz", 4)  # another writer of the same file
    a.set(2, {"pip_I": 10.0})
    b.set(2, {"pip_I": 20.0}, side="left")
    a.set(2, {"pip_I": 30.0})
    b.set(1, "fist")
    for store in (a, b):  # each sees the other's writes
        assert store.annotation(2).theta[INDEX["pip_I"]] == 30.0
        assert store.annotation(2).side == "right"
        assert store.states() == ["empty", "annotated", "annotated", "empty"]
    history = a.history()
    assert [h["action"] for h in history] == ["annotate"] * 4
    assert [h["poses"][0]["theta"]["pip_I"] for h in history[:3]] == [10.0, 20.0, 30.0]
    assert history[1]["poses"][0]["side"] == "left" and a.revision == 4
    assert a.remove([2, 3]) == [2]  # frame 3 had none
    assert b.states() == ["empty", "annotated", "empty", "empty"]
    assert b.history()[-1]["action"] == "remove" and b.history()[-1]["frames"] == [2]
    assert a.remove(3) == [] and a.revision == 5  # nothing to remove: nothing written


def test_fitted_poses_are_kept_apart_and_give_the_states(tmp_path):
    store = Annotations.beside(tmp_path / "rec.npz", 6)
    store.set(0, "open hand")
    theta = np.zeros(21)
    store.set_fitted(
        [
            FittedPose(0, theta, "right", "ok", "agree", 0, "forwards"),  # annotated anyway
            FittedPose(1, theta, "right", "ok", "agree", 0, "forwards", residual_mm=1.5),
            FittedPose(2, theta, "left", "doubtful", "off the hand", 0, "forwards"),
            FittedPose(3, None, "right", "failed", "no hand", 0, "forwards", error="nothing"),
        ],
        note="test",
    )
    assert store.states() == ["annotated", "fitted", "doubtful", "failed", "empty", "empty"]
    assert store.annotations().keys() == {0}  # fitted poses are not annotations
    again = Annotations.beside(tmp_path / "rec.npz", 6).fitted()
    assert again[3].theta is None and again[3].error == "nothing"
    assert (again[2].verdict, again[2].side, again[1].residual_mm) == ("doubtful", "left", 1.5)
    entry = store.history()[-1]
    assert entry["action"] == "fitted" and entry["frames"] == [0, 1, 2, 3]
    assert entry["verdicts"] == {"ok": 2, "doubtful": 1, "failed": 1}
    store.set_fitted([FittedPose(1, theta, "right", "ok", "", 0, "forwards")], clear=range(1, 4))
    assert store.states()[1:4] == ["fitted", "empty", "empty"]
    assert store.history()[-1]["cleared"] == [2, 3]
    store.accept([1])
    assert store.annotation(1).source == "fitted"
    with pytest.raises(AnnotationError, match="frames 2-3 have no fitted pose whose verdict is ok"):
        store.accept([2, 3])


def test_two_threads_writing_at_once_lose_nothing(tmp_path):
    shared = Annotations.beside(tmp_path / "rec.npz", 40)
    writes, errors = 25, []

    def writer(k: int, store: Annotations) -> None:
        try:
            for j in range(writes):
                frame = 0 if j % 2 else 1 + k * 13 + j // 2  # frame 0 by all, in turns
                store.set(frame, {"x": float(j), "y": float(k)}, detail=f"{k}-{j}")
        except Exception as exc:  # noqa: BLE001 - reported below, not lost in the thread
            errors.append(exc)

    seen, done = [], threading.Event()

    def reader() -> None:  # reads meanwhile: whole states, never going back
        while not done.is_set():
            revision, marks = shared.revision, shared.annotations()
            seen.append(revision)
            if len(marks) > 1 + 3 * 13 or revision < max(seen):
                errors.append(AssertionError(f"read {len(marks)} poses at {revision}"))

    # one object shared by two threads, and a third thread with an object of its own
    threads = [threading.Thread(target=writer, args=(k, shared)) for k in (0, 1)]
    threads.append(threading.Thread(target=writer, args=(2, Annotations(shared.path, 40))))
    watcher = threading.Thread(target=reader)
    watcher.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    done.set()
    watcher.join()
    assert errors == []
    assert len(set(seen)) > 3 and max(seen) <= 3 * writes  # it saw the writes go by
    check_nothing_lost(Annotations(shared.path, 40), writers=3, writes=writes)


def check_nothing_lost(store: Annotations, writers: int, writes: int) -> None:
    history = store.history()
    details = sorted(h["detail"] for h in history)
    assert details == sorted(f"{k}-{j}" for k in range(writers) for j in range(writes))
    last: dict[int, str] = {}
    for h in history:
        for pose in h["poses"]:
            last[pose["index"]] = h["detail"]
    marks = store.annotations()
    assert marks.keys() == last.keys()
    for index, detail in last.items():  # the last write of each frame is its annotation
        assert marks[index].detail == detail
        k, j = map(int, detail.split("-"))
        assert (marks[index].theta[0], marks[index].theta[1]) == (j, k)


TWO_WRITERS = """
import sys, time
from pathlib import Path
from handviz.pipeline.annotations import Annotations
path, k, go = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3])
store = Annotations(path, 40)
Path(f"{go}.{k}").touch()
while not go.exists():
    time.sleep(0.001)
for j in range(20):
    frame = 0 if j % 2 else 1 + k * 20 + j // 2
    store.set(frame, {"x": float(j), "y": float(k)}, detail=f"{k}-{j}")
"""


def test_two_processes_writing_at_once_lose_nothing(tmp_path):
    path, go = tmp_path / "rec.poses.json", tmp_path / "go"
    procs = [
        subprocess.Popen([sys.executable, "-c", TWO_WRITERS, str(path), str(k), str(go)],
                         env=child_env())
        for k in (0, 1)
    ]  # fmt: skip
    try:
        assert wait_until(lambda: all(Path(f"{go}.{k}").exists() for k in (0, 1)), 60)
        go.touch()  # both start writing at once
        assert [p.wait(60) for p in procs] == [0, 0]
    finally:
        for p in procs:
            p.kill()
    check_nothing_lost(Annotations(path, 40), writers=2, writes=20)


def write_forever(path: Path) -> None:
    """Write 300 annotations a write, each write's poses made from the revision before it."""
    store = Annotations(path, 300)
    while True:
        r = store.revision
        poses = {i: dict.fromkeys(PARAMETER_NAMES, 0.0) | {"x": float(r), "y": float(i)}
                 for i in range(300)}  # fmt: skip
        store.set_many(poses, detail=str(r))


def test_a_writer_killed_while_saving_leaves_the_old_or_the_new_file(tmp_path):
    """A child process writes a large annotation set in a loop and is killed (SIGKILL) at
    random moments, 20 times. The file is whole every time: all the annotations of the write
    the history ends with."""
    path = tmp_path / "rec.poses.json"
    rng = random.Random(7)
    fork = multiprocessing.get_context("fork")  # no imports to wait for: many kills
    seen, stale, kills = 0, 0, 20

    def stamp() -> int | None:
        return path.stat().st_mtime_ns if path.exists() else None

    for _ in range(kills):
        child = fork.Process(target=write_forever, args=(path,), daemon=True)
        before = stamp()
        child.start()
        try:
            assert wait_until(lambda: stamp() != before, 60)  # noqa: B023 - it has written
            time.sleep(rng.uniform(0.0, 0.2))
        finally:
            child.kill()
            child.join()
        stale += any(p.suffix == ".tmp" for p in tmp_path.iterdir())  # killed while writing
        store = Annotations(path, 300)  # parses: not half a file
        assert store.revision > seen
        seen = store.revision
        last = int(store.history()[-1]["detail"])
        assert last == seen - 1  # the last write is the one whose poses are there
        marks = store.annotations()
        assert sorted(marks) == list(range(300))
        assert {float(a.theta[0]) for a in marks.values()} == {float(last)}
        assert all(a.theta[1] == a.index for a in marks.values())
    print(f"{seen} writes, {stale} of {kills} kills while a write was under way")
    # temporary files of killed writers are cleared by the next write (under the lock)
    Annotations(path, 300).set(0, "fist")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".rec.poses.json.lock", "rec.poses.json"]


def test_errors_name_the_problem(tmp_path):
    store = Annotations.beside(tmp_path / "fist.npz", 5)
    with pytest.raises(AnnotationError, match=r"frame 7 is out of range: fist.npz has 5 frames"):
        store.set(7, "fist")
    with pytest.raises(ParameterError, match=r"frame 2: parameter 'pip_I' = 500 deg is out of"):
        store.set(2, {"pip_I": 500})
    with pytest.raises(ParameterError, match="unknown parameter name.*'pipI'"):
        store.set_many({1: "fist", 2: {"pipI": 5}})
    with pytest.raises(ParameterError, match="unknown preset 'fits'"):
        store.set(1, "fits")
    with pytest.raises(AnnotationError, match="side must be 'right' or 'left'"):
        store.set(1, "fist", side="both")
    assert not store.path.exists()  # nothing was written by any of them (not even frame 1)
    store.set(1, "fist")
    with pytest.raises(AnnotationError, match="of a recording of 5 frames; this recording has 6"):
        Annotations.beside(tmp_path / "fist.npz", 6)
    store.path.write_text("{not json")
    with pytest.raises(AnnotationError, match=r"fist.poses.json: not valid JSON"):
        store.annotations()
    text = json.dumps(
        {"version": 1, "frames": 5, "annotations": [{"index": 1, "theta": {"x": "a"}}]}
    )
    store.path.write_text(text)
    with pytest.raises(ParameterError, match="frame 1: parameter 'x' must be a number"):
        Annotations(store.path, 5)
    store.lock_path.unlink()
    store.lock_path.mkdir()  # the lock cannot be opened: the folder's fault, said as such
    with pytest.raises(AnnotationError, match=r"fist.poses.json: cannot write the annotations"):
        store.set(1, "fist")
    with pytest.raises(AnnotationError, match="frame 9 is out of range"):
        parse_frames("2-9", 5)
    assert parse_frames("0, 2-3", 5) == [0, 2, 3]
