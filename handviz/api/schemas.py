"""Request and response bodies of the REST service (pydantic), as the OpenAPI schema shows them.

A pose has the project's one shape: ``{"theta": {"pip_I": 45, ...}}`` (name-keyed, missing
names are 0) or ``{"theta": [21 numbers in the seed's order]}``, or a preset's name
(``{"theta": "fist"}``). The schemas here check only the outer shape and the preset's name; the
values are checked by :mod:`handviz.model.parameters` (``prepare_theta``), so an error names the
parameter, its value and its range exactly as the Python API does.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    FailFast,
    Field,
    PlainValidator,
    StrictFloat,
    ValidationInfo,
    WithJsonSchema,
)
from pydantic_core import PydanticCustomError

from handviz.model import PARAMETERS, HandGeometry
from handviz.model.geometry import JOINT_NAMES, SEGMENT_NAMES
from handviz.model.hand import SIDES
from handviz.model.mesh import MESH_FORMATS
from handviz.model.parameters import INDEX, N_PARAMETERS, PARAMETER_NAMES, ParameterError
from handviz.model.presets import PRESETS, preset_name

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
_PRESET_NAME = {
    "type": "string",
    "title": "PresetName",
    "description": "a preset's name (GET /model lists them): its finger pose, the wrist at the "
    "origin in the rest orientation; case, '_' and '-' do not matter (open_hand)",
    "enum": list(PRESETS),
}
_THETA_DOC = (
    "A pose: an object {name: value} (missing names are 0), 21 numbers in the seed's order, or a "
    "preset's name. Values outside their ranges are an error unless `clamp` is true."
)


def _as_number(value: object) -> float | None:
    """A JSON number as a float (an integer beyond the float range, say of 400 digits, as the
    infinity it rounds to), or None for anything else."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _overflow_as_inf(value: object) -> object:
    # the model's float() of such an integer would raise OverflowError; as an infinity it is a
    # value the model names as not finite
    return _as_number(value) if type(value) is int else value


def _pose_shape(value: Any) -> dict | list | str:
    # Only the outer shape and a preset's name here: parameter names, types and ranges are
    # prepare_theta's job (one place).
    if isinstance(value, dict):
        return {name: _overflow_as_inf(v) for name, v in value.items()}
    if isinstance(value, list):
        return [_overflow_as_inf(v) for v in value]
    if isinstance(value, str):
        try:
            return preset_name(value)
        except ParameterError as exc:
            # the model's words, with a long name cut short: the list of presets must show
            short = value if len(value) <= 40 else value[:40] + "..."
            why = str(exc).replace(repr(value), repr(short), 1)
            raise PydanticCustomError("unknown_preset", "{why}", {"why": why}) from None
    raise PydanticCustomError(
        "pose_shape",
        "a pose is an object {name: number}, a list of 21 numbers or a preset's name, got {kind}",
        {"kind": type(value).__name__},
    )


#: One pose in a request: name-keyed, 21 numbers, or a preset's name.
Theta = Annotated[
    dict | list | str,
    PlainValidator(_pose_shape),
    WithJsonSchema(
        {"anyOf": [_THETA_BY_NAME, _THETA_LIST, _PRESET_NAME], "description": _THETA_DOC}
    ),
]

# The same constraint as HandGeometry.scale (one definition, in the model).
Scale = Annotated[float, *HandGeometry.model_fields["scale"].metadata]

_GEOMETRY_DOC = "another hand: the schema of the geometry file (`handviz model --save-geometry`)"
_SCALE_DOC = (
    "uniform scale of the hand (1 = hand length 190 mm); replaces the scale of `geometry` "
    "when both are given"
)
LEFT_HAND = (
    "a left hand (side 'left') is the mirror image of the right hand in the same pose, in the "
    "plane through the wrist perpendicular to world x (x -> 2 theta.x - x): the same "
    "parameters, names, ranges and anatomical meanings (flexion closes the fist, abduction "
    "spreads the fingers); its rest pose has the thumb at -x"
)
_SIDE_DOC = f"right or left hand (default: the service's hand, a right one); {LEFT_HAND}"


def side_problem(value: object) -> str | None:
    """Why ``value`` is not a hand's side, or None if it is one."""
    if isinstance(value, str) and value in SIDES:
        return None
    shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:40] + "..."
    return f"side must be 'right' or 'left', got {shown}"


def _side(value: Any) -> str:
    why = side_problem(value)
    if why is not None:
        raise PydanticCustomError("invalid_side", "{why}", {"why": why})
    return value


#: A hand's side in a request: "right" or "left".
Side = Annotated[
    str,
    PlainValidator(_side),
    WithJsonSchema({"type": "string", "enum": list(SIDES), "description": _SIDE_DOC}),
]


