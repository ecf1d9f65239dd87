"""The shared pose and the latest-wins runner, under concurrent use."""

import threading
import time

import numpy as np
import pytest

from handviz.model.parameters import INDEX, ParameterError
from handviz.viewer.state import LatestWorker, PoseStore


def test_store_notifies_once_per_change_with_the_new_pose():
    store = PoseStore()
    seen = []
    store.subscribe(lambda theta, source: seen.append((theta[INDEX["pip_I"]], source)))
    assert store.set_values({"pip_I": 30.0}, "slider")
    assert not store.set_values({"pip_I": 30.0}, "slider")  # no change, no notice
    assert seen == [(30.0, "slider")]
    with pytest.raises(ParameterError, match="pip_I"):
        store.set_values({"pip_I": 500.0})
    assert store.value("pip_I") == 30.0  # a bad value changes nothing


def test_concurrent_writers_leave_every_parameter_at_its_last_value():
    store = PoseStore()
    names = ["mcp_x_I", "pip_I", "mcp_x_M", "pip_M", "mcp_x_R", "pip_R", "mcp_x_L", "pip_L"]

    def writer(name):
        for v in np.linspace(0, 90, 200):
            store.set_values({name: float(v)}, "slider")

    threads = [threading.Thread(target=writer, args=(n,)) for n in names]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # writes of different parameters never undo each other
    for n in names:
        assert store.value(n) == 90.0


def test_latest_worker_skips_stale_requests_and_runs_the_newest():
    done = []
    gate = threading.Event()

    def work(arg):
        gate.wait(5)
        done.append(arg)

    runner = LatestWorker(work, "test-worker")
    runner.submit(0)
    time.sleep(0.05)  # 0 is running, held by the gate
    for i in range(1, 50):
        runner.submit(i)
    gate.set()
    assert runner.idle(5)
    runner.stop()
    assert done == [0, 49]
