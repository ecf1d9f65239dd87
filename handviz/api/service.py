"""The FastAPI application: forward kinematics, meshes and the model's description over HTTP.

The POST handlers read the body themselves and validate it once, straight from the JSON bytes
(pydantic's ``model_validate_json``), then hand the pose to the model's own checks. FastAPI's
declared-body path would parse with the standard ``json`` module and validate the Python objects
again, which for a 10,000-pose batch costs more than the kinematics. The OpenAPI schema still
documents every body (see :func:`_openapi`). Answers are JSON bytes from pydantic-core.
"""

from __future__ import annotations

import gc
import logging
import os
import threading
from collections.abc import Sequence
from contextlib import asynccontextmanager, contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np
import orjson
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, ValidationError
from pydantic_core import to_json
from starlette.background import BackgroundTask
from starlette.responses import Response
from starlette.staticfiles import StaticFiles

from handviz import __version__
from handviz.api import schemas
from handviz.api.errors import (
    ApiError,
    BodyLimitMiddleware,
    JSONCORSMiddleware,
    install_handlers,
    validation_error,
)
from handviz.model import PARAMETERS, HandModel
from handviz.model.geometry import JOINT_NAMES, SEGMENT_NAMES
from handviz.model.mesh import MESH_FORMATS, export_mesh
from handviz.model.parameters import DIP_PER_PIP, PARAMETER_NAMES, prepare_thetas
from handviz.resources import resource_dir

log = logging.getLogger("handviz.api")

#: Most poses in one POST /fk/batch (documented in /docs and GET /model).
DEFAULT_MAX_BATCH = 10_000
#: Room for one JSON number of a pose (sign, 17 digits, exponent, separator), generously.
_BYTES_PER_NUMBER = 32

#: The static files (web_assets/: the checkout's, or a wheel's copy; HANDVIZ_WEB_ASSETS overrides).
WEB_ASSETS = resource_dir("web_assets")

_ERRORS = {
    400: {"model": schemas.ErrorResponse, "description": "the body is not valid JSON"},
    413: {"model": schemas.ErrorResponse, "description": "the body (or batch) is too large"},
    415: {"model": schemas.ErrorResponse, "description": "the body is not application/json"},
    422: {
        "model": schemas.ErrorResponse,
        "description": "a value is out of range, not finite, of the wrong type or unknown",
    },
}
_BINARY = {"schema": {"type": "string", "format": "binary"}}
_REQUEST_MODELS = (schemas.FKRequest, schemas.FKBatchRequest, schemas.MeshRequest)

DESCRIPTION = """\
Forward kinematics of the 21-parameter cylinder-cuboid hand (25 DOF, DIP = 2/3 PIP).

* Units: millimetres and degrees. World frame: right-handed, x right, y up, z towards the camera.
* A pose is `{"theta": {"pip_I": 45, ...}}` (missing names are 0) or `{"theta": [21 numbers]}`
  in the seed's order; see `GET /model` for names, units and ranges.
* Out-of-range values are a 422 naming the parameter, its value and its range, unless
  `"clamp": true`. Every error is JSON: `{"detail": ..., "error": ...}`.
"""

CONVENTIONS = schemas.Conventions(
    frame="right-handed world frame: x right, y up, z towards the camera",
    units={"length": "mm", "angle": "deg"},
    rest_pose=(
        "wrist at the origin, fingers straight along +y, palm facing +z; along +x the fingers "
        "are little, ring, middle, index, thumb (a right hand)"
    ),
    camera_to_world="(x, y, z)_world = (X, -Y, -Z)_camera (OpenCV camera frame, mm)",
    palm_rotation=(
        "Ry(pitch) Rx(yaw) Rz(roll); SciPy Rotation.from_euler('zxy', [roll, yaw, pitch])"
    ),
    dip_per_pip=DIP_PER_PIP,
    parameter_order=list(PARAMETER_NAMES),
)


def _json(content: object, status: int = 200) -> Response:
    return Response(to_json(content), status_code=status, media_type="application/json")


_gc_lock = threading.Lock()
_gc_pausers = 0
_gc_was_enabled = True