class HandOptions(BaseModel):
    """What every request may say about the hand: another geometry, a scale, its side."""

    # strict: "clamp": "yes" or "scale": "1.2" are mistakes to report, not to guess at
    model_config = ConfigDict(extra="forbid", strict=True)
    geometry: HandGeometry | None = Field(None, description=_GEOMETRY_DOC)
    scale: Scale | None = Field(None, description=_SCALE_DOC)
    side: Side | None = Field(None, description=_SIDE_DOC)


class PoseOptions(HandOptions):
    """A pose request's hand options, and clamping."""

    clamp: bool = Field(False, description="clamp values into their ranges instead of an error")


class FKRequest(PoseOptions):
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


class FKBatchRequest(PoseOptions):
    """Many poses, each in any of the shapes of a pose, mixed freely."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"thetas": [[0.0] * N_PARAMETERS, {"pip_I": 45, "mcp_x_M": 30}, "fist"]}]
        }
    )
    thetas: list[Theta] = Field(
        min_length=1,
        description="poses, each an object {name: value} (missing names are 0), the 21 values "
        f"in the seed's order ({_ORDER}) or a preset's name",
    )


class FKBatchOfLists(PoseOptions):
    """The common batch, every pose 21 numbers: validated by pydantic-core alone, with no Python
    call per pose (the fast path; :class:`FKBatchRequest` is the documented, general form)."""

    # FailFast: a batch with names gives up at its first one, not after collecting N errors
    thetas: Annotated[list[list[StrictFloat]], FailFast()] = Field(min_length=1)


# -- POST /ik -------------------------------------------------------------------------------------

_JOINTS = frozenset(JOINT_NAMES)


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:60] + "..."


def _refuse(code: str, why: str, **named: str) -> PydanticCustomError:
    """A validation error with a stable code (:data:`handviz.api.errors._OWN_CODES`) whose
    answer names the joint or parameter."""
    return PydanticCustomError(code, "{why}", {"why": why, **named})


def _joint(name: str) -> str:
    if name not in _JOINTS:
        raise _refuse(
            "unknown_joint",
            f"unknown joint {_shown(name)}; the {len(JOINT_NAMES)} joints are: "
            f"{', '.join(JOINT_NAMES)}",
            joint=name[:100],
        )
    return name


def _coordinate(value: object, joint: str, axis: str) -> float:
    what = f"the target of {joint!r} has {axis} = {_shown(value)}"
    number = _as_number(value)
    if number is None:
        raise _refuse("not_a_number", f"{what}: coordinates are numbers (mm)", joint=joint)
    if not math.isfinite(number):
        raise _refuse("not_finite", f"{what}: coordinates must be finite (mm)", joint=joint)
    return number


def _targets(value: Any) -> dict[str, list[float]]:
    if not isinstance(value, dict):
        raise _refuse(
            "invalid_target",
            f"an object {{joint: [x, y, z]}} in mm is needed, got {type(value).__name__}",
        )
    if not value:
        raise _refuse(
            "no_targets", "none given: give at least one joint and its [x, y, z] position in mm"
        )
    out = {}
    for name, point in value.items():
        _joint(name)
        if not isinstance(point, list) or len(point) != 3:
            raise _refuse(
                "invalid_target",
                f"the target of {name!r} must be 3 numbers [x, y, z] in mm, got {_shown(point)}",
                joint=name,
            )
        out[name] = [_coordinate(v, name, axis) for v, axis in zip(point, "xyz", strict=True)]
    return out


def _free(value: Any) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(name, str) for name in value):
        raise _refuse("invalid_free", f"a list of parameter names is needed, got {_shown(value)}")
    if not value:
        raise _refuse(
            "invalid_free",
            "empty: no parameter could move (leave it out, and the fingers with targets move)",
        )
    for name in value:
        if name not in INDEX:
            raise _refuse(
                "unknown_parameter",
                f"unknown parameter {_shown(name)}; the {N_PARAMETERS} names are: {_ORDER}",
                parameter=name[:100],
            )
    return value


def _weights(value: Any, info: ValidationInfo) -> dict[str, float]:
    if not isinstance(value, dict):
        raise _refuse(
            "invalid_weight",
            f"an object {{joint: number}} is needed, got {type(value).__name__}",
        )
    targets = info.data.get("targets") or {}  # empty if the targets were refused already
    for name, weight in value.items():
        _joint(name)
        if name not in targets:
            raise _refuse(
                "invalid_weight", f"a weight for {name!r}, which has no target", joint=name
            )
        number = _as_number(weight)
        if number is None or not (math.isfinite(number) and number > 0):
            raise _refuse(
                "invalid_weight",
                f"the weight of {name!r} must be a positive, finite number, got {_shown(weight)}",
                joint=name,
            )
    return {name: _as_number(w) for name, w in value.items()}


_POINT_DOC = {
    "type": "array",
    "items": {"type": "number"},
    "minItems": 3,
    "maxItems": 3,
    "description": "[x, y, z], world frame, mm",
}
#: Joint name -> [x, y, z] (mm): where the solve should bring each joint.
Targets = Annotated[
    dict,
    PlainValidator(_targets),
    WithJsonSchema(
        {
            "type": "object",
            "title": "Targets",
            "description": f"joint -> [x, y, z] world position, mm: {' '.join(JOINT_NAMES)}",
            "properties": {name: _POINT_DOC for name in JOINT_NAMES},
            "additionalProperties": False,
            "minProperties": 1,
        }
    ),
]
Free = Annotated[
    list,
    PlainValidator(_free),
    WithJsonSchema(
        {
            "type": "array",
            "title": "Free",
            "items": {"type": "string", "enum": list(PARAMETER_NAMES)},
            "minItems": 1,
            "description": "the parameters that may move (default: the three of each finger "
            "that carries a target, the palm's six for the wrist); all others keep their values",
        }
    ),
]
Weights = Annotated[
    dict,
    PlainValidator(_weights),
    WithJsonSchema(
        {
            "type": "object",
            "title": "Weights",
            "description": "target joint -> its weight in the solve (positive; default 1)",
            "properties": {name: {"type": "number", "exclusiveMinimum": 0} for name in JOINT_NAMES},
            "additionalProperties": False,
        }
    ),
]


class IKRequest(HandOptions):
    """Targets for joints; the answer is the pose inside the ranges that comes nearest."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"targets": {"I_tip": [30.0, 131.9, 76.3]}},
                {
                    "targets": {"I_tip": [60.0, 120.0, 60.0], "T_tip": [70.0, 110.0, 60.0]},
                    "theta": "open hand",
                    "move_hand": True,
                    "side": "right",
                },
            ]
        }
    )
    # targets before weights: the weights' check sees them
    targets: Targets = Field(description="joint -> [x, y, z] world position, mm")
    theta: Theta = Field(
        default_factory=dict,
        description="the start pose, inside the ranges (default: the rest pose): an object "
        "{name: value} (missing names are 0), 21 numbers in the seed's order, or a preset's name",
    )
    free: Free | None = Field(None, description="the parameters that may move")
    move_hand: bool = Field(
        False,
        description="if the free parameters cannot reach every target, move the palm's six "
        "(x, y, z, yaw, pitch, roll) too",
    )
    weights: Weights | None = Field(None, description="target joint -> weight (default 1)")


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


