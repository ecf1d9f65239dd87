"""Tracker(initial_theta=...): tracking on from a given pose instead of a global search."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.fitting import Tracker
from handviz.fitting import tracker as tracker_module
from handviz.model.parameters import PARAMETER_NAMES, ParameterError
from tests.fitting.synthetic import frame

POSE = np.zeros(21)
POSE[:3] = [20.0, -70.0, -620.0]
POSE[3:6] = [15.0, 25.0, 20.0]
POSE[[6, 8, 9, 11, 12, 14, 15, 17, 18, 19, 20]] = [20, 30, 20, 35, 15, 30, 25, 40, 30, 10, 45]


def joint_error(model, theta_fit: np.ndarray, theta: np.ndarray) -> np.ndarray:
    joints = model.forward_batch(np.stack([theta_fit, theta]))
    return np.linalg.norm(joints[0] - joints[1], axis=1)


@pytest.fixture
def searches(monkeypatch) -> list[int]:
    """Counts the tracker's global searches (and still runs them)."""
    calls: list[int] = []
    real = tracker_module.global_search

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(tracker_module, "global_search", counting)
    return calls


def test_the_first_frame_tracks_on_from_the_initial_pose(model, searches):
    moved = POSE.copy()
    moved[[0, 9, 12]] += [4.0, 6.0, 6.0]  # the hand moved a little since the given pose
    pts, _, _ = frame(model, moved, noise_mm=1.0)
    tracker = Tracker(model, initial_theta=POSE)
    np.testing.assert_array_equal(tracker.previous, POSE)
    result = tracker.update(pts[::6])
    assert searches == []  # tracked, not searched
    assert not result.recovered
    assert joint_error(model, result.theta, moved).mean() < 4.0
    # without an initial pose the first frame is searched globally
    Tracker(model).update(pts[::6])
    assert searches == [1]


def test_the_initial_pose_may_be_a_mapping_and_is_copied(model):
    given = POSE.copy()
    tracker = Tracker(model, initial_theta=dict(zip(PARAMETER_NAMES, given, strict=True)))
    np.testing.assert_array_equal(tracker.previous, POSE)
    tracker = Tracker(model, initial_theta=given)
    given[0] = 99.0  # the caller's array changes afterwards: the tracker's pose does not
    assert tracker.previous[0] == POSE[0]


def test_a_bad_initial_pose_names_the_parameter(model):
    bad = POSE.copy()
    bad[9] = 500.0  # a finger angle far out of its range
    with pytest.raises(ParameterError) as info:
        Tracker(model, initial_theta=bad)
    assert info.value.parameter == PARAMETER_NAMES[9] and PARAMETER_NAMES[9] in str(info.value)
    with pytest.raises(ParameterError, match="21 values"):
        Tracker(model, initial_theta=POSE[:20])


def test_the_jump_test_compares_like_with_like(model):
    # the running mean follows the reported means (the hand's points, the forearm's left out),
    # as does the frame's mean it is compared with
    from handviz.depth.frames import DepthFrame
    from handviz.depth.segmentation import segment_hand
    from handviz.depth.synthetic import synthesize
    from handviz.fitting import FitSettings, SegmentedDepth

    rec = synthesize("pointing", n_frames=4, seed=1, noise=True, model=model)
    tracker = Tracker(model, initial_theta=rec["theta"][0])
    weight = FitSettings().tracking.recent_weight
    expected, forearm = None, 0
    for k in range(4):
        frame = DepthFrame(rec["depth"][k], rec["intrinsics"], index=k)
        seg = segment_hand(frame)
        result = tracker.update(seg.points, SegmentedDepth(seg.depth, seg.mask, frame.intrinsics))
        mean = result.residual_mean_mm
        expected = mean if expected is None else (1 - weight) * expected + weight * mean
        assert tracker.recent_residual_mm == pytest.approx(expected, rel=1e-12)
        forearm += result.extra["forearm_points"]
    assert forearm > 0  # the forearm was in view: counting it would change the mean
    tracker.reset()
    assert tracker.recent_residual_mm is None
