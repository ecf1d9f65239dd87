"""The animation file: a round trip that is exact, and every kind of wrong file as an error that
names the file, the key and the problem."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handviz.animation import (
    Animation,
    AnimationError,
    animation_to_dict,
    load_animation,
    save_animation,
)
from handviz.model.parameters import INDEX, PARAMETER_NAMES
from tests.conftest import random_poses


def test_save_and_load_give_the_same_animation_exactly(tmp_path):
    rng = np.random.default_rng(4)
    anim = Animation(np.cumsum(rng.uniform(0.01, 1.0, 7)), random_poses(7, 4), 23.976, "left")
    path = save_animation(anim, tmp_path / "a.json")
    again = load_animation(path)
    assert again == anim
    np.testing.assert_array_equal(again.thetas, anim.thetas)  # bit for bit
    data = json.loads(path.read_text())
    assert data["version"] == 1 and data["side"] == "left" and data["fps"] == 23.976
    assert all(list(k["theta"]) == list(PARAMETER_NAMES) for k in data["keys"])
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically, nothing left beside it


def test_a_file_may_leave_out_names_fps_and_side_and_use_any_pose_shape(tmp_path):
    path = tmp_path / "short.json"
    path.write_text(
        json.dumps(
            {
                "version": 1,
                "keys": [
                    {"t": 2, "theta": "fist"},
                    {"t": 0.0, "theta": {"pip_I": 45}},
                    {"t": 1, "theta": [0] * 5 + [30] + [0] * 15},
                ],
            }
        )
    )
    anim = load_animation(path)
    assert anim.fps == 30.0 and anim.side == "right"
    assert anim.times.tolist() == [0.0, 1.0, 2.0]
    assert anim.thetas[0, INDEX["pip_I"]] == 45 and anim.thetas[0].sum() == 45  # missing are 0
    assert anim.thetas[1, INDEX["roll"]] == 30
    assert anim.thetas[2, INDEX["mcp_x_I"]] == 90  # the preset
    assert animation_to_dict(anim)["keys"][2]["theta"]["pip_L"] == 110


def _key(t, **theta):
    return {"t": t, "theta": theta}


GOOD = [_key(0.0), _key(0.5, pip_I=30)]


@pytest.mark.parametrize(
    "content, message, key",
    [
        ("{not json", "is not valid JSON", None),
        ([1, 2], r"expected a JSON object \{\"version\": 1", None),
        ({"version": 2, "keys": GOOD}, "version 2 is not one this handviz reads", None),
        ({"keys": GOOD}, "'version' is missing", None),
        ({"version": 1, "keys": []}, "there are no keys", None),
        ({"version": 1}, "'keys' is missing", None),
        ({"version": 1, "keys": {"t": 0}}, "'keys': Input should be a valid list", None),
        ({"version": 1, "keys": GOOD, "speed": 2}, "unknown field 'speed'", None),
        ({"version": 1, "keys": [*GOOD, 7]}, r"key 2: expected a JSON object", 2),
        ({"version": 1, "keys": [*GOOD, {"t": 1.0}]}, r"key 2 \(t = 1 s\): 'theta' is missing", 2),
        (
            {"version": 1, "keys": [*GOOD, {"t": 1, "theta": {}, "ease": 1}]},
            r"key 2 \(t = 1 s\): unknown field 'ease'",
            2,
        ),
        (
            {"version": 1, "keys": [*GOOD, _key("soon")]},
            r"key 2: its time must be a number of seconds, got str 'soon'",
            2,
        ),
        ({"version": 1, "keys": [*GOOD, _key(True)]}, r"key 2: its time must be a number", 2),
        ({"version": 1, "keys": [*GOOD, _key(0.5)]}, r"keys 1 and 2 are both at t = 0.5 s", 2),
        (
            {"version": 1, "keys": [*GOOD, _key(1.0, pip_Q=3)]},
            r"key 2 \(t = 1 s\): unknown parameter name\(s\) 'pip_Q'",
            2,
        ),
        (
            {"version": 1, "keys": [*GOOD, _key(1.0, mcp_z_M=-7.5)]},
            r"key 2 \(t = 1 s\): parameter 'mcp_z_M' = -7.5 deg is out of its range \[-5, 5\] deg",
            2,
        ),
        (
            {"version": 1, "keys": [*GOOD, _key(1.0, yaw="up")]},
            r"key 2 \(t = 1 s\): parameter 'yaw' must be a number, got str 'up'",
            2,
        ),
        (
            {"version": 1, "keys": [*GOOD, {"t": 1, "theta": "wave"}]},
            r"key 2 \(t = 1 s\): unknown preset 'wave'",
            2,
        ),
        (
            {"version": 1, "side": "middle", "keys": GOOD},
            "side must be one of 'right', 'left', got 'middle'",
            None,
        ),
        (
            {"version": 1, "fps": -5, "keys": GOOD},
            "fps must be a positive number of frames per second, got -5",
            None,
        ),
        ({"version": 1, "fps": "fast", "keys": GOOD}, "fps must be a positive number", None),
    ],
)
def test_a_wrong_file_is_an_error_naming_the_file_the_key_and_the_problem(
    tmp_path, content, message, key
):
    path = tmp_path / "bad.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(AnimationError, match=message) as caught:
        load_animation(path)
    assert str(caught.value).startswith(f"animation file {path}")
    assert caught.value.key == key


def test_a_missing_file_is_an_error_naming_it(tmp_path):
    with pytest.raises(AnimationError, match=r"cannot read animation file .*nope.json"):
        load_animation(tmp_path / "nope.json")
