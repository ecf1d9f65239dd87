"""The FastAPI application, composed: middleware, error handlers, the routers, the lifespan.

The routes live in :mod:`handviz.api.routes` (one ``APIRouter`` a module) and
:mod:`handviz.api.pages`; what they need of their app (the hands, the limits) comes by dependency
from ``app.state`` (:mod:`handviz.api.state`). Adding a route module is adding its router to
:data:`ROUTERS`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from contextlib import asynccontextmanager

import numpy as np
from fastapi import FastAPI

from handviz import __version__
from handviz.api import pages, schemas
from handviz.api.errors import BodyLimitMiddleware, JSONCORSMiddleware, install_handlers
from handviz.api.gc_control import freeze_heap
from handviz.api.openapi import install_openapi
from handviz.api.routes import fk, ik, mesh, model
from handviz.api.state import install_state
from handviz.model import HandModel
from handviz.model.hand import SIDES
from handviz.model.ik import solve_ik
from handviz.model.parameters import N_PARAMETERS

#: Most poses in one POST /fk/batch (documented in /docs and GET /model).
DEFAULT_MAX_BATCH = 10_000
#: Room for one JSON number of a pose (sign, 17 digits, exponent, separator), generously.
_BYTES_PER_NUMBER = 32

#: The routers of the service, in the order they are matched (and listed in /docs): /fk first,
#: the busiest route (each router passed over costs ~10 us a request, measured).
ROUTERS = (fk.router, ik.router, mesh.router, model.router, pages.router)

DESCRIPTION = """\
Forward and inverse kinematics of the 21-parameter cylinder-cuboid hand (25 DOF, DIP = 2/3 PIP).

* Units: millimetres and degrees. World frame: right-handed, x right, y up, z towards the camera.
* A pose is `{"theta": {"pip_I": 45, ...}}` (missing names are 0), `{"theta": [21 numbers]}`
  in the seed's order, or a preset's name, `{"theta": "fist"}`; see `GET /model` for names,
  units, ranges and the presets. `POST /fk/batch` takes any of them, mixed.
* `POST /ik` finds the pose whose joints reach given positions.
* `"side": "left"` (and `GET /model?side=left`) poses a left hand: the mirror image of the right
  hand in the same pose, with the same parameters, names and ranges.
* Out-of-range values are a 422 naming the parameter, its value and its range, unless
  `"clamp": true`. Every error is JSON: `{"detail": ..., "error": ...}`.
"""


@asynccontextmanager
async def lifespan(app: FastAPI):
    # Before the first request: load the compiled kernels (numba: a fraction of a second for the
    # batch's, seconds for the solver's; compiled once after an install, a minute or so), build
    # the solver's constants of either side of the hand, then freeze the heap built so far out
    # of the collector's reach.
    hands = app.state.hands
    hands.default.forward_batch(np.zeros((1, N_PARAMETERS)))
    for side in SIDES:
        hand = hands.for_side(side)
        solve_ik(hand, {"I_tip": hand.forward({"pip_I": 30}).joints["I_tip"]}, {})
    freeze_heap()
    yield


def create_app(
    model: HandModel | None = None,
    *,
    cors_origins: Sequence[str] = (),
    max_batch: int = DEFAULT_MAX_BATCH,
    max_body_bytes: int | None = None,
) -> FastAPI:
    """The REST service for one hand model (default: the built-in hand).

    ``cors_origins`` are the web origins allowed to call it from a browser (none by default);
    ``max_batch`` the most poses in one POST /fk/batch (413 above it); ``max_body_bytes`` the
    largest request body (default: enough for a full batch, at least 1 MiB).
    """
    if max_batch < 1:
        raise ValueError(f"max_batch must be at least 1, got {max_batch}")
    if max_body_bytes is None:
        max_body_bytes = max(1 << 20, max_batch * N_PARAMETERS * _BYTES_PER_NUMBER + (1 << 16))
    limits = schemas.Limits(max_batch=max_batch, max_body_bytes=max_body_bytes)

    app = FastAPI(
        lifespan=lifespan,
        title="handviz REST service",
        version=__version__,
        description=DESCRIPTION,
        docs_url=None,  # served by pages.router from the package's own files (no CDN)
        redoc_url=None,
    )
    install_state(app, model if model is not None else HandModel(), limits)
    install_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=max_body_bytes)
    if cors_origins:
        app.add_middleware(
            JSONCORSMiddleware,
            allow_origins=list(cors_origins),
            allow_methods=["GET", "POST"],
            allow_headers=["Content-Type"],
        )
    for router in ROUTERS:
        app.include_router(router)
    install_openapi(app)
    return app


#: Settings of :func:`app_from_env`, which worker processes use (they cannot share objects).
ENV_CORS_ORIGINS = "HANDVIZ_API_CORS_ORIGINS"
ENV_MAX_BATCH = "HANDVIZ_API_MAX_BATCH"


def app_from_env() -> FastAPI:
    """The app with settings from the environment: origins space-separated, a batch limit."""
    origins = os.environ.get(ENV_CORS_ORIGINS, "").split()
    max_batch = int(os.environ.get(ENV_MAX_BATCH, DEFAULT_MAX_BATCH))
    return create_app(cors_origins=origins, max_batch=max_batch)
