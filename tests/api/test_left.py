"""`"side": "left"` (issue 12): /fk, /fk/batch, /mesh and /model answer what HandModel(side="left")
answers; the default is the service's hand (right); a bad side is a 422 naming it."""

from __future__ import annotations

import numpy as np
import pytest

from handviz import HandModel
from handviz.api import create_app
from handviz.api.schemas import ModelResponse
from handviz.model import HandGeometry
from handviz.model.mesh import export_mesh
from tests.api.conftest import TestClient
from tests.api.test_fk import assert_same_pose
from tests.conftest import random_poses

LEFT = HandModel(side="left")


@pytest.mark.parametrize("seed", range(3))
def test_fk_of_a_left_hand_is_the_models(client, model, seed):
    theta = random_poses(1, 40 + seed)[0]
    r = client.post("/fk", json={"theta": theta.tolist(), "side": "left"})
    assert r.status_code == 200, r.text
    assert_same_pose(r.json(), LEFT.forward(theta))
    # the mirror image of the right hand in the same pose, about the wrist's plane x = theta.x
    right = client.post("/fk", json={"theta": theta.tolist(), "side": "right"}).json()
    assert right == client.post("/fk", json={"theta": theta.tolist()}).json()
    for name, p in r.json()["joints"].items():
        q = right["joints"][name]
        assert p[0] == pytest.approx(2 * theta[0] - q[0], abs=1e-9)
        assert p[1:] == pytest.approx(q[1:], abs=1e-9)


def test_a_left_hand_with_a_scale_a_geometry_and_a_preset(client, model):
    r = client.post("/fk", json={"theta": "fist", "side": "left", "scale": 1.3})
    assert r.status_code == 200, r.text
    assert_same_pose(r.json(), HandModel(side="left").with_scale(1.3).forward("fist"))
    data = model.geometry.model_dump(mode="json")
    data["fingers"]["M"]["lengths"] = [55.0, 30.0, 22.0]
    hand = HandModel(HandGeometry.model_validate(data), side="left")
    r = client.post("/fk", json={"theta": {"pip_M": 40}, "geometry": data, "side": "left"})
    assert_same_pose(r.json(), hand.forward({"pip_M": 40}))


def test_batch_of_a_left_hand_as_json_and_as_raw_float64(client):
    thetas = random_poses(25, 44)
    r = client.post("/fk/batch", json={"thetas": thetas.tolist(), "side": "left"})
    assert r.status_code == 200, r.text
    np.testing.assert_allclose(r.json()["joints"], LEFT.forward_batch(thetas), rtol=0, atol=1e-9)
    raw = client.post(
        "/fk/batch",
        json={"thetas": thetas.tolist(), "side": "left"},
        headers={"Accept": "application/octet-stream"},
    )
    assert raw.status_code == 200 and raw.headers["x-handviz-shape"] == "25,20,3"
    joints = np.frombuffer(raw.content, dtype="<f8").reshape(25, 20, 3)
    np.testing.assert_array_equal(joints, LEFT.forward_batch(thetas))
    # named poses and presets (the general path) take the side too
    named = client.post("/fk/batch", json={"thetas": ["fist", {"pip_I": 30}], "side": "left"})
    poses = np.array([LEFT.forward(t).theta for t in ("fist", {"pip_I": 30})])
    expected = LEFT.forward_batch(poses)
    np.testing.assert_allclose(named.json()["joints"], expected, rtol=0, atol=1e-9)


def test_mesh_of_a_left_hand_is_the_models(client, model):
    theta = {"pip_I": 50, "mcp_z_T": -40, "x": 20, "pitch": 30}
    r = client.post("/mesh", json={"theta": theta, "side": "left", "format": "ply"})
    assert r.status_code == 200, r.text
    assert r.content == export_mesh(LEFT.mesh(theta), "ply")
    right = client.post("/mesh", json={"theta": theta, "format": "ply"}).content
    assert right == export_mesh(model.mesh(theta), "ply") and right != r.content


def test_model_of_a_left_hand_is_the_models(client, model):
    r = client.get("/model", params={"side": "left"})
    assert r.status_code == 200, r.text
    body = r.json()
    ModelResponse.model_validate(body)
    assert body["side"] == "left" and client.get("/model").json()["side"] == "right"
    for got, prim in zip(body["primitives"], LEFT.primitives(), strict=True):
        assert got["name"] == prim.name
        np.testing.assert_allclose(got["rest_transform"], prim.rest_transform, atol=1e-12)
    for name, pos in LEFT.rest_joints().items():
        np.testing.assert_allclose(body["rest_joints"][name], pos, atol=1e-12)
    # mirrored: the left thumb at -x where the right one is at +x
    right = model.rest_joints()["T_tip"]
    assert body["rest_joints"]["T_tip"] == pytest.approx([-right[0], right[1], right[2]])
    left_hand = body["conventions"]["left_hand"]
    assert "mirror image" in left_hand and "thumb at -x" in left_hand
    # all else is the same for both sides
    same = {k: v for k, v in body.items() if k not in ("side", "primitives", "rest_joints")}
    right_body = client.get("/model", params={"side": "right"}).json()
    assert same == {k: v for k, v in right_body.items() if k in same}


def test_a_service_of_a_left_hand_answers_left_by_default():
    left = TestClient(create_app(HandModel(side="left")))
    theta = random_poses(1, 45)[0].tolist()
    assert_same_pose(left.post("/fk", json={"theta": theta}).json(), LEFT.forward(theta))
    assert_same_pose(
        left.post("/fk", json={"theta": theta, "side": "right"}).json(), HandModel().forward(theta)
    )
    assert left.get("/model").json()["side"] == "left"


@pytest.mark.parametrize("side", ["Left", "l", "", 1, None, ["left"]])
@pytest.mark.parametrize("path", ["/fk", "/fk/batch", "/mesh"])
def test_a_bad_side_is_a_422_naming_it(client, path, side):
    body = {"side": side, **({"thetas": [[0.0] * 21]} if path == "/fk/batch" else {})}
    r = client.post(path, json=body)
    if side is None:  # null is the default side
        assert r.status_code == 200, r.text
        return
    assert r.status_code == 422, r.text
    err = r.json()
    assert err["error"] == "invalid_side", err
    assert "side" in err["detail"] and "'right' or 'left'" in err["detail"]
    assert repr(side)[:10] in err["detail"]


def test_a_bad_side_on_model_is_a_422_naming_it(client):
    r = client.get("/model", params={"side": "sinister"})
    assert r.status_code == 422 and r.json()["error"] == "invalid_side"
    assert "'sinister'" in r.json()["detail"]


def test_the_side_is_documented_on_every_route(client):
    schema = client.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    for name in ("FKRequest", "FKBatchRequest", "MeshRequest"):
        side = components[name]["properties"]["side"]
        assert {"type": "string", "enum": ["right", "left"]}.items() <= side["anyOf"][0].items()
        assert "mirror image" in side["description"]
    (parameter,) = schema["paths"]["/model"]["get"]["parameters"]
    assert parameter["name"] == "side" and parameter["schema"]["enum"] == ["right", "left"]