@contextmanager
def _gc_paused():
    """No cyclic garbage collection while a large batch is decoded, computed and encoded.

    A 10,000-pose batch makes some 200,000 small lists (in, and out by ``tolist()``); each one
    counts towards the collector's thresholds, so it would walk the whole heap again and again
    (3 to 6 times the batch's own cost, measured). They hold only floats: no cycles to find.
    A counter keeps overlapping batches in threads from turning it back on early.
    """
    global _gc_pausers, _gc_was_enabled
    with _gc_lock:
        if _gc_pausers == 0:
            _gc_was_enabled = gc.isenabled()
            gc.disable()
        _gc_pausers += 1
    try:
        yield
    finally:
        with _gc_lock:
            _gc_pausers -= 1
            if _gc_pausers == 0 and _gc_was_enabled:
                gc.enable()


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


def parse_body(body: bytes, model: type[BaseModel]) -> BaseModel:
    """Validate once, straight from the JSON bytes (no intermediate Python objects)."""
    try:
        return model.model_validate_json(body)
    except ValidationError as exc:
        raise validation_error(exc) from None


async def read_body(request: Request, model: type[BaseModel]) -> BaseModel:
    return parse_body(await read_json_bytes(request, model), model)


def _pose_answer(pose) -> bytes:
    return to_json(
        {
            "theta": dict(zip(PARAMETER_NAMES, pose.theta.tolist(), strict=True)),
            "clamped": pose.clamped,
            "joints": dict(zip(JOINT_NAMES, pose.joint_array.tolist(), strict=True)),
            "frames": dict(zip(SEGMENT_NAMES, pose.frame_array.tolist(), strict=True)),
        }
    )


def _model_description(model: HandModel, max_batch: int, max_body_bytes: int) -> bytes:
    return to_json(
        {
            "parameters": [
                {
                    "name": p.name,
                    "unit": p.unit,
                    "min": p.min,
                    "max": p.max,
                    "meaning": p.meaning,
                    "group": p.group,
                }
                for p in PARAMETERS
            ],
            "joint_names": list(JOINT_NAMES),
            "segment_names": list(SEGMENT_NAMES),
            "geometry": model.geometry.model_dump(mode="json"),
            "primitives": [p.as_dict() for p in model.primitives()],
            "rest_joints": {k: v.tolist() for k, v in model.rest_joints().items()},
            "conventions": CONVENTIONS.model_dump(),
            "limits": {"max_batch": max_batch, "max_body_bytes": max_body_bytes},
        }
    )


class _Models:
    """The default hand, and other hands (a posted geometry or scale), cached by their JSON."""

    def __init__(self, model: HandModel):
        self.default = model
        self._default_json = model.geometry.model_dump_json()
        self._cached = lru_cache(maxsize=32)(self._build)

    def _build(self, geometry_json: str) -> HandModel:
        from handviz.model import HandGeometry

        return HandModel(HandGeometry.model_validate_json(geometry_json))

    def for_request(self, req: schemas._HandOptions) -> HandModel:
        if req.geometry is None and req.scale is None:
            return self.default
        geometry = req.geometry if req.geometry is not None else self.default.geometry
        if req.scale is not None:
            geometry = geometry.scaled(req.scale)  # the schema checked the scale's range
        key = geometry.model_dump_json()
        return self.default if key == self._default_json else self._cached(key)


