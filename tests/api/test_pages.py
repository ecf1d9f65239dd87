"""The landing page, the offline docs and their files; CORS only for the configured origins."""

from __future__ import annotations

import re

import pytest

from handviz.api import create_app
from handviz.model.presets import PRESETS
from tests.api.conftest import TestClient


def local_refs(html: str) -> list[str]:
    return re.findall(r'(?:src|href)="([^"]+)"', html)


def test_landing_page_explains_and_has_a_form(client):
    r = client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    html = r.text
    assert 'id="fk-form"' in html and "POST /fk" in html and "/fk/batch" in html
    for ref in local_refs(html):
        assert not ref.startswith(("http:", "https:", "//")), ref
        assert client.get("/" + ref).status_code == 200, ref
    js = client.get("/assets/api/app.js")
    assert "javascript" in js.headers["content-type"]
    assert 'api("fk")' in js.text and 'api("model")' in js.text


def test_docs_work_without_internet(client):
    r = client.get("/docs")
    assert r.status_code == 200
    refs = local_refs(r.text) + re.findall(r"url: '([^']+)'", r.text)
    assert refs and all(ref.startswith("/") and not ref.startswith("//") for ref in refs), refs
    assert "cdn" not in r.text and "https://" not in r.text.split("<script>")[0]
    types = {ref: client.get(ref).headers["content-type"] for ref in refs}
    assert "javascript" in types["/assets/docs/swagger-ui-bundle.js"]
    assert types["/assets/docs/swagger-ui.css"].startswith("text/css")
    assert types["/openapi.json"] == "application/json"
    assert len(client.get("/assets/docs/swagger-ui-bundle.js").content) > 500_000


def test_docs_follow_a_mount_prefix():
    from fastapi import FastAPI

    outer = FastAPI()
    outer.mount("/hand", create_app())
    c = TestClient(outer)
    html = c.get("/hand/docs").text
    assert "/hand/openapi.json" in html and "/hand/assets/docs/swagger-ui.css" in html
    assert c.get("/hand/assets/docs/swagger-ui.css").status_code == 200


def test_openapi_documents_every_body(client):
    schema = client.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    for path, name in [
        ("/fk", "FKRequest"),
        ("/fk/batch", "FKBatchRequest"),
        ("/mesh", "MeshRequest"),
    ]:
        op = schema["paths"][path]["post"]
        ref = op["requestBody"]["content"]["application/json"]["schema"]["$ref"]
        assert ref == f"#/components/schemas/{name}"
        assert {"400", "413", "415", "422"} <= set(op["responses"])
    theta = components["FKRequest"]["properties"]["theta"]
    by_name, as_list, by_preset = theta["anyOf"]
    assert (
        len(by_name["properties"]) == 21
        and "[0, 120] deg" in by_name["properties"]["pip_I"]["description"]
    )
    assert as_list["minItems"] == as_list["maxItems"] == 21
    # a preset's name is a pose too (issue 16): an enum of the presets, the same in a batch
    assert by_preset["type"] == "string" and by_preset["enum"] == list(PRESETS)
    assert components["MeshRequest"]["properties"]["theta"] == theta
    assert components["FKBatchRequest"]["properties"]["thetas"]["items"]["anyOf"] == theta["anyOf"]
    assert "HandGeometry" in components


ORIGIN = "https://course.example.org"


@pytest.fixture(scope="module")
def cors_client():
    return TestClient(create_app(cors_origins=[ORIGIN]))


def test_cors_allows_the_configured_origin(cors_client):
    pre = cors_client.options(
        "/fk",
        headers={"Origin": ORIGIN, "Access-Control-Request-Method": "POST",
                 "Access-Control-Request-Headers": "content-type"},
    )  # fmt: skip
    assert pre.status_code == 200
    assert pre.headers["access-control-allow-origin"] == ORIGIN
    assert "POST" in pre.headers["access-control-allow-methods"]
    r = cors_client.post("/fk", json={"theta": {}}, headers={"Origin": ORIGIN})
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == ORIGIN


def test_cors_refuses_other_origins(cors_client):
    other = "https://elsewhere.example.com"
    pre = cors_client.options(
        "/fk", headers={"Origin": other, "Access-Control-Request-Method": "POST"}
    )
    assert pre.status_code == 400 and "access-control-allow-origin" not in pre.headers
    assert pre.json()["error"] == "cors_refused" and other in pre.json()["detail"]
    r = cors_client.post("/fk", json={"theta": {}}, headers={"Origin": other})
    assert "access-control-allow-origin" not in r.headers


def test_no_cors_by_default(client):
    r = client.post("/fk", json={"theta": {}}, headers={"Origin": ORIGIN})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
