"""The viewer's optional dependencies (depth input, fitting, REST), each injectable.

The viewer uses three other capabilities of the package. Each is found at run time and held in
a :class:`Backends` object, so a build without one still serves the model (the panel says what
is missing), and tests can inject stand-ins. ``discover()`` imports what is installed.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Backends:
    """Callables of the other capabilities; ``None`` where that capability is not available."""

    # depth input: open_recording(path) -> Recording, open_source(name) -> FrameSource,
    # segment_hand(frame) -> HandSegment
    open_recording: Callable[[str], Any] | None = None
    open_source: Callable[[str], Any] | None = None
    segment_hand: Callable[[Any], Any] | None = None
    # fitting: fit_frame(points, model, depth=None, init=None) -> FitResult; Tracker(model)
    fit_frame: Callable[..., Any] | None = None
    tracker_factory: Callable[[Any], Any] | None = None
    #: run fits in a process of their own with handviz.fitting (True for the real backend;
    #: injected stand-ins run in the worker thread)
    fit_in_process: bool = False
    # REST: create_app(model=None, cors_origins=()) -> FastAPI; start_in_thread(app, host, port)
    create_api_app: Callable[..., Any] | None = None
    start_api: Callable[..., Any] | None = None
    #: why each missing capability is missing, by name ("depth", "fitting", "api")
    missing: dict[str, str] = field(default_factory=dict)

    @property
    def has_depth(self) -> bool:
        return self.open_recording is not None

    @property
    def has_fitting(self) -> bool:
        return self.fit_frame is not None

    @property
    def has_api(self) -> bool:
        return self.create_api_app is not None and self.start_api is not None

    def why_missing(self, name: str) -> str:
        return self.missing.get(name, f"{name} is not available in this build")


def _import(module: str) -> tuple[Any | None, str | None]:
    try:
        return importlib.import_module(module), None
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        if missing and missing.startswith("handviz"):
            return None, f"{module} is not part of this build yet"
        return None, f"{module} needs a package that is not installed ({exc})"


def discover() -> Backends:
    """The capabilities installed alongside the viewer."""
    b = Backends()
    recordings, why = _import("handviz.depth.recordings")
    if recordings is not None:
        b.open_recording = recordings.open_recording
        sources, _ = _import("handviz.depth.sources")
        if sources is not None:
            b.open_source = getattr(sources, "open_source", None)
        segmentation, _ = _import("handviz.depth.segmentation")
        if segmentation is not None:
            b.segment_hand = getattr(segmentation, "segment_hand", None)
    else:
        b.missing["depth"] = f"depth input: {why}"
    fitting, why = _import("handviz.fitting")
    if fitting is not None:
        b.fit_frame = fitting.fit_frame
        b.tracker_factory = getattr(fitting, "Tracker", None)
        b.fit_in_process = True
    else:
        b.missing["fitting"] = f"fitting: {why}"
    api, why = _import("handviz.api")
    server, why2 = _import("handviz.api.server") if api is not None else (None, why)
    if api is not None and server is not None:
        b.create_api_app = api.create_app
        b.start_api = server.start_in_thread
    else:
        b.missing["api"] = f"REST service: {why or why2}"
    return b
