"""Every bad request becomes a 4xx with a JSON body that names the problem.

The body is :class:`handviz.api.schemas.ErrorResponse`: ``detail`` in words, ``error`` a stable
code, and for a pose value the parameter, its value and its range. Values that JSON cannot carry
(NaN, infinities) are sent as strings.
"""

from __future__ import annotations

import logging
import math

from pydantic import ValidationError
from pydantic_core import to_json
from starlette.exceptions import HTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.requests import Request
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from handviz.model.ik import IKError
from handviz.model.parameters import INDEX, PARAMETERS, ParameterError

log = logging.getLogger("handviz.api")


class ApiError(Exception):
    """A request the service refuses: HTTP status, stable code, message, extra JSON fields."""

    def __init__(self, status: int, error: str, detail: str, **extra: object):
        super().__init__(detail)
        self.status = status
        self.error = error
        self.detail = detail
        self.extra = extra


_MAX_DETAIL = 2000


def json_error(status: int, error: str, detail: str, **extra: object) -> Response:
    if len(detail) > _MAX_DETAIL:  # e.g. 50,000 unknown names: say it, don't echo them all
        detail = detail[:_MAX_DETAIL] + f"... ({len(detail) - _MAX_DETAIL} more characters)"
    body = {"detail": detail, "error": error, **{k: v for k, v in extra.items() if v is not None}}
    return Response(to_json(body), status_code=status, media_type="application/json")


def _json_number(value: object) -> float | str | None:
    if isinstance(value, str):
        return value[:100]
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None if value is None else repr(value)[:100]
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return value


def parameter_error(exc: ParameterError) -> Response:
    """422 naming the parameter, its value and its range (from handviz.model.parameters)."""
    name, value = exc.parameter, exc.value
    if name is None:
        return json_error(422, "invalid_pose", str(exc))
    if name not in INDEX:
        return json_error(422, "unknown_parameter", str(exc), parameter=name)
    p = PARAMETERS[INDEX[name]]
    if isinstance(value, bool) or not isinstance(value, int | float):
        code = "not_a_number"
    elif not math.isfinite(value):
        code = "not_finite"
    else:
        code = "out_of_range"
    return json_error(
        422,
        code,
        str(exc),
        parameter=name,
        value=_json_number(value),
        range=[p.min, p.max],
        unit=p.unit,
    )


def _loc_text(loc: tuple) -> str:
    return ".".join(str(part) for part in loc) or "body"


#: Error types raised by our own schema validators (:mod:`handviz.api.schemas`) that are also the
#: answer's stable code; the fields of their context that the answer carries.
_OWN_CODES = {
    "unknown_preset",
    "invalid_side",
    "no_targets",
    "invalid_target",
    "unknown_joint",
    "not_a_number",
    "not_finite",
    "invalid_free",
    "unknown_parameter",
    "invalid_weight",
}
_CONTEXT_FIELDS = ("joint", "parameter")


def _short(text: str) -> str:
    return text if len(text) <= _MAX_DETAIL // 4 else text[: _MAX_DETAIL // 4] + "..."


def validation_error(exc: ValidationError) -> ApiError:
    """A pydantic error as 400 (not JSON at all) or 422 (JSON of the wrong shape, or one of
    :data:`_OWN_CODES`, e.g. an unknown preset)."""
    items = exc.errors(include_url=False, include_input=False)
    if any(e["type"] == "json_invalid" for e in items):
        msg = next(e["msg"] for e in items if e["type"] == "json_invalid")
        return ApiError(400, "invalid_json", f"the body is not valid JSON: {msg}")
    errors = [
        {"loc": [str(p) if not isinstance(p, int) else p for p in e["loc"]],
         "msg": _short(e["msg"]), "type": e["type"]}
        for e in items[:20]
    ]  # fmt: skip
    words = "; ".join(f"{_loc_text(e['loc'])}: {e['msg']}" for e in items[:3])
    more = f" (and {len(items) - 3} more)" if len(items) > 3 else ""
    first = items[0]
    if first["type"] not in _OWN_CODES:
        return ApiError(422, "invalid_request", f"{words}{more}", errors=errors)
    context = first.get("ctx", {})
    named = {k: str(context[k]) for k in _CONTEXT_FIELDS if k in context}
    return ApiError(422, first["type"], f"{words}{more}", errors=errors, **named)


_STATUS_CODES = {404: "not_found", 405: "method_not_allowed"}


def install_handlers(app) -> None:
    """JSON bodies for our errors, the model's (poses, targets), Starlette's (404, 405) and
    anything unforeseen."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> Response:
        return json_error(exc.status, exc.error, exc.detail, **exc.extra)

    @app.exception_handler(ParameterError)
    async def _parameter_error(request: Request, exc: ParameterError) -> Response:
        return parameter_error(exc)

    @app.exception_handler(IKError)
    async def _ik_error(request: Request, exc: IKError) -> Response:
        # the solver's own check of what the schema let through (its words, the joint named)
        return json_error(422, "invalid_target", str(exc), joint=exc.joint)

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException) -> Response:
        code = _STATUS_CODES.get(exc.status_code, "http_error")
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 404:
            detail = f"no such resource: {request.url.path} (see /docs)"
        response = json_error(exc.status_code, code, detail)
        if exc.headers:
            response.headers.update(exc.headers)
        return response

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> Response:
        # a bug, not bad input: log it; the client still gets JSON, never a bare page
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return json_error(500, "internal_error", f"internal error: {type(exc).__name__}")


class _BodyTooLarge(Exception):
    pass


class BodyLimitMiddleware:
    """413 with a JSON body for a request body over ``max_bytes`` (declared or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    def _too_large(self) -> Response:
        return json_error(
            413,
            "too_large",
            f"the request body is larger than the limit of {self.max_bytes} bytes",
            limit=self.max_bytes,
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for key, value in scope["headers"]:
            # refuse a declared oversize body before reading any of it
            if key == b"content-length" and value.isdigit() and int(value) > self.max_bytes:
                await self._too_large()(scope, receive, send)
                return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise _BodyTooLarge
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except _BodyTooLarge:
            if started:
                raise
            await self._too_large()(scope, receive, send)


class JSONCORSMiddleware(CORSMiddleware):
    """Starlette's CORS middleware, with its refusals of a preflight as JSON like every error."""

    def preflight_response(self, request_headers) -> Response:
        response = super().preflight_response(request_headers)
        if response.status_code < 400:
            return response
        refused = json_error(
            response.status_code,
            "cors_refused",
            f"{response.body.decode()}: origin {request_headers.get('origin')!r} may not call "
            "this service from a browser (the server's --cors-origin setting)",
        )
        for key, value in response.headers.items():
            if key not in ("content-type", "content-length"):
                refused.headers[key] = value
        return refused
