"""GET /model describes the model exactly; POST /mesh returns the posed mesh as a file."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

from handviz.api.schemas import ModelResponse
from handviz.model import JOINT_NAMES, PARAMETERS, SEGMENT_NAMES, HandGeometry
from handviz.model.mesh import MESH_FORMATS


def test_model_lists_parameters_in_the_seeds_order(client):
    r = client.get("/model")
    assert r.status_code == 200
    body = r.json()
    ModelResponse.model_validate(body)  # the documented response schema
    assert [p["name"] for p in body["parameters"]] == [p.name for p in PARAMETERS]
    for got, p in zip(body["parameters"], PARAMETERS, strict=True):
        assert (got["unit"], got["min"], got["max"]) == (p.unit, p.min, p.max)
    assert body["parameters"][11] == {
        "name": "pip_I", "unit": "deg", "min": 0.0, "max": 120.0,
        "meaning": "index PIP flexion", "group": "index",
    }  # fmt: skip
    assert body["parameters"][0]["min"] is None  # x is unbounded
    assert body["joint_names"] == list(JOINT_NAMES)
    assert body["segment_names"] == list(SEGMENT_NAMES)


def test_model_geometry_and_primitives_are_the_default_hand(client, model):
    body = client.get("/model").json()
    assert HandGeometry.model_validate(body["geometry"]) == model.geometry
    prims = body["primitives"]
    assert len(prims) == 16 and sum(p["kind"] == "cylinder" for p in prims) == 14
    for got, prim in zip(prims, model.primitives(), strict=True):
        assert got["name"] == prim.name and got["segment"] == prim.segment
        np.testing.assert_allclose(got["rest_transform"], prim.rest_transform, atol=1e-12)
        dims = [got["radius"], got["height"]] if prim.kind == "cylinder" else got["extents"]
        np.testing.assert_allclose(dims, prim.dimensions, atol=1e-12)
    for name, pos in model.rest_joints().items():
        np.testing.assert_allclose(body["rest_joints"][name], pos, atol=1e-12)
    conv = body["conventions"]
    assert conv["units"] == {"length": "mm", "angle": "deg"}
    assert "y up" in conv["frame"] and "(X, -Y, -Z)" in conv["camera_to_world"]
    assert conv["dip_per_pip"] == pytest.approx(2 / 3)


def test_health(client):
    r = client.get("/health")
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_mesh_default_is_glb_of_the_posed_model(client, model):
    theta = {"pip_I": 60, "x": 10, "pitch": 30}
    r = client.post("/mesh", json={"theta": theta})
    assert r.status_code == 200
    assert r.headers["content-type"] == "model/gltf-binary"
    assert r.content[:4] == b"glTF"
    assert 'filename="hand.glb"' in r.headers["content-disposition"]
    loaded = trimesh.load(io.BytesIO(r.content), file_type="glb", force="mesh")
    expected = model.mesh(theta)
    assert len(loaded.faces) == len(expected.faces)
    np.testing.assert_allclose(loaded.bounds, expected.bounds, atol=1e-3)


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_mesh_obj_and_ply(client, model, fmt):
    r = client.post("/mesh", json={"theta": [0.0] * 11 + [45.0] + [0.0] * 9, "format": fmt})
    assert r.status_code == 200
    assert r.headers["content-type"].split(";")[0] == MESH_FORMATS[fmt]
    loaded = trimesh.load(io.BytesIO(r.content), file_type=fmt, force="mesh")
    np.testing.assert_allclose(loaded.bounds, model.mesh({"pip_I": 45}).bounds, atol=1e-3)


def test_mesh_clamp_and_errors(client):
    r = client.post("/mesh", json={"theta": {"pip_I": 200}, "clamp": True, "format": "ply"})
    assert r.status_code == 200 and r.headers["x-handviz-clamped"] == "pip_I"
    r = client.post("/mesh", json={"theta": {"pip_I": 200}})
    assert r.status_code == 422 and r.json()["parameter"] == "pip_I"
    r = client.post("/mesh", json={"format": "stl"})
    assert r.status_code == 422 and "'glb', 'obj' or 'ply'" in r.json()["detail"]


def test_mesh_of_a_scaled_hand_is_bigger(client):
    small = client.post("/mesh", json={"format": "ply", "scale": 0.5}).content
    big = client.post("/mesh", json={"format": "ply", "scale": 2.0}).content
    ext = [trimesh.load(io.BytesIO(b), file_type="ply").extents for b in (small, big)]
    np.testing.assert_allclose(ext[1] / ext[0], 4.0, rtol=1e-6)


def test_mesh_too_far_away_for_32_bit_floats_is_refused(client):
    r = client.post("/mesh", json={"theta": {"x": 1e300}})
    assert r.status_code == 422 and r.json()["error"] == "not_representable"
    assert "x, y, z" in r.json()["detail"]
    # forward kinematics itself is fine there (the positions are unbounded)
    assert client.post("/fk", json={"theta": {"x": 1e300}}).json()["joints"]["wrist"][0] == 1e300
