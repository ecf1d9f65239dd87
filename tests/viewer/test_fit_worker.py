"""One fit at a time: requests while a fit runs do not pile up."""

import threading
import time

import numpy as np
import pytest
import trimesh

from handviz.viewer.fitjobs import FitJob, FitProcessLost, FitWorker, result_theta
from handviz.viewer.fitproc import ProcessFitRunner
from tests.viewer.fakes import InlineFitRunner


def _job(kind, i):
    return FitJob(kind, i, np.zeros((10, 3)), None, None)


class _Recorder:
    def __init__(self):
        self.gate = threading.Event()
        self.started = threading.Event()
        self.ran = []
        self.done = []
        self.failed = []

    def run(self, job):
        self.ran.append(job.frame_index)
        self.started.set()
        self.gate.wait(10)
        if job.frame_index < 0:
            raise RuntimeError("point cloud too small")
        return job.frame_index

    def on_done(self, job, result, ms):
        self.done.append(result)

    def on_fail(self, job, exc):
        self.failed.append(str(exc))


def test_fit_request_while_running_is_refused():
    r = _Recorder()
    worker = FitWorker(r.run, r.on_done, r.on_fail)
    assert worker.submit(_job("fit", 1)) == "started"
    assert r.started.wait(5)
    for i in range(2, 12):
        assert worker.submit(_job("fit", i)) == "busy"
    r.gate.set()
    assert worker.idle(5)
    worker.stop()
    assert r.ran == [1] and r.done == [1]


def test_tracking_keeps_only_the_newest_waiting_frame():
    r = _Recorder()
    worker = FitWorker(r.run, r.on_done, r.on_fail)
    assert worker.submit(_job("track", 0)) == "started"
    assert r.started.wait(5)
    assert worker.submit(_job("track", 1)) == "waiting"
    outcomes = [worker.submit(_job("track", i)) for i in range(2, 30)]
    assert set(outcomes) == {"replaced"}
    # a manual fit is refused while tracking work is queued
    assert worker.submit(_job("fit", 99)) == "busy"
    r.gate.set()
    assert worker.idle(5)
    worker.stop()
    assert r.ran == [0, 29]  # frames 1..28 were dropped, not queued
    assert worker.dropped == 28


def test_a_failing_fit_is_reported_and_the_worker_carries_on():
    r = _Recorder()
    r.gate.set()
    worker = FitWorker(r.run, r.on_done, r.on_fail)
    worker.submit(_job("fit", -1))
    assert worker.idle(5)
    assert worker.submit(_job("fit", 5)) == "started"
    assert worker.idle(5)
    worker.stop()
    assert r.failed == ["point cloud too small"] and r.done == [5]


def test_submitting_does_not_wait_for_the_running_fit():
    r = _Recorder()
    worker = FitWorker(r.run, r.on_done, r.on_fail)
    worker.submit(_job("fit", 1))
    assert r.started.wait(5)
    t0 = time.perf_counter()
    worker.submit(_job("fit", 2))
    worker.submit(_job("track", 3))
    assert time.perf_counter() - t0 < 0.5  # the GUI thread is never held by a fit
    r.gate.set()
    worker.stop()


def test_result_theta_clamps_solver_overshoot_and_reads_mappings():
    class R:
        theta = np.zeros(21)

    R.theta[11] = 120.0 + 1e-12
    assert result_theta(R)[11] == 120.0

    class M:
        theta = {"pip_I": 45.0}

    assert result_theta(M)[11] == 45.0


def test_a_track_goes_on_until_tracking_restarts(model):
    made = []

    class CountingTracker:
        def __init__(self, m):
            made.append(self)

        def update(self, points, depth):
            return len(made)

    runner = InlineFitRunner(lambda *a, **k: None, CountingTracker, model)

    def track(i, track_id=1):
        return runner(FitJob("track", i, np.zeros((5, 3)), None, None, track_id))

    # frames skipped while a fit ran, a seek back, a loop: the track goes on (the tracker
    # itself recovers a lost hand)
    assert [track(i) for i in (0, 1, 2, 5, 90, 3, 0)] == [1] * 7
    assert track(42, track_id=2) == 2  # tracking switched off and on, or a new source
    assert track(43, track_id=2) == 2


def test_the_fitting_process_fits_and_reports_bad_input(model):
    runner = ProcessFitRunner(model)
    try:
        theta = np.zeros(21)
        theta[:3] = (0.0, -50.0, -450.0)
        theta[11] = 30.0
        # points on the posed model's surface, fitted from a nearby start
        pts, _ = trimesh.sample.sample_surface(model.mesh(theta), 1500, seed=3)
        init = theta.copy()
        init[11] = 20.0
        result = runner(FitJob("fit", 0, np.asarray(pts), None, init))
        assert result.residual_median_mm < 2.0
        assert abs(result.theta[11] - 30.0) < 5.0
        with pytest.raises(RuntimeError, match="point"):
            runner(FitJob("fit", 1, np.zeros((3, 3)), None, None))  # too few points: said why
        # and the process still answers
        assert runner(FitJob("fit", 2, np.asarray(pts), None, init)).residual_median_mm < 2.0
    finally:
        runner.close()


