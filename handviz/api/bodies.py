"""Request bodies read by the handlers themselves and validated once, straight from the JSON bytes.

FastAPI's declared-body path would parse with the standard ``json`` module and validate the Python
objects again, which for a 10,000-pose batch costs more than the kinematics. The OpenAPI schema
still documents every body (:func:`handviz.api.openapi.json_body`).
"""

from __future__ import annotations

from typing import TypeVar

from pydantic import BaseModel, ValidationError
from starlette.requests import Request

from handviz.api.errors import ApiError, validation_error

Body = TypeVar("Body", bound=BaseModel)


def _is_json(content_type: str) -> bool:
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (
        media.startswith("application/") and media.endswith("+json")
    )


async def read_json_bytes(request: Request, model: type[BaseModel]) -> bytes:
    """The raw body of a JSON request, or an ApiError (wrong content type, no body)."""
    content_type = request.headers.get("content-type")
    if content_type and not _is_json(content_type):
        raise ApiError(
            415, "unsupported_media_type", f"send the body as application/json, not {content_type}"
        )
    body = await request.body()
    if not body.strip():
        raise ApiError(422, "empty_body", f"the request needs a JSON body ({model.__name__})")
    return body


def parse_body(body: bytes, model: type[Body]) -> Body:
    """Validate once, straight from the JSON bytes (no intermediate Python objects)."""
    try:
        return model.model_validate_json(body)
    except ValidationError as exc:
        raise validation_error(exc) from None


async def read_body(request: Request, model: type[Body]) -> Body:
    return parse_body(await read_json_bytes(request, model), model)
