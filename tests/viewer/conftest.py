"""A viewer on a free loopback port per test, stopped afterwards."""

from __future__ import annotations

import socket
import time

import pytest

from handviz.viewer.app import ViewerApp


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred, timeout: float = 10.0, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


@pytest.fixture
def make_app(tmp_path):
    apps = []

    def make(backends, **kw) -> ViewerApp:
        kw.setdefault("demo_dir", tmp_path / "no-demo-data")
        app = ViewerApp(backends=backends, host="127.0.0.1", port=free_port(), **kw)
        apps.append(app)
        return app

    yield make
    for app in apps:
        app.stop()
