"""Presets are named poses over REST: {"theta": "fist"} on /fk, /mesh and as /fk/batch items;
GET /model lists them; an unknown name is a 422 naming every preset."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

from handviz import HandModel
from handviz.model import JOINT_NAMES
from handviz.model.mesh import export_mesh
from handviz.model.presets import PRESETS, preset_theta
from tests.api.test_fk import assert_same_pose


@pytest.mark.parametrize("name", list(PRESETS))
def test_fk_of_a_preset_is_the_presets_pose(client, model, name):
    r = client.post("/fk", json={"theta": name})
    assert r.status_code == 200, r.text
    assert_same_pose(r.json(), model.forward(preset_theta(name)))
    # the same pose as its values, sent by name
    by_values = client.post("/fk", json={"theta": PRESETS[name]}).json()
    assert by_values == r.json()


@pytest.mark.parametrize("spelling", ["open_hand", "Open hand", "OPEN-HAND", " open hand "])
def test_a_presets_name_ignores_case_and_separators(client, spelling):
    expected = client.post("/fk", json={"theta": "open hand"}).json()
    assert client.post("/fk", json={"theta": spelling}).json() == expected
    assert expected["theta"]["mcp_z_T"] == -40  # the open hand's spread thumb


def test_a_preset_on_another_hand_and_with_clamp(client):
    r = client.post("/fk", json={"theta": "fist", "scale": 1.5, "clamp": True})
    assert r.status_code == 200, r.text
    assert_same_pose(r.json(), HandModel().with_scale(1.5).forward(preset_theta("fist")))
    assert r.json()["clamped"] == []  # a preset is inside the ranges


def test_mesh_of_a_preset_is_the_presets_mesh(client, model):
    r = client.post("/mesh", json={"theta": "fist", "format": "ply"})
    assert r.status_code == 200, r.text
    assert r.content == export_mesh(model.mesh(preset_theta("fist")), "ply")
    # a fist is shorter than the rest hand along the fingers (+y)
    loaded = trimesh.load(io.BytesIO(r.content), file_type="ply", force="mesh")
    assert loaded.bounds[1, 1] < model.mesh({}).bounds[1, 1] - 50


def test_batch_items_may_be_presets(client, model):
    names = ["fist", "OK", "pinch", "pointing", "open_hand"]
    r = client.post("/fk/batch", json={"thetas": names})
    assert r.status_code == 200, r.text
    expected = model.forward_batch(np.array([preset_theta(n) for n in names]))
    np.testing.assert_allclose(r.json()["joints"], expected, rtol=0, atol=1e-9)


def test_model_lists_the_presets(client):
    presets = client.get("/model").json()["presets"]
    assert [p["name"] for p in presets] == list(PRESETS)
    for p in presets:
        assert p["theta"] == PRESETS[p["name"]]
        # a listed preset is a pose by its name and by its values alike
        a = client.post("/fk", json={"theta": p["name"]}).json()
        b = client.post("/fk", json={"theta": p["theta"]}).json()
        assert a == b


def assert_names_every_preset(body: dict, *words: str) -> None:
    assert body["error"] == "unknown_preset", body
    for word in [*PRESETS, *words]:
        assert word in body["detail"], (word, body["detail"])


@pytest.mark.parametrize("path", ["/fk", "/mesh"])
def test_an_unknown_preset_is_a_422_naming_the_presets(client, path):
    r = client.post(path, json={"theta": "clenched"})
    assert r.status_code == 422 and r.headers["content-type"] == "application/json"
    assert_names_every_preset(r.json(), "'clenched'", "theta")


def test_an_unknown_preset_in_a_batch_names_its_index(client):
    r = client.post("/fk/batch", json={"thetas": ["fist", [0.0] * 21, "fsit"]})
    assert r.status_code == 422
    body = r.json()
    assert_names_every_preset(body, "'fsit'", "thetas.2")
    assert body["errors"][0]["loc"] == ["thetas", 2]


def test_a_huge_unknown_name_still_lists_the_presets(client):
    r = client.post("/fk", json={"theta": "x" * 100_000})
    assert r.status_code == 422 and len(r.content) < 2000
    assert_names_every_preset(r.json(), "xxx...")


def test_preset_joints_are_the_same_over_real_http(http, model):
    r = http.post("/fk/batch", json={"thetas": ["pinch"]}, headers={"Accept": "application/json"})
    assert r.status_code == 200
    tips = dict(zip(JOINT_NAMES, r.json()["joints"][0], strict=True))
    # pinch brings the thumb tip to the index tip (within 15 mm, the preset's promise)
    assert np.linalg.norm(np.subtract(tips["T_tip"], tips["I_tip"])) < 15
