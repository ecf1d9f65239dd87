"""POST /fk answers what the Python API answers, for both pose shapes, clamping and other hands."""

from __future__ import annotations

import numpy as np
import pytest

from handviz import HandModel
from handviz.api.schemas import FKResponse
from handviz.model import JOINT_NAMES, PARAMETER_NAMES, SEGMENT_NAMES, HandGeometry
from tests.conftest import random_poses


def assert_same_pose(answer: dict, pose) -> None:
    FKResponse.model_validate(answer)  # the documented response schema
    assert list(answer["joints"]) == list(JOINT_NAMES)
    assert list(answer["frames"]) == list(SEGMENT_NAMES)
    joints = np.array([answer["joints"][n] for n in JOINT_NAMES])
    frames = np.array([answer["frames"][n] for n in SEGMENT_NAMES])
    np.testing.assert_allclose(joints, pose.joint_array, rtol=0, atol=1e-9)
    np.testing.assert_allclose(frames, pose.frame_array, rtol=0, atol=1e-9)
    np.testing.assert_allclose([answer["theta"][n] for n in PARAMETER_NAMES], pose.theta, atol=0)
    assert answer["clamped"] == pose.clamped


@pytest.mark.parametrize("seed", range(5))
def test_list_pose_equals_python_api(client, model, seed):
    theta = random_poses(1, seed)[0]
    r = client.post("/fk", json={"theta": theta.tolist()})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/json"
    assert_same_pose(r.json(), model.forward(theta))


def test_name_keyed_pose_missing_names_are_zero(client, model):
    r = client.post("/fk", json={"theta": {"pip_I": 45, "mcp_x_M": 30, "x": -12.5}})
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["theta"]["pip_I"] == 45 and answer["theta"]["yaw"] == 0
    assert_same_pose(answer, model.forward({"pip_I": 45, "mcp_x_M": 30, "x": -12.5}))
    # the index tip moved off the rest line towards the palm (+z), the ring tip did not
    assert answer["joints"]["I_tip"][2] > 10
    assert answer["joints"]["R_tip"][2] == pytest.approx(0, abs=1e-9)


def test_both_shapes_give_the_same_answer(client):
    theta = random_poses(1, 42)[0]
    by_name = dict(zip(PARAMETER_NAMES, theta.tolist(), strict=True))
    a = client.post("/fk", json={"theta": theta.tolist()}).json()
    b = client.post("/fk", json={"theta": by_name}).json()
    assert a == b


def test_empty_body_object_is_the_rest_pose(client, model):
    r = client.post("/fk", json={})
    assert r.status_code == 200
    assert_same_pose(r.json(), model.forward({}))


def test_clamp_reports_what_it_clamped(client, model):
    r = client.post("/fk", json={"theta": {"pip_I": 150, "mcp_z_M": -9, "x": 1e4}, "clamp": True})
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["clamped"] == ["pip_I", "mcp_z_M"]  # the seed's order
    assert answer["theta"]["pip_I"] == 120 and answer["theta"]["mcp_z_M"] == -5
    assert_same_pose(answer, model.forward({"pip_I": 150, "mcp_z_M": -9, "x": 1e4}, clamp=True))


def test_scale_poses_a_scaled_hand(client):
    theta = random_poses(1, 3)[0]
    r = client.post("/fk", json={"theta": theta.tolist(), "scale": 1.25})
    assert r.status_code == 200, r.text
    assert_same_pose(r.json(), HandModel().with_scale(1.25).forward(theta))
    default = client.post("/fk", json={"theta": theta.tolist()}).json()
    assert r.json()["joints"]["M_tip"] != default["joints"]["M_tip"]


def test_posted_geometry_is_used(client, model):
    data = model.geometry.model_dump(mode="json")
    data["fingers"]["I"]["lengths"] = [60.0, 30.0, 20.0]
    geometry = HandGeometry.model_validate(data)
    r = client.post("/fk", json={"theta": {"pip_I": 30}, "geometry": data})
    assert r.status_code == 200, r.text
    assert_same_pose(r.json(), HandModel(geometry).forward({"pip_I": 30}))
    # scale with geometry: the posted hand, scaled
    r = client.post("/fk", json={"theta": {}, "geometry": data, "scale": 0.5})
    expected = HandModel(geometry.scaled(0.5)).forward({})
    assert_same_pose(r.json(), expected)


def test_real_http_answers_equal_python_api(http, model):
    theta = random_poses(1, 9)[0]
    r = http.post("/fk", json={"theta": theta.tolist()})
    assert r.status_code == 200
    assert_same_pose(r.json(), model.forward(theta))


def test_each_app_answers_with_its_own_hand_and_limits(client, model):
    # the routers are shared by every app; the hand and the limits are each app's own state
    from handviz.api import create_app
    from tests.api.conftest import TestClient

    big = HandModel().with_scale(1.3)
    other = TestClient(create_app(big, max_batch=3))
    theta = random_poses(1, 12)[0].tolist()
    assert_same_pose(other.post("/fk", json={"theta": theta}).json(), big.forward(theta))
    assert_same_pose(client.post("/fk", json={"theta": theta}).json(), model.forward(theta))
    described = other.get("/model").json()
    assert HandGeometry.model_validate(described["geometry"]) == big.geometry
    assert described["limits"]["max_batch"] == 3
    assert client.get("/model").json()["limits"]["max_batch"] == 10_000
    assert other.post("/fk/batch", json={"thetas": [theta] * 4}).status_code == 413
    assert client.post("/fk/batch", json={"thetas": [theta] * 4}).status_code == 200
