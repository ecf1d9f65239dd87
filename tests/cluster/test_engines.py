"""The engines against a real Dask LocalCluster (2 worker processes, 1 thread each)."""

from __future__ import annotations

import json
import os
import signal

import pytest

from handviz.cli import main
from handviz.cluster.driver import fit_recordings, is_complete
from handviz.cluster.engines import DaskEngine, EngineError, LocalEngine, make_engine
from tests.cluster.conftest import CHUNK, FRAMES, LIGHT, comparable, outs_for, write_recording

pytestmark = pytest.mark.slow


def test_dask_results_equal_the_local_engines(recordings, local_reference, dask_cluster, tmp_path):
    outs = outs_for(tmp_path, recordings)
    seen: list[int] = []
    engine = DaskEngine(address=dask_cluster.scheduler_address)
    try:
        report = fit_recordings(
            recordings, outs, engine, settings=LIGHT, on_progress=seen.append, **CHUNK
        )
    finally:
        engine.close()
    assert [o.status for o in report.outcomes] == ["fitted", "fitted"]
    for rec, out in zip(recordings, outs, strict=True):
        assert comparable(out) == local_reference[rec.stem]
    # the bar was fed from the workers while they fitted, up to every frame
    assert seen[-1] == 2 * FRAMES
    assert len(set(seen)) > 2  # (it may step back when a chunk is fitted again)


def test_a_killed_worker_loses_no_frame(recordings, local_reference, dask_cluster, tmp_path):
    outs = outs_for(tmp_path, recordings)
    engine = DaskEngine(address=dask_cluster.scheduler_address)
    pids = engine.client.run(os.getpid)  # worker address -> its process
    killed: list[int] = []

    def kill_a_busy_worker(done: int) -> None:
        if killed or done < 1:
            return
        busy = [addr for addr, keys in engine.client.processing().items() if keys]
        if busy:
            killed.append(pids[busy[0]])
            os.kill(pids[busy[0]], signal.SIGKILL)

    try:
        report = fit_recordings(
            recordings, outs, engine, settings=LIGHT, on_progress=kill_a_busy_worker, **CHUNK
        )
        after = set(engine.client.run(os.getpid).values())
    finally:
        engine.close()
    assert killed and killed[0] not in after  # a worker died mid-run (the nanny made a new one)
    assert [o.status for o in report.outcomes] == ["fitted", "fitted"]
    assert report.tasks == 4 + report.repairs  # the scheduler, not the driver, re-ran it
    for rec, out in zip(recordings, outs, strict=True):
        frames = comparable(out)
        assert [f["index"] for f in frames] == list(range(FRAMES))  # none lost, none twice
        assert frames == local_reference[rec.stem]


def test_the_local_engine_reruns_the_tasks_of_a_killed_process(recordings, tmp_path):
    outs = outs_for(tmp_path, recordings[:1])
    engine = LocalEngine(workers=1)
    killed: list[int] = []

    def kill_the_worker(done: int) -> None:
        if not killed and done >= 1:
            pid = next(iter(engine._pool._processes))
            killed.append(pid)
            os.kill(pid, signal.SIGKILL)

    try:
        report = fit_recordings(
            recordings[:1], outs, engine, settings=LIGHT, on_progress=kill_the_worker, **CHUNK
        )
    finally:
        engine.close()
    assert killed
    assert report.outcomes[0].status == "fitted"
    assert report.tasks > 2  # resubmitted after the pool broke
    assert is_complete(outs[0], FRAMES)


def test_a_corrupt_recording_is_reported_and_the_others_finish(
    recordings, dask_cluster, tmp_path, capsys
):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip archive at all")
    out = tmp_path / "fits"
    paths = [str(recordings[0]), str(bad), str(recordings[1])]
    address = ["--engine", "dask", "--address", dask_cluster.scheduler_address]
    code = main(["fit", *paths, "--out", str(out), "--quiet", "--chunk-frames", "0", *address])
    err = capsys.readouterr().err
    assert code == 1
    assert "broken.npz" in err and "not fitted" in err
    assert sorted(p.name for p in out.iterdir()) == ["fist.fits.json", "pinch.fits.json"]
    assert all(is_complete(out / f"{r.stem}.fits.json", FRAMES) for r in recordings)


def test_resume_does_no_work_twice(tmp_path):
    folder = tmp_path / "recs"
    folder.mkdir()
    first = write_recording(folder / "a.npz", "pinch", 2, frames=6)
    out = tmp_path / "fits"
    engine = LocalEngine(workers=2)
    try:
        done = fit_recordings([first], [out / "a.fits.json"], engine, settings=LIGHT)
        assert done.tasks == 1
        before = (out / "a.fits.json").stat().st_mtime_ns
        second = write_recording(folder / "b.npz", "pinch", 3, frames=6)
        (out / "b.fits.json").write_text('{"version": 1, "frames": [')  # a torn file: redone
        recs, outs = [first, second], [out / "a.fits.json", out / "b.fits.json"]
        again = fit_recordings(recs, outs, engine, settings=LIGHT, resume=True)
        assert [o.status for o in again.outcomes] == ["skipped", "fitted"]
        assert again.tasks == 1 and again.frames_fitted == 6
        assert (out / "a.fits.json").stat().st_mtime_ns == before
        last = fit_recordings(recs, outs, engine, settings=LIGHT, resume=True)
        assert [o.status for o in last.outcomes] == ["skipped", "skipped"]
        assert last.tasks == 0
    finally:
        engine.close()
    content = json.loads((out / "b.fits.json").read_text())
    assert [f["index"] for f in content["frames"]] == list(range(6))


