"""The REST service: forward and inverse kinematics of the hand model over HTTP (FastAPI, uvicorn).

``create_app(model, cors_origins=..., max_batch=...)`` builds the ASGI app; ``handviz.api:app`` is
a default one, made on first use, so ``uvicorn handviz.api:app`` works. ``server.start_in_thread``
runs it beside another program (the viewer).
"""

from __future__ import annotations

from handviz.api.service import DEFAULT_MAX_BATCH, create_app

__all__ = ["DEFAULT_MAX_BATCH", "app", "create_app"]

_default_app = None


def __getattr__(name: str):
    # `app` is built lazily: importing handviz.api (e.g. for start_in_thread) stays cheap
    global _default_app
    if name == "app":
        if _default_app is None:
            _default_app = create_app()
        return _default_app
    raise AttributeError(f"module 'handviz.api' has no attribute {name!r}")
