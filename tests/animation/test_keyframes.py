"""Keyframes and the poses between them: inside the ranges, through the keys, the palm the
short way round, the cubic without overshoot."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.animation import Animation, AnimationError
from handviz.model.orientation import palm_angles_batch, palm_rotation
from handviz.model.parameters import FINGER_ANGLES, INDEX, LOWER, ORIENTATION, POSITION, UPPER
from tests.conftest import random_poses

CUBIC = np.r_[np.arange(21)[POSITION], np.arange(21)[FINGER_ANGLES]]


def random_animation(seed: int, keys: int) -> Animation:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.1, 1.0, keys))
    order = rng.permutation(keys)  # given in any order: the animation sorts them
    return Animation(times[order], random_poses(keys, seed)[order], fps=24)


def test_keys_are_sorted_and_read_only():
    anim = Animation([1.0, 0.0, 0.5], ["fist", "open hand", {"pip_I": 30}])
    assert anim.times.tolist() == [0.0, 0.5, 1.0]
    assert anim.thetas[1, INDEX["pip_I"]] == 30 and anim.thetas[2, INDEX["pip_I"]] == 110
    assert anim.duration == 1.0 and len(anim) == 3
    with pytest.raises(ValueError):
        anim.thetas[0, 0] = 5.0


def test_random_animations_sampled_densely_stay_inside_every_range():
    for seed in range(6):
        anim = random_animation(seed, 5)
        times = np.linspace(-0.5, anim.duration + 0.5, 400)
        poses = anim.sample(times)
        assert poses.shape == (400, 21)
        assert np.all(poses >= LOWER) and np.all(poses <= UPPER)
        # the palm: where the slerped orientation is reachable the sampled angles give it
        # exactly, elsewhere the reachable orientation nearest to it
        slerped = anim._slerp(np.clip(times, anim.times[0], anim.times[-1]))
        gaps = palm_angles_batch(slerped)[1]
        got = np.degrees((palm_rotation(*poses[:, ORIENTATION].T).inv() * slerped).magnitude())
        np.testing.assert_allclose(got, gaps, atol=1e-6)


def test_sampling_at_the_key_times_gives_the_keys_exactly():
    anim = random_animation(7, 6)
    # a key at yaw 90 (two sets of angles give its rotation) and keys at the bounds
    edge = np.where(np.arange(21) % 2 == 0, np.where(np.isfinite(LOWER), LOWER, -50.0), 0.0)
    edge[INDEX["yaw"]] = 90.0
    anim = anim.with_key(anim.duration + 1.0, edge).with_key(
        0.0, np.where(np.isfinite(UPPER), UPPER, 40.0)
    )
    np.testing.assert_array_equal(anim.sample(anim.times), anim.thetas)
    np.testing.assert_array_equal(anim.sample(anim.times[3]), anim.thetas[3])


def test_before_the_first_key_and_after_the_last_the_end_keys_hold():
    anim = Animation([0.5, 2.0], ["fist", {"x": 30, "pitch": 40}])
    np.testing.assert_array_equal(anim.sample([0.0, 0.2, 0.5]), np.repeat(anim.thetas[:1], 3, 0))
    np.testing.assert_array_equal(anim.sample([2.0, 3.0, 99.0]), np.repeat(anim.thetas[1:], 3, 0))
    one = Animation([0.0], ["pinch"])
    np.testing.assert_array_equal(one.sample([-1.0, 0.0, 5.0]), np.repeat(one.thetas, 3, 0))
    assert one.frame_times().tolist() == [0.0]


def test_sampling_is_vectorised_over_any_shape_of_times():
    anim = random_animation(3, 3)
    grid = np.linspace(0, anim.duration, 12).reshape(3, 4)
    poses = anim.sample(grid)
    assert poses.shape == (3, 4, 21)
    for i in range(3):
        for j in range(4):
            np.testing.assert_allclose(poses[i, j], anim.sample(grid[i, j]), atol=1e-12)


def test_the_palm_turns_the_short_way_between_near_negative_quaternions():
    a, b = palm_rotation(85.0, 175.0, 0.0), palm_rotation(85.0, 0.0, 175.0)
    assert a.as_quat() @ b.as_quat() < -0.99  # near-negatives: 14 degrees apart, not 346
    total = np.degrees((a.inv() * b).magnitude())
    anim = Animation([0.0, 1.0], [{"yaw": 85, "pitch": 175}, {"yaw": 85, "roll": 175}])
    s = np.linspace(0.0, 1.0, 41)
    turned = palm_rotation(*anim.sample(s)[:, ORIENTATION].T)
    from_a = np.degrees((a.inv() * turned).magnitude())
    to_b = np.degrees((b.inv() * turned).magnitude())
    # evenly the small way: the slerp is s * total from a; where it leaves the reachable
    # orientations the pose is the nearest reachable one, at most its gap away
    gaps = palm_angles_batch(anim._slerp(s))[1]
    assert np.any(gaps > 0.01)  # part of the way is not reachable
    assert np.all(np.abs(from_a - s * total) <= gaps + 1e-6)
    assert np.all(np.diff(to_b) < 0) and to_b[-1] < 1e-9
    assert from_a.max() <= total + 1e-9


def test_the_cubic_does_not_overshoot_its_keys():
    # a finger closing to its bound and holding: a natural spline would bend past 90
    anim = Animation(
        [0, 1, 2, 3], [{"mcp_x_I": 0}, {"mcp_x_I": 90}, {"mcp_x_I": 90}, {"mcp_x_I": 20}]
    )
    mcp = anim.sample(np.linspace(0, 3, 301))[:, INDEX["mcp_x_I"]]
    assert mcp.max() == 90.0 and mcp.min() == 0.0
    np.testing.assert_array_equal(mcp[100:201], 90.0)  # holds between the two equal keys
    for seed in range(20):
        anim = random_animation(100 + seed, 5)
        keys = anim.thetas[:, CUBIC]
        for i in range(len(anim) - 1):
            t = np.linspace(anim.times[i], anim.times[i + 1], 25)[1:-1]
            values = anim._cubic(t)  # the cubic alone (the palm is slerped, tested above)
            lo = np.minimum(keys[i], keys[i + 1]) - 1e-9
            hi = np.maximum(keys[i], keys[i + 1]) + 1e-9
            assert np.all((values >= lo) & (values <= hi))
            # and it is the same values the poses have
            np.testing.assert_allclose(anim.sample(t)[:, CUBIC], values, atol=1e-12)


def test_the_cubic_is_smooth_through_a_key():
    anim = Animation([0, 1, 2], [{"x": 0}, {"x": 50}, {"x": 150}])
    h = 1e-5
    x = anim.sample([1 - h, 1.0, 1 + h])[:, 0]
    left, right = (x[1] - x[0]) / h, (x[2] - x[1]) / h
    assert left == pytest.approx(right, rel=1e-3) and left > 50  # one slope, not two


def test_frames_are_at_the_fps_over_the_duration():
    anim = Animation([0.0, 2.0], ["open hand", "fist"], fps=25)
    times = anim.frame_times()
    assert len(times) == 51 and times[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(np.diff(times), 1 / 25)
    np.testing.assert_array_equal(anim.frames(), anim.sample(times))


def test_edits_return_new_animations():
    anim = Animation([0.0, 1.0], ["open hand", "fist"])
    more = anim.with_key(0.5, "pinch")
    assert len(anim) == 2 and more.times.tolist() == [0.0, 0.5, 1.0]
    replaced = more.with_key(0.5, "OK")
    assert len(replaced) == 3 and replaced != more
    assert more.without_key(1) == anim
    assert anim.with_settings(fps=60, side="left").side == "left"
    with pytest.raises(AnimationError, match="only key"):
        Animation([0.0], ["fist"]).without_key(0)
    with pytest.raises(AnimationError, match="no key 5"):
        anim.without_key(5)


@pytest.mark.parametrize(
    "times, thetas, fps, side, message",
    [
        ([], [], 30, "right", "at least one key"),
        ([0.0, "a"], [{}, {}], 30, "right", r"key 1: its time must be a number.*str 'a'"),
        ([0.0, -1.0], [{}, {}], 30, "right", r"key 1: .*>= 0"),
        ([0.0, float("nan")], [{}, {}], 30, "right", r"key 1: .*finite"),
        ([0.0, 1.0, 0.0], [{}, {}, {}], 30, "right", r"keys 0 and 2 are both at t = 0 s"),
        (
            [0.0, 1.5],
            [{}, {"pip_X": 3}],
            30,
            "right",
            r"key 1 \(t = 1.5 s\): unknown parameter name.*'pip_X'",
        ),
        (
            [0.0, 1.5],
            [{}, {"pip_I": 130}],
            30,
            "right",
            r"key 1 \(t = 1.5 s\): parameter 'pip_I' = 130 deg is out of its range \[0, 120\] deg",
        ),
        ([0.0], [[1, 2]], 30, "right", r"key 0 \(t = 0 s\): a pose must have 21 values"),
        ([0.0], [{}], 0, "right", "fps must be a positive number"),
        ([0.0], [{}], 30, "both", "side must be one of 'right', 'left'"),
    ],
)
def test_bad_keys_are_errors_that_name_the_key_and_the_problem(times, thetas, fps, side, message):
    with pytest.raises(AnimationError, match=message):
        Animation(times, thetas, fps, side)
