"""POST /fk/batch: N x 20 x 3 joints equal to forward_batch; the documented limit is a 413."""

from __future__ import annotations

import numpy as np

from handviz.api import create_app
from handviz.api.schemas import FKBatchResponse
from handviz.model import JOINT_NAMES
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
