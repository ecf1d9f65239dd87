"""POST /fk/batch: N x 20 x 3 joints equal to forward_batch, for poses as lists, by name and by
preset, mixed; an error names the pose; the documented limit is a 413."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.api import create_app
from handviz.api.schemas import FKBatchResponse
from handviz.model import JOINT_NAMES, PARAMETER_NAMES
from handviz.model.presets import PRESETS, preset_theta
from tests.api.conftest import TestClient
from tests.conftest import random_poses


def test_batch_equals_forward_batch(client, model):
    thetas = random_poses(64, 5)
    r = client.post("/fk/batch", json={"thetas": thetas.tolist()})
    assert r.status_code == 200, r.text
    answer = r.json()
    FKBatchResponse.model_validate(answer)
    assert answer["count"] == 64
    assert answer["joint_names"] == list(JOINT_NAMES)
    joints = np.array(answer["joints"])
    assert joints.shape == (64, 20, 3)
    np.testing.assert_allclose(joints, model.forward_batch(thetas), rtol=0, atol=1e-9)
    assert answer["clamped"] == []


def test_batch_clamp_lists_names_clamped_in_any_pose(client, model):
    thetas = random_poses(3, 6)
    thetas[1, 11] = 130.0  # pip_I
    thetas[2, 3] = -100.0  # yaw
    r = client.post("/fk/batch", json={"thetas": thetas.tolist(), "clamp": True})
    assert r.status_code == 200, r.text
    assert r.json()["clamped"] == ["yaw", "pip_I"]
    np.testing.assert_allclose(
        r.json()["joints"], model.forward_batch(thetas, clamp=True), rtol=0, atol=1e-9
    )


def test_batch_error_names_pose_and_parameter(client):
    thetas = random_poses(4, 7)
    thetas[2, 11] = 130.0
    r = client.post("/fk/batch", json={"thetas": thetas.tolist()})
    assert r.status_code == 422
    body = r.json()
    assert body["error"] == "out_of_range" and body["parameter"] == "pip_I"
    assert body["value"] == 130.0 and body["range"] == [0.0, 120.0]
    assert "pose 2" in body["detail"]


def test_batch_above_the_limit_is_413_with_the_limit():
    small = TestClient(create_app(max_batch=5))
    ok = small.post("/fk/batch", json={"thetas": [[0.0] * 21] * 5})
    assert ok.status_code == 200
    r = small.post("/fk/batch", json={"thetas": [[0.0] * 21] * 6})
    assert r.status_code == 413
    assert r.json()["error"] == "batch_too_large" and r.json()["limit"] == 5
    assert "5" in r.json()["detail"]
    # the limit is documented: in GET /model and in the operation's description
    assert small.get("/model").json()["limits"]["max_batch"] == 5
    doc = small.get("/openapi.json").json()["paths"]["/fk/batch"]["post"]
    assert "**5**" in doc["description"]


def test_batch_shapes_are_checked(client):
    for thetas, word in [
        ([], "at least 1"),
        ([[0.0] * 20], "(1, 20)"),
        ([[0.0] * 21, [0.0] * 20], "21"),
        ([[0.0] * 21, "x"], "thetas.1"),
    ]:
        r = client.post("/fk/batch", json={"thetas": thetas})
        assert r.status_code == 422, (thetas, r.text)
        assert word in r.json()["detail"], r.json()


def test_batch_pauses_the_collector_only_while_it_runs(client):
    import gc

    from handviz.api.gc_control import gc_paused

    assert gc.isenabled()
    assert client.post("/fk/batch", json={"thetas": [[0.0] * 21] * 10}).status_code == 200
    assert gc.isenabled()
    # overlapping pauses (batches in several threads): on again only when the last one ends
    with gc_paused():
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert gc.isenabled()
    # a program that turned the collector off itself keeps it off
    gc.disable()
    try:
        assert client.post("/fk/batch", json={"thetas": [[0.0] * 21]}).status_code == 200
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_batch_as_raw_float64(client, model):
    thetas = random_poses(30, 8)
    thetas[4, 11] = 150.0
    r = client.post(
        "/fk/batch",
        json={"thetas": thetas.tolist(), "clamp": True},
        headers={"Accept": "application/octet-stream"},
    )
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/octet-stream"
    assert r.headers["x-handviz-shape"] == "30,20,3"
    assert r.headers["x-handviz-clamped"] == "pip_I"
    joints = np.frombuffer(r.content, dtype="<f8").reshape(30, 20, 3)
    np.testing.assert_array_equal(joints, model.forward_batch(thetas, clamp=True))
    # errors stay JSON whatever was asked for
    r = client.post(
        "/fk/batch", json={"thetas": [[500.0] * 21]}, headers={"Accept": "application/octet-stream"}
    )
    assert r.status_code == 422 and r.json()["error"] == "out_of_range"


def mixed_items(thetas: np.ndarray) -> list:
    """The poses in every shape a pose has, in turn: 21 numbers, all names, only the nonzero
    names (missing names are 0), a preset's name (its pose replaces the row)."""
    items = []
    for i, theta in enumerate(thetas):
        by_name = dict(zip(PARAMETER_NAMES, theta.tolist(), strict=True))
        kind = i % 4
        if kind == 0:
            items.append(theta.tolist())
        elif kind == 1:
            items.append(by_name)
        elif kind == 2:
            theta[[3, 4, 5, 12]] = 0.0  # yaw, pitch, roll, mcp_x_M left out
            items.append(
                {k: v for k, v in by_name.items() if k not in ("yaw", "pitch", "roll", "mcp_x_M")}
            )
        else:
            name = list(PRESETS)[i % len(PRESETS)]
            theta[:] = preset_theta(name)
            items.append(name)
    return items


