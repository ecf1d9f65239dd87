"""Where the files beside the code live: ``web_assets/`` (pages) and ``demo_data/`` (recordings).

In a source checkout or an editable install they sit at the repository's top level; a built
wheel installs them under ``<prefix>/share/handviz/`` (``[tool.setuptools.data-files]`` in
pyproject.toml). ``HANDVIZ_WEB_ASSETS`` and ``HANDVIZ_DEMO_DATA`` point elsewhere.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_ENV = {"web_assets": "HANDVIZ_WEB_ASSETS", "demo_data": "HANDVIZ_DEMO_DATA"}


def resource_dir(name: str) -> Path:
    """The folder ``name`` (``web_assets`` or ``demo_data``); the checkout's path if none exists."""
    override = os.environ.get(_ENV[name])
    if override:
        return Path(override)
    checkout = Path(__file__).resolve().parents[1] / name
    installed = Path(sys.prefix) / "share" / "handviz" / name
    if not checkout.is_dir() and installed.is_dir():
        return installed
    return checkout
