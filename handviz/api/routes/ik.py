"""POST /ik: the pose, inside the ranges, whose joints come nearest to given positions."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter
from pydantic_core import to_json
from starlette.requests import Request
from starlette.responses import Response

from handviz.api import schemas
from handviz.api.bodies import read_body
from handviz.api.errors import ApiError
from handviz.api.openapi import ERRORS, json_body
from handviz.api.state import Hands
from handviz.model import HandModel
from handviz.model.geometry import JOINT_NAMES
from handviz.model.ik import solve_ik

router = APIRouter()


@router.post(
    "/ik",
    response_model=schemas.IKResponse,
    responses=ERRORS,
    openapi_extra=json_body(schemas.IKRequest),
    summary="inverse kinematics: the pose whose joints reach given positions",
    description=(
        "Targets for any of the 20 joints (world mm) and a start pose (default: the rest pose); "
        "the answer is the pose inside the ranges whose joints come nearest (damped least "
        "squares on the analytic Jacobians, with restarts from far starts). By default only "
        "the fingers that carry targets move (and the palm for a target on the wrist); `free` "
        "names the parameters that may move instead, `move_hand` frees the palm too when the "
        "fingers alone cannot reach. A target out of reach ends at the best reach (`reach_mm`, "
        "`reached`). Errors name the joint (`joint`) or parameter (`parameter`)."
    ),
)
async def ik(request: Request, hands: Hands) -> Response:
    req = await read_body(request, schemas.IKRequest)
    # 0.2 to 6 ms, mostly compiled code that holds the GIL: inline. Through the thread pool the
    # same work took 1.3 to 1.8 times as long a call (benchmarks/api.py), and the event loop
    # would hardly run meanwhile anyway.
    return Response(ik_answer(hands.for_request(req), req), media_type="application/json")


def ik_answer(hand: HandModel, req: schemas.IKRequest) -> bytes:
    # targets 1e200 mm away overflow the distances: refused below, not warned about in the log
    with np.errstate(over="ignore", invalid="ignore"):
        result = solve_ik(
            hand,
            req.targets,
            req.theta,
            weights=req.weights,
            free=req.free,
            move_hand=req.move_hand,
        )
        joints = hand.forward(result.theta).joint_array
    reach = np.array(list(result.reach.values()))
    if not (np.isfinite(reach).all() and np.isfinite(joints).all()):
        farthest = max(np.abs(list(req.targets.values())).max(), np.abs(result.theta[:3]).max())
        raise ApiError(
            422,
            "not_representable",
            "the hand and its targets are too far apart for 64-bit floats to hold their "
            f"distances (largest |coordinate| {farthest:.3g} mm); give targets nearer the wrist",
        )
    return to_json(
        {
            "theta": result.theta_dict,
            "joints": dict(zip(JOINT_NAMES, joints.tolist(), strict=True)),
            "reach_mm": result.reach,
            "reached": result.reached,
            "converged": result.converged,
            "iterations": result.iterations,
            "free": list(result.free),
        }
    )
