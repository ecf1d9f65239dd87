"""The hand model: parameters, geometry, forward kinematics, meshes. Depends on nothing of ours."""

from handviz.model.geometry import (
    JOINT_NAMES,
    SEGMENT_NAMES,
    GeometryError,
    HandGeometry,
    Primitive,
    default_geometry,
)
from handviz.model.hand import SIDES, HandModel, Pose, Side
from handviz.model.parameters import (
    DIP_PER_PIP,
    LOWER,
    PARAMETER_NAMES,
    PARAMETERS,
    UPPER,
    Parameter,
    ParameterError,
    clamp_theta,
    dip_from_pip,
    theta_from_mapping,
    theta_to_mapping,
)

__all__ = [
    "DIP_PER_PIP",
    "JOINT_NAMES",
    "LOWER",
    "PARAMETERS",
    "PARAMETER_NAMES",
    "SEGMENT_NAMES",
    "SIDES",
    "UPPER",
    "GeometryError",
    "HandGeometry",
    "HandModel",
    "Parameter",
    "ParameterError",
    "Pose",
    "Primitive",
    "Side",
    "clamp_theta",
    "default_geometry",
    "dip_from_pip",
    "theta_from_mapping",
    "theta_to_mapping",
]
