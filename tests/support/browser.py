"""Headless Chromium through Playwright, as the browser tests, benchmarks and screenshots use it.

Debian's Chromium (/usr/bin/chromium; Playwright's own browser download does not work here),
with the flags that keep it off the network and quiet on a machine with no GPU.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@contextmanager
def chromium(playwright, viewport: dict, **options) -> Iterator:
    """A persistent Chromium context on a fresh profile; closed, and the profile removed, on exit.

    ``playwright`` is the object ``sync_playwright()`` yields; ``options`` go to
    ``launch_persistent_context`` (e.g. ``accept_downloads=True``).
    """
    profile = tempfile.mkdtemp(prefix="handviz-chromium-")
    try:
        context = playwright.chromium.launch_persistent_context(
            profile,
            executable_path=str(CHROMIUM),
            headless=True,
            args=CHROMIUM_ARGS,
            viewport=viewport,
            **options,
        )
        try:
            yield context
        finally:
            context.close()  # returns once Chromium has exited: nothing writes the profile after
    finally:
        shutil.rmtree(profile, ignore_errors=True)
