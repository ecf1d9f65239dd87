"""Every bad request is a 4xx with a JSON body naming the problem; never a 500."""

from __future__ import annotations

import httpx
import pytest

from handviz.api import create_app
from tests.api.conftest import TestClient

ZEROS = [0.0] * 21


def check_error(r, status: int, error: str, *words: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/json")
    body = r.json()
    assert body["error"] == error, body
    for word in words:
        assert word in body["detail"], (word, body["detail"])
    return body


@pytest.mark.parametrize(
    ("theta", "name", "value", "rng"),
    [
        ({"pip_I": 200}, "pip_I", 200.0, [0.0, 120.0]),
        ({"mcp_z_L": -0.5}, "mcp_z_L", -0.5, [0.0, 30.0]),
        ({"yaw": 90.0001}, "yaw", 90.0001, [-90.0, 90.0]),
        ([0.0] * 5 + [-46.0] + [0.0] * 15, "roll", -46.0, [-45.0, 180.0]),
    ],
)
def test_out_of_range_names_parameter_value_and_range(client, theta, name, value, rng):
    body = check_error(client.post("/fk", json={"theta": theta}), 422, "out_of_range", name)
    assert body["parameter"] == name and body["value"] == value and body["range"] == rng
    assert body["unit"] == "deg"
    assert f"[{rng[0]:g}, {rng[1]:g}]" in body["detail"]


@pytest.mark.parametrize(
    ("raw", "value"),
    [
        (b"NaN", "NaN"),
        (b"Infinity", "Infinity"),
        (b"-Infinity", "-Infinity"),
        (b"1e400", "Infinity"),
    ],
)
def test_not_finite_values_are_named(client, raw, value):
    # JSON has no NaN; Python's json and pydantic read these tokens, so they must be refused
    body = b'{"theta": {"x": 1, "pip_M": ' + raw + b"}}"
    r = client.post("/fk", content=body, headers={"content-type": "application/json"})
    err = check_error(r, 422, "not_finite", "pip_M", "finite")
    assert err["parameter"] == "pip_M" and err["value"] == value


def test_not_finite_in_list_and_unbounded_position(client):
    body = b'{"theta": [1e999' + b", 0" * 20 + b"]}"
    r = client.post("/fk", content=body, headers={"content-type": "application/json"})
    err = check_error(r, 422, "not_finite", "'x'")
    assert err["range"] == [None, None] and err["unit"] == "mm"


def test_out_of_range_is_fine_with_clamp_but_nan_is_not(client):
    assert client.post("/fk", json={"theta": {"pip_I": 500}, "clamp": True}).status_code == 200
    body = b'{"theta": {"pip_I": NaN}, "clamp": true}'
    r = client.post("/fk", content=body, headers={"content-type": "application/json"})
    check_error(r, 422, "not_finite", "pip_I")


@pytest.mark.parametrize(
    ("body", "error", "words"),
    [
        ({"theta": ZEROS[:20]}, "invalid_pose", ["21 values", "shape (20,)"]),
        ({"theta": ZEROS + [0.0]}, "invalid_pose", ["21 values"]),
        ({"theta": {"pip_X": 3}}, "unknown_parameter", ["'pip_X'", "pip_I"]),
        ({"theta": {"pip_I": "45"}}, "not_a_number", ["pip_I", "str"]),
        ({"theta": {"pip_I": True}}, "not_a_number", ["pip_I", "bool"]),
        ({"theta": {"pip_I": None}}, "not_a_number", ["pip_I"]),
        ({"theta": ZEROS[:10] + ["a"] + ZEROS[11:]}, "not_a_number", ["mcp_z_I"]),
        ({"theta": ZEROS[:10] + [[1]] + ZEROS[11:]}, "not_a_number", ["mcp_z_I", "list"]),
        # a string is a preset's name (issue 16): this one names none
        ({"theta": "pip_I=45"}, "unknown_preset", ["theta", "'pip_I=45'", "fist", "open hand"]),
        ({"theta": 45}, "invalid_request", ["theta", "int"]),
        ({"theta": None}, "invalid_request", ["theta"]),
        ({"theta": {}, "clamp": "yes"}, "invalid_request", ["clamp"]),
        ({"theta": {}, "scale": 0}, "invalid_request", ["scale", "greater than 0.2"]),
        ({"theta": {}, "scale": 9}, "invalid_request", ["scale", "less than 5"]),
        ({"theta": {}, "geometry": {"fingers": {}}}, "invalid_request", ["geometry"]),
        ({"thetas": [ZEROS]}, "invalid_request", ["thetas", "Extra inputs"]),
    ],
)
def test_wrong_shapes_and_types_are_named(client, body, error, words):
    check_error(client.post("/fk", json=body), 422, error, *words)


def test_bad_geometry_names_the_rule(client, model):
    data = model.geometry.model_dump(mode="json")
    data["fingers"]["T"]["mcp"] = [-80.0, 40.0, 0.0]  # thumb on the little finger's side
    body = check_error(client.post("/fk", json={"geometry": data}), 422, "invalid_request")
    assert "ordered little, ring, middle, index, thumb" in body["detail"]


@pytest.mark.parametrize(
    ("content", "status", "error"),
    [
        (b'{"theta": ', 400, "invalid_json"),
        (b"{'theta': {}}", 400, "invalid_json"),
        (b"\xff\xfe", 400, "invalid_json"),
        (b"", 422, "empty_body"),
        (b"[1, 2]", 422, "invalid_request"),
        (b'"theta"', 422, "invalid_request"),
    ],
)
def test_bodies_that_are_not_a_request(client, content, status, error):
    for path in ("/fk", "/fk/batch", "/mesh"):
        r = client.post(path, content=content, headers={"content-type": "application/json"})
        check_error(r, status, error)


def test_wrong_content_type_is_415(client):
    r = client.post("/fk", content=b"pip_I=45", headers={"content-type": "text/plain"})
    check_error(r, 415, "unsupported_media_type", "application/json", "text/plain")
    # a form post (as from a plain HTML form) is refused the same way
    r = client.post("/fk", data={"pip_I": "45"})
    check_error(r, 415, "unsupported_media_type")


def test_unknown_route_and_method_are_json(client):
    check_error(client.get("/nope"), 404, "not_found", "/nope")
    check_error(client.get("/fk"), 405, "method_not_allowed")
    check_error(client.delete("/model"), 405, "method_not_allowed")
    check_error(client.get("/assets/docs/missing.js"), 404, "not_found")


def test_body_too_large_is_413_declared_or_streamed():
    small = TestClient(create_app(max_body_bytes=2000))
    big = b'{"theta": {}, "pad": "' + b"x" * 3000 + b'"}'
    r = small.post("/fk", content=big, headers={"content-type": "application/json"})
    body = check_error(r, 413, "too_large", "2000 bytes")
    assert body["limit"] == 2000

    def chunks():  # no Content-Length: the limit counts what arrives
        for _ in range(10):
            yield b" " * 500

    r = small.post("/fk", content=chunks(), headers={"content-type": "application/json"})
    assert "content-length" not in {k.lower() for k in r.request.headers}
    check_error(r, 413, "too_large")
    # under the limit all is normal
    assert small.post("/fk", json={"theta": {"pip_I": 10}}).status_code == 200


def test_body_limit_on_a_real_server_keeps_serving(http, app):
    limit = app.state.limits.max_body_bytes
    big = b"[" + b"0," * (limit // 2) + b"0]"
    r = http.post("/fk/batch", content=big, headers={"content-type": "application/json"})
    check_error(r, 413, "too_large", str(limit))
    assert http.get("/health").json()["status"] == "ok"


def test_server_survives_a_stream_of_bad_requests(http, model):
    bad = [
        b"{",
        b"null",
        b'{"theta": {"pip_I": 1e309}}',
        b'{"theta": [' + b"1," * 10000 + b"1]}",
        b'{"theta": {"' + b"a" * 5000 + b'": 1}}',
        b'{"thetas": [[' + b"[" * 50 + b"]]]}",
        b'{"theta": {"pip_I": 12}, "format": "stl"}',
    ]
    for content in bad:
        for path in ("/fk", "/fk/batch", "/mesh"):
            r = http.post(path, content=content, headers={"content-type": "application/json"})
            assert 400 <= r.status_code < 500, (path, content[:40], r.status_code, r.text[:200])
            assert "detail" in r.json()
    r = http.post("/fk", json={"theta": {"pip_I": 12}})
    assert r.status_code == 200
    assert r.json()["joints"]["I_tip"] == pytest.approx(
        model.forward({"pip_I": 12}).joints["I_tip"]
    )


def test_malformed_http_does_not_stop_the_server(live_server):
    import socket

    with socket.create_connection((live_server.host, live_server.port), timeout=5) as s:
        s.sendall(b"POST /fk HTTP/1.1\r\nHost: x\r\nContent-Length: nope\r\n\r\n{}")
        reply = s.recv(1000)
    assert reply.startswith(b"HTTP/1.1 4")
    assert httpx.get(live_server.url + "/health").status_code == 200


def test_huge_bad_bodies_get_short_answers(client):
    r = client.post("/fk", json={"theta": {f"k{i}": 1 for i in range(20000)}})
    body = check_error(r, 422, "unknown_parameter", "'k0'", "more characters")
    assert len(r.content) < 3000 and body["parameter"] == "k0"
    deep = b"[" * 100_000 + b"]" * 100_000
    r = client.post("/fk", content=deep, headers={"content-type": "application/json"})
    check_error(r, 400, "invalid_json", "recursion")


@pytest.mark.parametrize("path", ["/fk", "/mesh", "/fk/batch", "/ik"])
@pytest.mark.parametrize("as_list", [False, True])
def test_an_integer_beyond_the_float_range_is_not_finite(client, path, as_list):
    # JSON integers have no size limit; 400 digits round to infinity, named as not finite
    huge = b"-" + b"9" * 400
    pose = b"[" + b"0, " * 8 + huge + b", 0" * 12 + b"]" if as_list else b'{"dip_T": ' + huge + b"}"
    body = {
        "/fk/batch": b'{"thetas": [' + pose + b"]}",
        "/ik": b'{"targets": {"I_tip": [1, 2, 3]}, "theta": ' + pose + b"}",
    }.get(path, b'{"theta": ' + pose + b"}")
    r = client.post(path, content=body, headers={"content-type": "application/json"})
    err = check_error(r, 422, "not_finite", "dip_T")
    assert err["parameter"] == "dip_T" and err["value"] == "-Infinity"