def _body_doc(model: type[BaseModel]) -> dict:
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": ref}}}}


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
        max_body_bytes = max(1 << 20, max_batch * len(PARAMETERS) * _BYTES_PER_NUMBER + (1 << 16))
    models = _Models(model if model is not None else HandModel())
    model_json = _model_description(models.default, max_batch, max_body_bytes)
    health_json = to_json({"status": "ok", "version": __version__})

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        # Before the first request: load the compiled batch kernel (numba, a fraction of a
        # second), then move everything built so far out of the collector's reach, so that full
        # collections under load walk only what requests allocate.
        models.default.forward_batch(np.zeros((1, len(PARAMETERS))))
        gc.collect()
        gc.freeze()
        yield

    app = FastAPI(
        lifespan=lifespan,
        title="handviz REST service",
        version=__version__,
        description=DESCRIPTION,
        docs_url=None,  # served below from the package's own files (no CDN)
        redoc_url=None,
    )
    app.state.max_batch = max_batch
    app.state.max_body_bytes = max_body_bytes
    install_handlers(app)
    app.add_middleware(BodyLimitMiddleware, max_bytes=max_body_bytes)
    if cors_origins:
        app.add_middleware(
            JSONCORSMiddleware,
            allow_origins=list(cors_origins),
            allow_methods=["GET", "POST"],
            allow_headers=["Content-Type"],
        )

    @app.get("/health", response_model=schemas.HealthResponse, summary="liveness check")
    async def health() -> Response:
        return Response(health_json, media_type="application/json")

    @app.get(
        "/model",
        response_model=schemas.ModelResponse,
        summary="the 21 parameters, joint and segment names, default geometry, conventions",
    )
    async def describe_model() -> Response:
        return Response(model_json, media_type="application/json")

    @app.post(
        "/fk",
        response_model=schemas.FKResponse,
        responses=_ERRORS,
        openapi_extra=_body_doc(schemas.FKRequest),
        summary="forward kinematics of one pose: joint positions and segment frames",
    )
    async def fk(request: Request) -> Response:
        req = await read_body(request, schemas.FKRequest)
        pose = models.for_request(req).forward(req.theta, clamp=req.clamp)
        # about 0.1 ms of numpy: cheaper inline than a hop to the thread pool
        return Response(_pose_answer(pose), media_type="application/json")

    @app.post(
        "/fk/batch",
        response_model=schemas.FKBatchResponse,
        responses={200: {"content": {"application/octet-stream": _BINARY}}, **_ERRORS},
        openapi_extra=_body_doc(schemas.FKBatchRequest),
        summary=f"joint positions of many poses (at most {max_batch} a request)",
        description=(
            f"Up to **{max_batch}** poses a request (413 with the limit above it). The answer "
            "holds the joint names once and the joints as an N x 20 x 3 array (mm). With "
            "`Accept: application/octet-stream` the joints come as raw little-endian float64 "
            "(N x 20 x 3, C order; `numpy.frombuffer(body).reshape(-1, 20, 3)`), the shape in "
            "the `X-Handviz-Shape` header, the clamped names in `X-Handviz-Clamped`."
        ),
    )
    async def fk_batch(request: Request) -> Response:
        body = await read_json_bytes(request, schemas.FKBatchRequest)
        binary = _wants_binary(request.headers.get("accept", ""))
        # tens of ms for a large batch: in the thread pool, so other requests go on meanwhile
        garbage: list = []
        answer, headers = await run_in_threadpool(
            _batch_answer, models, body, max_batch, binary, garbage
        )
        media = "application/octet-stream" if binary else "application/json"
        # freeing the batch's 800,000 Python objects takes ~20 ms: after the answer is sent
        return Response(
            answer, media_type=media, headers=headers, background=BackgroundTask(garbage.clear)
        )

    @app.post(
        "/mesh",
        response_class=Response,
        responses={
            200: {
                "description": "the posed model as a file (GLB by default, OBJ or PLY)",
                "content": {
                    ct: {"schema": {"type": "string", "format": "binary"}}
                    for ct in sorted(set(MESH_FORMATS.values()))
                },
            },
            **_ERRORS,
        },  # fmt: skip
        openapi_extra=_body_doc(schemas.MeshRequest),
        summary="the posed model as a GLB, OBJ or PLY file",
    )
    async def mesh(request: Request) -> Response:
        req = await read_body(request, schemas.MeshRequest)
        hand = models.for_request(req)
        pose = hand.forward(req.theta, clamp=req.clamp)
        data = await run_in_threadpool(_mesh_bytes, hand, pose.theta, req.format)
        headers = {"Content-Disposition": f'attachment; filename="hand.{req.format}"'}
        if pose.clamped:
            headers["X-Handviz-Clamped"] = ",".join(pose.clamped)
        return Response(data, media_type=MESH_FORMATS[req.format], headers=headers)

    _mount_pages(app)
    app.openapi = lambda: _openapi(app)
    return app


def _wants_binary(accept: str) -> bool:
    return "application/octet-stream" in accept and "application/json" not in accept


