"""A real uvicorn server in a thread: free ports, a busy port, clean stop, concurrent clients."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np
import pytest

from handviz.api import create_app
from handviz.api.server import PortInUseError, start_in_thread
from handviz.model import JOINT_NAMES, PARAMETER_NAMES
from tests.conftest import random_poses


def test_port_zero_gives_a_real_port_and_url(live_server):
    assert live_server.port > 0 and live_server.host == "127.0.0.1"
    assert live_server.url == f"http://127.0.0.1:{live_server.port}"
    # start_in_thread returned only once it accepts connections: no retry loop needed
    r = httpx.get(live_server.url + "/health", timeout=5)
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_busy_port_is_a_clear_error_naming_it():
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    port = holder.getsockname()[1]
    try:
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is already in use"):
            start_in_thread(create_app(), port=port)
    finally:
        holder.close()


def test_stop_shuts_down_and_frees_the_port():
    handle = start_in_thread(create_app(), port=0)
    port = handle.port
    assert httpx.get(handle.url + "/health", timeout=5).status_code == 200
    handle.stop()
    assert not handle.running
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://127.0.0.1:{port}/health", timeout=2)
    # the same port can be served again at once
    again = start_in_thread(create_app(), port=port)
    try:
        assert again.port == port
        assert httpx.get(again.url + "/health", timeout=5).status_code == 200
    finally:
        again.stop()


def test_ipv6_loopback_where_available():
    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    try:
        handle = start_in_thread(create_app(), host="::1", port=0)
    except OSError as exc:
        pytest.skip(f"no IPv6 loopback here: {exc}")
    with handle:
        assert handle.url == f"http://[::1]:{handle.port}"
        assert httpx.get(handle.url + "/health", timeout=5).status_code == 200


def test_concurrent_threads_get_their_own_answers(live_server, model):
    poses = random_poses(160, 77)

    limits = httpx.Limits(max_connections=16)
    client = httpx.Client(base_url=live_server.url, timeout=20, limits=limits)

    def one(i: int) -> tuple[int, np.ndarray]:
        values = poses[i].tolist()
        shape = values if i % 2 else dict(zip(PARAMETER_NAMES, values, strict=True))
        r = client.post("/fk", json={"theta": shape})
        r.raise_for_status()
        return i, np.array([r.json()["joints"][n] for n in JOINT_NAMES])

    with client, ThreadPoolExecutor(16) as pool:
        results = list(pool.map(one, range(len(poses))))
    expected = model.forward_batch(poses)
    for i, joints in results:
        np.testing.assert_allclose(joints, expected[i], rtol=0, atol=1e-9)


def test_many_async_clients_mixing_endpoints(live_server, model):
    poses = random_poses(120, 78)

    async def run() -> list:
        limits = httpx.Limits(max_connections=32)
        async with httpx.AsyncClient(base_url=live_server.url, timeout=30, limits=limits) as c:

            async def single(i):
                r = await c.post("/fk", json={"theta": poses[i].tolist()})
                return "fk", i, r

            async def batch(k):
                r = await c.post("/fk/batch", json={"thetas": poses[k : k + 40].tolist()})
                return "batch", k, r

            async def bad(i):
                r = await c.post("/fk", json={"theta": {"pip_I": 500 + i}})
                return "bad", i, r

            jobs = [single(i) for i in range(len(poses))]
            jobs += [batch(k) for k in (0, 40, 80)] + [bad(i) for i in range(20)]
            return await asyncio.gather(*jobs)

    expected = model.forward_batch(poses)
    for kind, i, r in asyncio.run(run()):
        if kind == "bad":
            assert r.status_code == 422 and r.json()["value"] == 500 + i
            continue
        assert r.status_code == 200, r.text
        if kind == "fk":
            got = np.array([r.json()["joints"][n] for n in JOINT_NAMES])
            np.testing.assert_allclose(got, expected[i], rtol=0, atol=1e-9)
        else:
            np.testing.assert_allclose(r.json()["joints"], expected[i : i + 40], atol=1e-9)


def test_an_app_that_fails_to_start_is_an_error_not_a_hang():
    from contextlib import asynccontextmanager

    from fastapi import FastAPI

    @asynccontextmanager
    async def broken(app):
        raise RuntimeError("no model file")
        yield

    with pytest.raises(RuntimeError, match="failed"):
        start_in_thread(FastAPI(lifespan=broken), port=0)


def test_startup_loads_the_kernels_and_freezes_the_heap_before_any_request():
    probe = (
        "import gc, sys\n"
        "from handviz.api import create_app\n"
        "from handviz.api.server import start_in_thread\n"
        "kernels = ('handviz.model.fk_kernels', 'handviz.model.ik_kernels')\n"
        "assert not any(k in sys.modules for k in kernels)\n"
        "handle = start_in_thread(create_app(), port=0)\n"
        "print(*(k in sys.modules for k in kernels), gc.get_freeze_count() > 0)\n"
        "handle.stop()\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True", "True"]
