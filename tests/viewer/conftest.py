"""A viewer on a free loopback port per test, stopped afterwards (it plays with no tab open:
these tests drive it without a browser)."""

from __future__ import annotations

import pytest

from handviz.viewer.app import ViewerApp
from tests.conftest import free_port


@pytest.fixture
def make_app(tmp_path):
    apps = []

    def make(backends, **kw) -> ViewerApp:
        kw.setdefault("demo_dir", tmp_path / "no-demo-data")
        kw.setdefault("idle_without_tabs", False)
        app = ViewerApp(backends=backends, host="127.0.0.1", port=free_port(), **kw)
        apps.append(app)
        return app

    yield make
    for app in apps:
        app.stop()
