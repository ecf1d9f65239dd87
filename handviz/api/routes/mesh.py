"""POST /mesh: the posed model as a GLB, OBJ or PLY file."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from handviz.api import schemas
from handviz.api.bodies import read_body
from handviz.api.errors import ApiError
from handviz.api.openapi import BINARY, ERRORS, json_body
from handviz.api.state import Hands
from handviz.model import HandModel
from handviz.model.mesh import MESH_FORMATS, export_mesh

router = APIRouter()


@router.post(
    "/mesh",
    response_class=Response,
    responses={
        200: {
            "description": "the posed model as a file (GLB by default, OBJ or PLY)",
            "content": {ct: BINARY for ct in sorted(set(MESH_FORMATS.values()))},
        },
        **ERRORS,
    },
    openapi_extra=json_body(schemas.MeshRequest),
    summary="the posed model as a GLB, OBJ or PLY file",
)
async def mesh(request: Request, hands: Hands) -> Response:
    req = await read_body(request, schemas.MeshRequest)
    hand = hands.for_request(req)
    pose = hand.forward(req.theta, clamp=req.clamp)
    data = await run_in_threadpool(_mesh_bytes, hand, pose.theta, req.format)
    headers = {"Content-Disposition": f'attachment; filename="hand.{req.format}"'}
    if pose.clamped:
        headers["X-Handviz-Clamped"] = ",".join(pose.clamped)
    return Response(data, media_type=MESH_FORMATS[req.format], headers=headers)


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