def _batch_answer(
    models: _Models, body: bytes, max_batch: int, binary: bool = False, garbage: list | None = None
) -> tuple[bytes, dict[str, str]]:
    """The answer's bytes and headers; the large intermediate objects go into ``garbage``."""
    garbage = [] if garbage is None else garbage
    with _gc_paused():
        req = parse_body(body, schemas.FKBatchRequest)
        garbage.append(req)
        if len(req.thetas) > max_batch:
            raise ApiError(
                413,
                "batch_too_large",
                f"{len(req.thetas)} poses is more than the limit of {max_batch} a request",
                limit=max_batch,
            )
        arr, clamped = prepare_thetas(req.thetas, req.clamp)
        joints = models.for_request(req).forward_batch(arr)  # checks again: vectorised, cheap
        if binary:
            headers = {"X-Handviz-Shape": ",".join(map(str, joints.shape))}
            if clamped:
                headers["X-Handviz-Clamped"] = ",".join(clamped)
            return np.ascontiguousarray(joints, dtype="<f8").tobytes(), headers
        answer = {
            "count": len(arr),
            "joint_names": list(JOINT_NAMES),
            "joints": joints,  # orjson writes the array itself: no 600,000 Python floats
            "clamped": clamped,
        }
        return orjson.dumps(answer, option=orjson.OPT_SERIALIZE_NUMPY), {}


def _mesh_bytes(hand: HandModel, theta: np.ndarray, file_type: str) -> bytes:
    mesh = hand.mesh(theta)
    # a valid but huge wrist position (say 1e300 mm) has no 32-bit float for the file to hold
    with np.errstate(over="ignore"):
        representable = np.isfinite(mesh.vertices.astype(np.float32)).all()
    if not representable:
        raise ApiError(
            422,
            "not_representable",
            "the posed mesh has coordinates beyond the 32-bit float range of mesh files "
            f"(largest |coordinate| {np.abs(mesh.vertices).max():.3g} mm); move the wrist "
            "(x, y, z) nearer the origin",
        )
    return export_mesh(mesh, file_type)


def _page(name: str) -> Path:
    return WEB_ASSETS / name


def _mount_pages(app: FastAPI) -> None:
    """The landing page, the offline Swagger UI and their static files."""
    for sub in ("api", "docs"):
        folder = WEB_ASSETS / sub
        if folder.is_dir():
            app.mount(f"/assets/{sub}", StaticFiles(directory=folder), name=f"assets-{sub}")
        else:
            log.warning("static files not found at %s; set HANDVIZ_WEB_ASSETS", folder)

    @app.get("/", include_in_schema=False)
    async def landing(request: Request) -> Response:
        index = _page("api/index.html")
        if not index.is_file():
            raise ApiError(404, "not_found", f"the landing page is missing: {index}")
        return HTMLResponse(index.read_text())

    @app.get("/docs", include_in_schema=False)
    async def docs(request: Request) -> Response:
        root = request.scope.get("root_path", "").rstrip("/")
        return get_swagger_ui_html(
            openapi_url=f"{root}/openapi.json",
            title="handviz REST service - docs",
            swagger_js_url=f"{root}/assets/docs/swagger-ui-bundle.js",
            swagger_css_url=f"{root}/assets/docs/swagger-ui.css",
            swagger_favicon_url=f"{root}/assets/docs/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None, "tryItOutEnabled": True},
        )


def _openapi(app: FastAPI) -> dict:
    """FastAPI's schema plus the request bodies, which the handlers validate themselves."""
    if app.openapi_schema:
        return app.openapi_schema
    schema = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for model in _REQUEST_MODELS:
        js = model.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in js.pop("$defs", {}).items():
            components.setdefault(name, sub)
        components[model.__name__] = js
    app.openapi_schema = schema
    return schema


#: Settings of :func:`app_from_env`, which worker processes use (they cannot share objects).
ENV_CORS_ORIGINS = "HANDVIZ_API_CORS_ORIGINS"
ENV_MAX_BATCH = "HANDVIZ_API_MAX_BATCH"


def app_from_env() -> FastAPI:
    """The app with settings from the environment: origins space-separated, a batch limit."""
    origins = os.environ.get(ENV_CORS_ORIGINS, "").split()
    max_batch = int(os.environ.get(ENV_MAX_BATCH, DEFAULT_MAX_BATCH))
    return create_app(cors_origins=origins, max_batch=max_batch)
