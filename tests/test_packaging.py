"""A built wheel carries the pages and the demo recordings, and finds them once installed."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from handviz import resources

REPO = Path(__file__).resolve().parents[1]


def test_an_installed_copy_is_used_when_there_is_no_checkout(tmp_path, monkeypatch):
    prefix = tmp_path / "prefix"
    (prefix / "share" / "handviz" / "web_assets").mkdir(parents=True)
    monkeypatch.setattr(resources, "__file__", str(tmp_path / "site" / "handviz" / "resources.py"))
    monkeypatch.setattr(sys, "prefix", str(prefix))
    monkeypatch.delenv("HANDVIZ_WEB_ASSETS", raising=False)
    assert resources.resource_dir("web_assets") == prefix / "share" / "handviz" / "web_assets"
    # nothing installed either: the checkout's path, so an error names where it looked
    assert resources.resource_dir("demo_data") == tmp_path / "site" / "demo_data"
    monkeypatch.setenv("HANDVIZ_DEMO_DATA", str(tmp_path / "mine"))
    assert resources.resource_dir("demo_data") == tmp_path / "mine"


@pytest.mark.slow
def test_the_wheel_serves_its_docs_and_lists_its_demos(tmp_path):
    # built from a copy: setuptools writes build/ into the source tree
    source = tmp_path / "source"
    junk = (".git", ".venv", "build", "*.egg-info", "__pycache__", ".*_cache", ".hypothesis")
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(*junk))
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(source)],
        check=True,
        timeout=600,
    )
    (wheel,) = wheels.glob("handviz-*.whl")
    env_dir = tmp_path / "env"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    # the dependencies come from this interpreter's site-packages, listed after the new venv's
    # own (a plain path: its .pth files, among them this checkout's editable install, stay unread)
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    Path(site, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [python, "-m", "pip", "install", "--no-deps", "-q", str(wheel)], check=True, timeout=300
    )
    probe = (
        "import handviz, sys\n"
        "from fastapi.testclient import TestClient\n"
        "from handviz.api.service import create_app\n"
        "from handviz.viewer.feeds import demo_recordings\n"
        "assert handviz.__file__.startswith(sys.prefix), handviz.__file__\n"
        "client = TestClient(create_app())\n"
        "assert client.get('/docs').status_code == 200\n"
        "css = client.get('/assets/docs/swagger-ui.css')\n"
        "assert css.status_code == 200 and len(css.content) > 10000, css.status_code\n"
        "assert client.get('/').status_code == 200\n"
        "print(len(demo_recordings()))\n"
    )
    out = subprocess.run(
        [python, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) == len(list((REPO / "demo_data").glob("*.npz")))
