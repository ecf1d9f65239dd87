"""What the routes take from their app (FastAPI dependencies on ``app.state``): the hands and the
limits. The routers are module-level and shared by every app; each app keeps its own state."""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

from fastapi import Depends, FastAPI
from starlette.requests import Request

from handviz.api import schemas
from handviz.model import HandGeometry, HandModel
from handviz.model.hand import SIDES, Side


class HandCache:
    """The default hand on either side, and other hands (a posted geometry or scale), cached by
    their JSON and side: each hand is built once (its kinematic constants, and the solver's)."""

    def __init__(self, model: HandModel):
        self.default = model
        self._sides = {side: model.with_side(side) for side in SIDES}
        self._default_json = model.geometry.model_dump_json()
        self._cached = lru_cache(maxsize=32)(self._build)

    @staticmethod
    def _build(geometry_json: str, side: Side) -> HandModel:
        return HandModel(HandGeometry.model_validate_json(geometry_json), side)

    def for_side(self, side: Side | None) -> HandModel:
        """The default hand on ``side`` (None: the default hand's own)."""
        return self.default if side is None else self._sides[side]

    def for_request(self, req: schemas.HandOptions) -> HandModel:
        """The hand a request asks for (its ``geometry``, ``scale`` and ``side``; default: the
        app's)."""
        if req.geometry is None and req.scale is None:
            return self.for_side(req.side)
        geometry = req.geometry if req.geometry is not None else self.default.geometry
        if req.scale is not None:
            geometry = geometry.scaled(req.scale)  # the schema checked the scale's range
        key = geometry.model_dump_json()
        if key == self._default_json:
            return self.for_side(req.side)
        return self._cached(key, req.side or self.default.side)


def install_state(app: FastAPI, model: HandModel, limits: schemas.Limits) -> None:
    app.state.hands = HandCache(model)
    app.state.limits = limits


# async: FastAPI would run a plain function in its thread pool, a hop per request
async def _hands(request: Request) -> HandCache:
    return request.app.state.hands


async def _limits(request: Request) -> schemas.Limits:
    return request.app.state.limits


#: A route's parameter for the app's hands: ``async def fk(request, hands: Hands)``.
Hands = Annotated[HandCache, Depends(_hands)]
#: A route's parameter for the app's limits (batch size, body size).
AppLimits = Annotated[schemas.Limits, Depends(_limits)]