def test_named_and_mixed_batches_equal_fk_and_forward_batch(client, model):
    thetas = random_poses(24, 31)
    items = mixed_items(thetas)
    assert {type(t) for t in items} == {list, dict, str}
    r = client.post("/fk/batch", json={"thetas": items})
    assert r.status_code == 200, r.text
    answer = r.json()
    FKBatchResponse.model_validate(answer)
    joints = np.array(answer["joints"])
    np.testing.assert_allclose(joints, model.forward_batch(thetas), rtol=0, atol=1e-9)
    for i, item in enumerate(items):  # pose by pose, the answer of POST /fk
        one = client.post("/fk", json={"theta": item}).json()["joints"]
        np.testing.assert_allclose(joints[i], [one[n] for n in JOINT_NAMES], rtol=0, atol=1e-9)
    # all named: the same joints as the same poses as lists (the fast path)
    named = [dict(zip(PARAMETER_NAMES, t.tolist(), strict=True)) for t in thetas]
    by_name = client.post("/fk/batch", json={"thetas": named}).json()
    as_lists = client.post("/fk/batch", json={"thetas": thetas.tolist()}).json()
    assert by_name == as_lists


def test_mixed_batch_clamps_and_answers_raw_float64(client, model):
    thetas = random_poses(8, 32)
    items = mixed_items(thetas)
    items[1]["pip_I"] = 150.0  # a named pose out of range
    thetas[1, 11] = 150.0
    items[4][3] = -95.0  # yaw of a listed pose
    thetas[4, 3] = -95.0
    r = client.post(
        "/fk/batch",
        json={"thetas": items, "clamp": True},
        headers={"Accept": "application/octet-stream"},
    )
    assert r.status_code == 200, r.text
    assert r.headers["x-handviz-clamped"] == "yaw,pip_I"
    joints = np.frombuffer(r.content, dtype="<f8").reshape(8, 20, 3)
    np.testing.assert_array_equal(joints, model.forward_batch(thetas, clamp=True))


BAD_ITEMS = [
    # item, error, parameter, value
    ({"pip_I": 200}, "out_of_range", "pip_I", 200.0),
    ({"pip_X": 1}, "unknown_parameter", "pip_X", None),
    ({"pip_I": "45"}, "not_a_number", "pip_I", "45"),
    ({"mcp_z_L": None}, "not_a_number", "mcp_z_L", None),
    ([0.0] * 20 + [True], "not_a_number", "pip_L", True),
    ([0.0] * 20, "invalid_pose", None, None),
]


@pytest.mark.parametrize(("item", "error", "name", "value"), BAD_ITEMS)
def test_a_bad_item_names_its_index_and_parameter(client, item, error, name, value):
    thetas = [[0.0] * 21, {"pip_M": 30}, "fist", item, {"pip_I": 10}]
    r = client.post("/fk/batch", json={"thetas": thetas})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == error, body
    assert "pose 3" in body["detail"] and "pose 1" not in body["detail"], body["detail"]
    assert body.get("parameter") == name
    if name is not None:
        assert name in body["detail"]
    # the same body fields as POST /fk gives for the same pose
    single = client.post("/fk", json={"theta": item}).json()
    assert {k: v for k, v in body.items() if k != "detail"} == {
        k: v for k, v in single.items() if k != "detail"
    }
    if error == "out_of_range":
        assert body["value"] == value and body["range"] == [0.0, 120.0] and body["unit"] == "deg"


def test_a_not_finite_named_value_names_its_pose(client):
    body = b'{"thetas": [{"pip_I": 10}, {"x": 1, "pip_M": NaN}]}'
    r = client.post("/fk/batch", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422
    err = r.json()
    assert err["error"] == "not_finite" and err["parameter"] == "pip_M" and err["value"] == "NaN"
    assert "pose 1" in err["detail"]


def test_lists_of_different_lengths_name_the_first_wrong_pose(client):
    thetas = [[0.0] * 21, [0.0] * 21, [0.0] * 22, [0.0] * 20]
    r = client.post("/fk/batch", json={"thetas": thetas})
    assert r.status_code == 422 and r.json()["error"] == "invalid_pose"
    assert "pose 2" in r.json()["detail"] and "(22,)" in r.json()["detail"]


def test_a_named_batch_above_the_limit_is_413():
    small = TestClient(create_app(max_batch=3))
    r = small.post("/fk/batch", json={"thetas": ["fist", {"pip_I": 4}, [0.0] * 21, "OK"]})
    assert r.status_code == 413 and r.json()["limit"] == 3
