"""A viewer on a free loopback port per test, stopped afterwards."""

from __future__ import annotations

import pytest

from handviz.viewer.app import ViewerApp
from tests.conftest import free_port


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
