"""GET /model (the model's description) and GET /health."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic_core import to_json
from starlette.requests import Request
from starlette.responses import Response

from handviz import __version__
from handviz.api import schemas
from handviz.api.errors import ApiError
from handviz.api.openapi import ERRORS
from handviz.api.state import AppLimits, Hands
from handviz.model import PARAMETERS, HandModel
from handviz.model.geometry import JOINT_NAMES, SEGMENT_NAMES
from handviz.model.hand import SIDES
from handviz.model.parameters import DIP_PER_PIP, PARAMETER_NAMES
from handviz.model.presets import PRESETS

router = APIRouter()

CONVENTIONS = schemas.Conventions(
    frame="right-handed world frame: x right, y up, z towards the camera",
    units={"length": "mm", "angle": "deg"},
    rest_pose=(
        "wrist at the origin, fingers straight along +y, palm facing +z; along +x the fingers "
        "are little, ring, middle, index, thumb (a right hand; see left_hand)"
    ),
    camera_to_world="(x, y, z)_world = (X, -Y, -Z)_camera (OpenCV camera frame, mm)",
    palm_rotation=(
        "Ry(pitch) Rx(yaw) Rz(roll); SciPy Rotation.from_euler('zxy', [roll, yaw, pitch])"
    ),
    dip_per_pip=DIP_PER_PIP,
    parameter_order=list(PARAMETER_NAMES),
    left_hand=schemas.LEFT_HAND,
)

_HEALTH = to_json({"status": "ok", "version": __version__})


def model_description(model: HandModel, limits: schemas.Limits) -> bytes:
    return to_json(
        {
            "side": model.side,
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
            "presets": [
                {"name": name, "theta": {k: float(v) for k, v in values.items()}}
                for name, values in PRESETS.items()
            ],
            "joint_names": list(JOINT_NAMES),
            "segment_names": list(SEGMENT_NAMES),
            "geometry": model.geometry.model_dump(mode="json"),
            "primitives": [p.as_dict() for p in model.primitives()],
            "rest_joints": {k: v.tolist() for k, v in model.rest_joints().items()},
            "conventions": CONVENTIONS.model_dump(),
            "limits": limits.model_dump(),
        }
    )


@router.get("/health", response_model=schemas.HealthResponse, summary="liveness check")
async def health() -> Response:
    return Response(_HEALTH, media_type="application/json")


_SIDE_PARAMETER = {
    "name": "side",
    "in": "query",
    "required": False,
    "description": "the primitives and rest joints of the right or left hand (default: the "
    "service's hand, a right one)",
    "schema": {"type": "string", "enum": list(SIDES)},
}


@router.get(
    "/model",
    response_model=schemas.ModelResponse,
    responses={422: ERRORS[422]},
    # read by the handler itself (a 422 in the service's own words), documented here
    openapi_extra={"parameters": [_SIDE_PARAMETER]},
    summary="the 21 parameters, the presets, joint and segment names, default geometry, "
    "conventions, limits",
)
async def describe_model(request: Request, hands: Hands, limits: AppLimits) -> Response:
    side = request.query_params.get("side")
    if side is not None and (why := schemas.side_problem(side)) is not None:
        raise ApiError(422, "invalid_side", why)
    return Response(model_description(hands.for_side(side), limits), media_type="application/json")
