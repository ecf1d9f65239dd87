"""Fixtures of the REST service tests: the app in-process, and real uvicorn on a free port."""

from __future__ import annotations

import warnings

import httpx
import pytest

# starlette's TestClient still works on httpx; its notice about httpx2 is not ours to act on
warnings.filterwarnings("ignore", message=".*httpx.*starlette.testclient.*")

from fastapi.testclient import TestClient  # noqa: E402

from handviz.api import create_app  # noqa: E402
from handviz.api.server import start_in_thread  # noqa: E402


@pytest.fixture(scope="session")
def app():
    return create_app()


@pytest.fixture(scope="session")
def client(app):
    # raise_server_exceptions: an unexpected exception fails the test instead of becoming a 500
    with TestClient(app, raise_server_exceptions=True) as c:
        yield c


@pytest.fixture(scope="session")
def live_server(app):
    """The default app served by uvicorn from a thread on a free loopback port."""
    handle = start_in_thread(app, host="127.0.0.1", port=0)
    yield handle
    handle.stop()


@pytest.fixture()
def http(live_server):
    with httpx.Client(base_url=live_server.url, timeout=10) as c:
        yield c