def test_a_folder_expands_to_its_recordings_and_resume_skips_them(tmp_path, capsys):
    folder = tmp_path / "recs"
    folder.mkdir()
    write_recording(folder / "one.npz", "pinch", 4, frames=3)
    out = tmp_path / "fits"
    args = ["fit", str(folder), "--out", str(out), "--quiet", "--engine", "local"]
    assert main([*args, "--workers", "1"]) == 0
    assert is_complete(out / "one.fits.json", 3)
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    assert "skipped (--resume)" in capsys.readouterr().out


def test_engine_choices_say_what_to_use():
    with pytest.raises(EngineError, match="--engine dask"):
        make_engine("ray")
    with pytest.raises(EngineError, match="--address needs a cluster engine"):
        make_engine("local", address="tcp://127.0.0.1:1")
    with pytest.raises(ValueError, match="--workers must be at least 1"):
        make_engine("local", workers=0)


def test_chunked_fitting_is_about_as_accurate_as_tracking_straight_through(
    recordings, local_reference, tmp_path
):
    outs = outs_for(tmp_path, recordings)
    engine = LocalEngine(workers=2)
    try:
        fit_recordings(recordings, outs, engine, settings=LIGHT, chunk_frames=0)
    finally:
        engine.close()
    for rec, out in zip(recordings, outs, strict=True):
        straight = [f["joint_error_mm"]["mean"] for f in comparable(out)]
        chunked = [f["joint_error_mm"]["mean"] for f in local_reference[rec.stem]]
        print(
            f"{rec.stem}: chunked {sum(chunked) / FRAMES:.2f} mm, straight "
            f"{sum(straight) / FRAMES:.2f} mm mean joint error"
        )
        # a loose bound: chunks restart with a global fit, which may land a little elsewhere
        assert abs(sum(chunked) - sum(straight)) / FRAMES < 3.0


def test_a_scheduler_without_workers_is_a_clear_error(monkeypatch):
    distributed = pytest.importorskip("distributed")
    from handviz.cluster import engines

    monkeypatch.setattr(engines, "WORKER_WAIT_S", 1)
    with distributed.LocalCluster(
        n_workers=0, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as empty:
        with pytest.raises(EngineError, match="no Dask worker joined"):
            DaskEngine(address=empty.scheduler_address)


def test_a_frame_without_a_hand_is_an_error_entry_and_the_rest_is_fitted(tmp_path):
    import numpy as np

    from handviz.depth.recordings import save_recording
    from handviz.depth.synthetic import synthesize

    rec = synthesize("pinch", 6, seed=5)
    rec["depth"][3] = 0  # no valid depth: no hand
    path = save_recording(
        tmp_path / "gap.npz", rec["depth"], rec["intrinsics"], rec["timestamps"], rec["theta"]
    )
    out = tmp_path / "gap.fits.json"
    engine = LocalEngine(workers=2)
    try:
        report = fit_recordings([path], [out], engine, settings=LIGHT, chunk_frames=3, overlap=1)
    finally:
        engine.close()
    assert report.outcomes[0].status == "fitted"
    frames = json.loads(out.read_text())["frames"]
    assert [f["index"] for f in frames] == list(range(6))
    assert "error" in frames[3] and not frames[3]["converged"]
    assert all("theta" in frames[i] for i in (0, 1, 2, 4, 5))
    assert np.isfinite([frames[i]["residual_mm"]["mean"] for i in (0, 5)]).all()


def test_whole_recordings_on_an_engine_equal_fit_recording(recordings, tmp_path):
    from handviz.pipeline import fit_recording

    try:
        plain = fit_recording(recordings[0], settings=LIGHT)
    except ImportError as exc:  # main's fit_recording before the fitting branch lands
        pytest.skip(f"fit_recording does not run here: {exc}")
    out = tmp_path / "engine.fits.json"
    engine = LocalEngine(workers=1)
    try:
        fit_recordings(recordings[:1], [out], engine, settings=LIGHT, chunk_frames=0)
    finally:
        engine.close()
    untimed = ("wall_time_s", "time_ms")

    def without_times(content: dict) -> tuple[list, dict]:
        content = json.loads(json.dumps(content))  # as the file holds it
        frames = [{k: v for k, v in f.items() if k not in untimed} for f in content["frames"]]
        return frames, {k: v for k, v in content["summary"].items() if k not in untimed}

    assert without_times(json.loads(out.read_text())) == without_times(plain)