def test_a_fitting_process_that_dies_is_reported_and_started_again(model):
    import os
    import signal
    import threading

    theta = np.zeros(21)
    theta[:3] = (0.0, -50.0, -450.0)
    pts, _ = trimesh.sample.sample_surface(model.mesh(theta), 1500, seed=3)
    events = []
    runner = ProcessFitRunner(model, events.append)
    try:
        assert runner.wait_ready()
        pid = runner.pid
        # dies in the middle of a global search
        killer = threading.Timer(0.3, os.kill, (pid, signal.SIGKILL))
        killer.start()
        job = FitJob("fit", 0, np.asarray(pts), None, None)
        with pytest.raises(RuntimeError, match="fitting process stopped") as lost:
            runner(job)
        killer.join()
        assert isinstance(lost.value, FitProcessLost) and lost.value.reported
        # the viewer heard which fit was lost, and a new process was started at once
        stopped = [e for e in events if e.kind == "stopped"]
        assert len(stopped) == 1 and stopped[0].lost is job and "SIGKILL" in stopped[0].detail
        assert runner.pid != pid and runner.wait_ready(60)
        assert [e.kind for e in events] == ["ready", "stopped", "ready"]
        # the next fit goes to the new process, which answers
        assert runner(FitJob("fit", 1, np.asarray(pts), None, theta)).residual_median_mm < 2.0
    finally:
        runner.close()
    with pytest.raises(RuntimeError, match="stopping"):
        runner.start()  # closed for good


def test_the_fitting_process_gets_what_handviz_fit_gets(model):
    # the segmented depth image crosses the pipe with its arm axis and the window of the
    # whole frame's depth that the model-to-data term reads: the process fits as in-process
    import pickle
    from pathlib import Path

    from handviz.depth import open_recording, segment_hand
    from handviz.fitting import fit_frame
    from handviz.fitting.observation import image_evidence
    from handviz.pipeline import segmented_depth
    from handviz.viewer.fitproc import pack_depth, unpack_depth

    rec = open_recording(Path(__file__).parents[2] / "demo_data" / "open_to_fist.npz")
    frame = rec[20]
    seg = segment_hand(frame)
    depth = segmented_depth(seg, frame.intrinsics)
    assert depth.scene is not None and depth.arm_axis is not None
    back = unpack_depth(pickle.loads(pickle.dumps(pack_depth(depth))))
    np.testing.assert_array_equal(back.arm_axis, depth.arm_axis)
    for stride in (1, 2):
        a, b = image_evidence(depth, stride), image_evidence(back, stride)
        assert (a.u0, a.v0) == (b.u0, b.v0)
        np.testing.assert_array_equal(a.scene, b.scene)
    init = rec.theta[20] + 4.0
    here = fit_frame(seg.points, model, depth=depth, init=init)
    runner = ProcessFitRunner(model)
    try:
        there = runner(FitJob("fit", 20, seg.points, depth, init))
    finally:
        runner.close()
    np.testing.assert_allclose(there.theta, here.theta, atol=1e-9)
    # and how far to trust it crosses the pipe with it
    assert there.quality is not None and there.verdict == here.verdict
    assert there.quality.reason == here.quality.reason
    np.testing.assert_allclose(
        [there.quality.model_on_data, there.quality.explained],
        [here.quality.model_on_data, here.quality.explained],
        atol=1e-6,
    )


def test_the_fitting_process_loads_the_compiled_kernels_before_the_first_job():
    # in a fresh interpreter, as the viewer's fitting process starts: none is loaded before
    # the warm-up, every one the fits use after it
    import json
    import subprocess
    import sys

    code = (
        "from handviz import HandModel\n"
        "from handviz.fitting import fit_frame\n"
        "from handviz.fitting import kernels\n"
        "from handviz.model import sdf_kernels\n"
        "from handviz.viewer.fitproc import warm_up\n"
        "loops = [kernels.normal_loop, kernels.model_to_data_loop, sdf_kernels.nearest_loop]\n"
        "print([len(k.signatures) for k in loops])\n"
        "warm_up(HandModel(), fit_frame)\n"
        "print([len(k.signatures) for k in loops])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout.split("\n")
    assert out[0] == "[0, 0, 0]"
    assert all(n >= 1 for n in json.loads(out[1]))
