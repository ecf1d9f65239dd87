"""Request and response bodies of the REST service (pydantic), as the OpenAPI schema shows them.

A pose has the project's one shape: ``{"theta": {"pip_I": 45, ...}}`` (name-keyed, missing
names are 0) or ``{"theta": [21 numbers in the seed's order]}``. The schemas here check only the
outer shape; the values are checked by :mod:`handviz.model.parameters` (``prepare_theta``), so an
error names the parameter, its value and its range exactly as the Python API does.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PlainValidator, StrictFloat, WithJsonSchema
from pydantic_core import PydanticCustomError

from handviz.model import PARAMETERS, HandGeometry
from handviz.model.geometry import JOINT_NAMES, SEGMENT_NAMES
from handviz.model.mesh import MESH_FORMATS
from handviz.model.parameters import N_PARAMETERS, PARAMETER_NAMES

_ORDER = " ".join(PARAMETER_NAMES)


def _parameter_doc(p) -> dict:
    return {"type": "number", "description": f"{p.meaning}; {p.range_text}"}


_THETA_BY_NAME = {
    "type": "object",
    "title": "ThetaByName",
    "description": "name -> value (degrees and mm); missing names are 0",
    "properties": {p.name: _parameter_doc(p) for p in PARAMETERS},
    "additionalProperties": False,
}
_THETA_LIST = {
    "type": "array",
    "title": "ThetaList",
    "description": f"the 21 values in the seed's order: {_ORDER}",
    "items": {"type": "number"},
    "minItems": N_PARAMETERS,
    "maxItems": N_PARAMETERS,
}
_THETA_DOC = (
    "A pose: an object {name: value} (missing names are 0) or 21 numbers in the seed's order. "
    "Values outside their ranges are an error unless `clamp` is true."
)


def _pose_shape(value: Any) -> dict | list:
    # Only the outer shape here: names, types and ranges are prepare_theta's job (one place).
    if isinstance(value, dict | list):
        return value
    raise PydanticCustomError(
        "pose_shape",
        "theta must be an object {name: number} or a list of 21 numbers, got {kind}",
        {"kind": type(value).__name__},
    )


Theta = Annotated[
    dict | list,
    PlainValidator(_pose_shape),
    WithJsonSchema({"anyOf": [_THETA_BY_NAME, _THETA_LIST], "description": _THETA_DOC}),
]

# The same constraint as HandGeometry.scale (one definition, in the model).
Scale = Annotated[float, *HandGeometry.model_fields["scale"].metadata]

_GEOMETRY_DOC = "another hand: the schema of the geometry file (`handviz model --save-geometry`)"
_SCALE_DOC = (
    "uniform scale of the hand (1 = hand length 190 mm); replaces the scale of `geometry` "
    "when both are given"
)


class HandOptions(BaseModel):
    """What every pose request may say about the hand: clamping, another geometry, a scale."""

    # strict: "clamp": "yes" or "scale": "1.2" are mistakes to report, not to guess at
    model_config = ConfigDict(extra="forbid", strict=True)
    clamp: bool = Field(False, description="clamp values into their ranges instead of an error")
    geometry: HandGeometry | None = Field(None, description=_GEOMETRY_DOC)
    scale: Scale | None = Field(None, description=_SCALE_DOC)


class FKRequest(HandOptions):
    """One pose for forward kinematics."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"theta": {"pip_I": 45, "mcp_x_M": 30}, "clamp": False}]}
    )
    theta: Theta = Field(default_factory=dict)


class MeshRequest(FKRequest):
    """One pose to mesh; the answer is a file in the chosen format."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"theta": {"pip_I": 45}, "format": "glb"}]}
    )
    format: Literal[tuple(MESH_FORMATS)] = Field("glb", description="the mesh file format")


class FKBatchRequest(HandOptions):
    """Many poses, each 21 numbers in the seed's order."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"thetas": [[0.0] * N_PARAMETERS, [0.0] * N_PARAMETERS]}]}
    )
    thetas: list[
        Annotated[
            list[StrictFloat],
            WithJsonSchema(
                {
                    "type": "array",
                    "items": {"type": "number"},
                    "minItems": N_PARAMETERS,
                    "maxItems": N_PARAMETERS,
                }
            ),
        ]
    ] = Field(min_length=1, description=f"poses, each the 21 values in the seed's order: {_ORDER}")


# a list of 3 rather than a tuple: schemathesis mis-reads the tuple's prefixItems when nested
# under additionalProperties
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Matrix4 = Annotated[
    list[list[float]], Field(description="4x4 homogeneous transform, rows; mm, world frame")
]


class FKResponse(BaseModel):
    theta: dict[str, float] = Field(description="all 21 values used (after clamping)")
    clamped: list[str] = Field(description="names of the values that were clamped")
    joints: dict[str, Vec3] = Field(description=f"world positions, mm: {' '.join(JOINT_NAMES)}")
    frames: dict[str, Matrix4] = Field(
        description=f"world frames of the segments: {' '.join(SEGMENT_NAMES)}"
    )


class FKBatchResponse(BaseModel):
    count: int = Field(description="number of poses")
    joint_names: list[str] = Field(description="the order of the second axis of `joints`")
    joints: list[list[Vec3]] = Field(description="N x 20 x 3 world positions, mm")
    clamped: list[str] = Field(description="names clamped in any pose")


class ParameterInfo(BaseModel):
    name: str
    unit: Literal["mm", "deg"]
    min: float | None = Field(description="lower bound; null = unbounded")
    max: float | None = Field(description="upper bound; null = unbounded")
    meaning: str
    group: str


class PrimitiveInfo(BaseModel):
    name: str
    segment: str
    kind: Literal["cylinder", "box"]
    radius: float | None = None
    height: float | None = None
    extents: list[float] | None = None
    rest_transform: Matrix4


class Conventions(BaseModel):
    frame: str
    units: dict[str, str]
    rest_pose: str
    camera_to_world: str
    palm_rotation: str
    dip_per_pip: float
    parameter_order: list[str]


class Limits(BaseModel):
    max_batch: int = Field(description="most poses in one POST /fk/batch")
    max_body_bytes: int = Field(description="largest request body")


class ModelResponse(BaseModel):
    parameters: list[ParameterInfo]
    joint_names: list[str]
    segment_names: list[str]
    geometry: HandGeometry
    primitives: list[PrimitiveInfo]
    rest_joints: dict[str, Vec3]
    conventions: Conventions
    limits: Limits


class HealthResponse(BaseModel):
    status: Literal["ok"]
    version: str


class ErrorItem(BaseModel):
    loc: list[str | int]
    msg: str
    type: str


class ErrorResponse(BaseModel):
    """Every 4xx answer: `detail` says the problem in words, `error` is a stable code."""

    detail: str
    error: str = Field(description="a stable code, e.g. out_of_range, invalid_json, too_large")
    parameter: str | None = None
    value: float | str | None = Field(
        None, description="the value given ('NaN', 'Infinity' and '-Infinity' as strings)"
    )
    range: list[float | None] | None = Field(None, description="[min, max]; null = unbounded")
    unit: str | None = None
    limit: int | None = Field(None, description="the limit that was exceeded")
    errors: list[ErrorItem] | None = None
