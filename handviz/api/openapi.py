"""The OpenAPI schema: FastAPI's, plus the request bodies the handlers validate themselves and the
app's limits in the operations' words.

A route documents its body with ``openapi_extra=json_body(Model)``; its summary and description
may say ``$max_batch`` or ``$max_body_bytes``, which become the app's own limits.
"""

from __future__ import annotations

from string import Template

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from handviz.api import schemas

#: The error answers every POST route may give.
ERRORS = {
    400: {"model": schemas.ErrorResponse, "description": "the body is not valid JSON"},
    413: {"model": schemas.ErrorResponse, "description": "the body (or batch) is too large"},
    415: {"model": schemas.ErrorResponse, "description": "the body is not application/json"},
    422: {
        "model": schemas.ErrorResponse,
        "description": "a value is out of range, not finite, of the wrong type or unknown",
    },
}
BINARY = {"schema": {"type": "string", "format": "binary"}}

_REF = "#/components/schemas/{model}"
# the body models named by json_body, by name: their schemas go into the components
_BODIES: dict[str, type[BaseModel]] = {}


def json_body(model: type[BaseModel]) -> dict:
    """``openapi_extra`` of a route that reads a JSON body of this model itself."""
    _BODIES[model.__name__] = model
    ref = {"$ref": _REF.format(model=model.__name__)}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": ref}}}}


def install_openapi(app: FastAPI) -> None:
    """Serve :func:`build_schema` at /openapi.json (built once, on first use)."""
    app.openapi = lambda: build_schema(app)


def build_schema(app: FastAPI) -> dict:
    if app.openapi_schema:
        return app.openapi_schema
    schema = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    limits = app.state.limits.model_dump()
    for operations in schema.get("paths", {}).values():
        for op in operations.values():
            for key in ("summary", "description"):
                if key in op:
                    op[key] = Template(op[key]).safe_substitute(limits)
            body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
            name = body.get("schema", {}).get("$ref", "").rsplit("/", 1)[-1]
            if name in _BODIES:
                _add_model(components, _BODIES[name])
    app.openapi_schema = schema
    return schema


def _add_model(components: dict, model: type[BaseModel]) -> None:
    js = model.model_json_schema(ref_template=_REF)
    for name, sub in js.pop("$defs", {}).items():
        components.setdefault(name, sub)
    components[model.__name__] = js
