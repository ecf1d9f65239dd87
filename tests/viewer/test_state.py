"""The shared pose and the latest-wins runner, under concurrent use."""

import threading
import time

import numpy as np
import pytest

from handviz.model.parameters import INDEX, ParameterError
from handviz.viewer.state import STREAMING, LatestWorker, PoseStore
from tests.conftest import wait_until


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


def _pose(k: float) -> np.ndarray:
    theta = np.zeros(21)
    theta[:3] = (k, -2.0 * k, -500.0 + k / 3.0)  # thirds: no value that rounds to itself
    theta[INDEX["pip_I"]] = (k * 7.3) % 120.0
    return theta


def test_every_change_is_a_step_and_undo_gives_back_the_exact_values():
    store = PoseStore()
    poses = [_pose(k + 0.1) for k in range(250)]
    for theta in poses:
        assert store.set(theta, "test")
    assert store.history.undo_steps == 250
    assert not store.set(poses[-1], "test")  # no change, no step
    assert store.history.undo_steps == 250
    for theta in reversed(poses[:-1]):  # 249 steps back, each exactly the pose before
        assert store.undo()
        np.testing.assert_array_equal(store.theta, theta)
    assert store.undo()
    np.testing.assert_array_equal(store.theta, np.zeros(21))
    assert not store.undo()  # nothing left
    for theta in poses[:3]:
        assert store.redo()
        np.testing.assert_array_equal(store.theta, theta)
    store.set_values({"pip_M": 12.0}, "slider")  # a new step forgets what could be redone
    assert not store.redo() and store.history.redo_steps == 0


def test_a_gesture_is_one_step_and_playing_is_none():
    store = PoseStore()
    heard = []
    store.subscribe(lambda theta, source: heard.append(source))
    store.set_values({"pip_I": 10.0}, "slider")
    before = store.theta
    for v in (20.0, 30.0, 40.0):  # one drag of a slider: three messages
        store.set_values({"pip_I": v}, "slider", gesture=("slider", "pip_I", 1))
    assert store.history.undo_steps == 2
    for v in (50.0, 60.0):  # playing an animation: not a step
        store.set_values({"pip_I": v}, "player", step=False)
    assert store.history.undo_steps == 2
    # the same key again, after another change: a new step
    store.set_values({"pip_M": 5.0}, "slider")
    store.set_values({"pip_I": 70.0}, "slider", gesture=("slider", "pip_I", 1))
    assert store.history.undo_steps == 4
    store.undo()
    store.undo()
    assert store.undo()  # the whole drag at once: back before its first message
    np.testing.assert_array_equal(store.theta, before)
    assert store.redo()  # redo comes back to where undo left: after the drag and the play ...
    assert store.value("pip_I") == 60.0
    assert store.redo() and store.redo()  # ... then the slider and the last drag
    assert store.value("pip_I") == 70.0 and store.value("pip_M") == 5.0
    assert heard.count("undo") == 3 and heard.count("redo") == 3


def test_undo_after_a_change_that_was_not_a_step_goes_back_past_it():
    store = PoseStore()
    store.set_values({"pip_I": 10.0}, "slider")
    store.set_values({"pip_I": 90.0}, "player", step=False)
    assert store.undo()
    assert store.value("pip_I") == 0.0
    assert store.redo()
    assert store.value("pip_I") == 90.0  # where undo left


def test_the_side_is_a_step_and_its_listeners_hear_first():
    store = PoseStore()
    heard = []
    store.on_side(lambda side: heard.append(("side", side)))
    store.subscribe(lambda theta, source: heard.append((source, store.side)))
    store.set_values({"pip_I": 30.0}, "slider")
    assert store.set_side("left") and store.side == "left"
    assert not store.set_side("left")
    assert heard == [("slider", "right"), ("side", "left"), ("side", "left")]
    heard.clear()
    assert store.undo()
    assert store.side == "right" and store.value("pip_I") == 30.0
    assert heard == [("side", "right"), ("undo", "right")]
    with pytest.raises(ValueError, match="'middle'"):
        store.set_side("middle")


def test_a_throttled_listener_hears_a_streaming_pose_seldom_but_always_its_last():
    store = PoseStore()
    every, slow = [], []
    store.subscribe(lambda theta, source: every.append(theta[INDEX["pip_I"]]))
    store.subscribe(
        lambda theta, source: slow.append((theta[INDEX["pip_I"]], source)), streaming_every_s=0.2
    )
    for k in range(1, 11):  # an animation playing: ten frames in well under 0.2 s
        store.set_values({"pip_I": float(k)}, STREAMING, step=False)
    assert every == [float(k) for k in range(1, 11)]  # the hand: every frame
    assert slow == [(1.0, STREAMING)]  # the panel: the first at once, the rest skipped ...
    assert wait_until(lambda: len(slow) == 2, timeout=5.0)
    assert slow[1] == (10.0, STREAMING)  # ... and then the latest pose, once
    time.sleep(0.3)
    assert len(slow) == 2
    # any other change is heard at once, however soon
    store.set_values({"pip_I": 20.0}, "slider")
    store.set_values({"pip_I": 21.0}, "slider")
    assert slow[2:] == [(20.0, "slider"), (21.0, "slider")]


def test_a_throttled_listeners_catching_up_ends_when_the_stream_does(monkeypatch):
    from handviz.viewer import state

    monkeypatch.setattr(state._Throttled, "IDLE_S", 0.2)
    store = PoseStore()
    slow = []
    store.subscribe(lambda theta, source: slow.append(theta[INDEX["pip_I"]]), 0.5)
    throttled = store._listeners[-1]
    for burst in range(2):  # a stream, a pause longer than IDLE_S, a stream again
        for k in range(1, 6):
            store.set_values({"pip_I": float(10 * burst + k)}, STREAMING, step=False)
        thread = throttled._thread  # started by the first change skipped
        assert thread is not None and thread.is_alive()
        assert wait_until(lambda burst=burst: slow[-1] == 10 * burst + 5, timeout=5.0)
        assert wait_until(lambda: throttled._thread is None, timeout=5.0)
        thread.join(timeout=5.0)
        assert not thread.is_alive()  # no thread left behind by an idle viewer
        time.sleep(0.5)  # the next stream's first change is heard at once
    # each stream's first change at once and its last one in the end (a slow machine may tell
    # some between too)
    assert slow[0] == 1.0 and 5.0 in slow and 11.0 in slow and slow[-1] == 15.0
    assert slow == sorted(slow)