class IKResponse(BaseModel):
    theta: dict[str, float] = Field(description="the 21 values solved for, inside the ranges")
    joints: dict[str, Vec3] = Field(description="world positions of all 20 joints in it, mm")
    reach_mm: dict[str, float] = Field(
        description="per target joint, its distance from its target, mm"
    )
    reached: bool = Field(description="every target within 0.01 mm")
    converged: bool = Field(
        description="the solve stopped at the targets or at the best reach the free parameters "
        "allow, not at its iteration limit"
    )
    iterations: int = Field(description="solver iterations, over every start")
    free: list[str] = Field(description="the parameters that were free to move")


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
    left_hand: str = Field(description="what `side: left` means, on every route")


class Limits(BaseModel):
    max_batch: int = Field(description="most poses in one POST /fk/batch")
    max_body_bytes: int = Field(description="largest request body")


class PresetInfo(BaseModel):
    name: str = Field(description='the name to give as a pose: {"theta": name}')
    theta: dict[str, float] = Field(
        description="the finger parameters it sets (degrees); every other parameter is 0"
    )


class ModelResponse(BaseModel):
    side: Literal[SIDES] = Field(
        description="the hand whose primitives and rest joints these are (GET /model?side=left)"
    )
    parameters: list[ParameterInfo]
    presets: list[PresetInfo]
    joint_names: list[str]
    segment_names: list[str]
    geometry: HandGeometry
    primitives: list[PrimitiveInfo]
    rest_joints: dict[str, Vec3] = Field(description="world positions in the rest pose, mm")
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
    error: str = Field(
        description="a stable code, e.g. out_of_range, unknown_preset, unknown_joint, "
        "invalid_side, invalid_json, too_large"
    )
    parameter: str | None = Field(None, description="the parameter named, if one is")
    joint: str | None = Field(None, description="the joint named (POST /ik), if one is")
    value: float | str | None = Field(
        None, description="the value given ('NaN', 'Infinity' and '-Infinity' as strings)"
    )
    range: list[float | None] | None = Field(None, description="[min, max]; null = unbounded")
    unit: str | None = None
    limit: int | None = Field(None, description="the limit that was exceeded")
    errors: list[ErrorItem] | None = None
