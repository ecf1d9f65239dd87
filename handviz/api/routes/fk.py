"""POST /fk (one pose: joints and frames) and POST /fk/batch (many poses: joints)."""

from __future__ import annotations

import numpy as np
import orjson
from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError
from pydantic_core import to_json
from starlette.background import BackgroundTask
from starlette.requests import Request
from starlette.responses import Response

from handviz.api import schemas
from handviz.api.bodies import parse_body, read_body, read_json_bytes
from handviz.api.errors import ApiError
from handviz.api.gc_control import gc_paused
from handviz.api.openapi import BINARY, ERRORS, json_body
from handviz.api.state import AppLimits, HandCache, Hands
from handviz.model.geometry import JOINT_NAMES, SEGMENT_NAMES
from handviz.model.parameters import (
    N_PARAMETERS,
    PARAMETER_NAMES,
    ParameterError,
    as_theta_array,
    prepare_thetas,
)

router = APIRouter()


def _pose_answer(pose) -> bytes:
    return to_json(
        {
            "theta": dict(zip(PARAMETER_NAMES, pose.theta.tolist(), strict=True)),
            "clamped": pose.clamped,
            "joints": dict(zip(JOINT_NAMES, pose.joint_array.tolist(), strict=True)),
            "frames": dict(zip(SEGMENT_NAMES, pose.frame_array.tolist(), strict=True)),
        }
    )


@router.post(
    "/fk",
    response_model=schemas.FKResponse,
    responses=ERRORS,
    openapi_extra=json_body(schemas.FKRequest),
    summary="forward kinematics of one pose: joint positions and segment frames",
)
async def fk(request: Request, hands: Hands) -> Response:
    req = await read_body(request, schemas.FKRequest)
    pose = hands.for_request(req).forward(req.theta, clamp=req.clamp)
    # about 0.1 ms of numpy: cheaper inline than a hop to the thread pool
    return Response(_pose_answer(pose), media_type="application/json")


@router.post(
    "/fk/batch",
    response_model=schemas.FKBatchResponse,
    responses={200: {"content": {"application/octet-stream": BINARY}}, **ERRORS},
    openapi_extra=json_body(schemas.FKBatchRequest),
    summary="joint positions of many poses (at most $max_batch a request)",
    description=(
        "Up to **$max_batch** poses a request (413 with the limit above it), each 21 numbers, "
        "an object {name: value} or a preset's name, mixed freely; an error names the pose by "
        "its index. Lists of 21 numbers take the fast path. The answer "
        "holds the joint names once and the joints as an N x 20 x 3 array (mm). With "
        "`Accept: application/octet-stream` the joints come as raw little-endian float64 "
        "(N x 20 x 3, C order; `numpy.frombuffer(body).reshape(-1, 20, 3)`), the shape in "
        "the `X-Handviz-Shape` header, the clamped names in `X-Handviz-Clamped`."
    ),
)
async def fk_batch(request: Request, hands: Hands, limits: AppLimits) -> Response:
    body = await read_json_bytes(request, schemas.FKBatchRequest)
    binary = _wants_binary(request.headers.get("accept", ""))
    # tens of ms for a large batch: in the thread pool, so other requests go on meanwhile
    garbage: list = []
    answer, headers = await run_in_threadpool(
        batch_answer, hands, body, limits.max_batch, binary, garbage
    )
    media = "application/octet-stream" if binary else "application/json"
    # freeing the batch's 800,000 Python objects takes ~20 ms: after the answer is sent
    return Response(
        answer, media_type=media, headers=headers, background=BackgroundTask(garbage.clear)
    )


def _wants_binary(accept: str) -> bool:
    return "application/octet-stream" in accept and "application/json" not in accept


def batch_answer(
    hands: HandCache, body: bytes, max_batch: int, binary: bool = False, garbage: list | None = None
) -> tuple[bytes, dict[str, str]]:
    """The answer's bytes and headers; the large intermediate objects go into ``garbage``."""
    garbage = [] if garbage is None else garbage
    with gc_paused():
        req = _parse_batch(body)
        garbage.append(req)
        if len(req.thetas) > max_batch:
            raise ApiError(
                413,
                "batch_too_large",
                f"{len(req.thetas)} poses is more than the limit of {max_batch} a request",
                limit=max_batch,
            )
        arr, clamped = prepare_thetas(_theta_array(req), req.clamp)
        joints = hands.for_request(req).forward_batch(arr)  # checks again: vectorised, cheap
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


def _parse_batch(body: bytes) -> schemas.FKBatchOfLists | schemas.FKBatchRequest:
    """The batch from its JSON bytes: all lists of numbers in pydantic-core alone if it can be,
    else the general form (names, presets, mixed), which checks each pose in Python."""
    try:
        return schemas.FKBatchOfLists.model_validate_json(body)
    except ValidationError:
        return parse_body(body, schemas.FKBatchRequest)


def _theta_array(req: schemas.FKBatchOfLists | schemas.FKBatchRequest) -> np.ndarray:
    """The poses as an array, before the range check; an error names the pose by its index."""
    if isinstance(req, schemas.FKBatchOfLists):
        try:
            # every row as wide as the first: a wrong width is the batch's shape, which
            # prepare_thetas names
            return np.asarray(req.thetas, dtype=float)
        except ValueError:
            pass  # rows of different lengths: the loop below names the first wrong one
    arr = np.empty((len(req.thetas), N_PARAMETERS))
    for i, theta in enumerate(req.thetas):
        try:
            arr[i] = as_theta_array(theta)
        except ParameterError as exc:
            raise ParameterError(f"pose {i}: {exc}", exc.parameter, exc.value) from None
    return arr
