"""The observation model's dimensions as data: 14 capped cylinders, 2 palm cuboids, joint rests.

Everything the model needs to know about a particular hand is in one :class:`HandGeometry`,
which loads from and saves to JSON with a validated schema. Rest pose (spec section 2): the wrist
at the origin, fingers straight along +y, palm facing +z; along +x the fingers are ordered little,
ring, middle, index, thumb (a right hand). Each finger's joints lie on one line parallel to y.

Default dimensions: hand length 190 mm, segment lengths from Buchholz et al. 1992 as fractions of
hand length, palm breadth about 82 mm, phalanx radii 7 to 11 mm tapering towards the tips.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from handviz.files import write_atomic
from handviz.model.fingers import (  # noqa: F401 (names re-exported)
    FINGER_JOINTS,
    FINGER_SEGMENTS,
    FINGERS,
    JOINT_NAMES,
    SEGMENT_NAMES,
)

PositiveMM = Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]
CoordMM = Annotated[float, Field(ge=-1000, le=1000, allow_inf_nan=False)]
Vec3 = tuple[CoordMM, CoordMM, CoordMM]


class FingerGeometry(BaseModel):
    """One finger: its MCP joint in the rest pose, and length and radius of each phalanx."""

    model_config = ConfigDict(extra="forbid")
    mcp: Vec3 = Field(description="rest position of the MCP joint, mm, wrist frame")
    lengths: list[PositiveMM] = Field(description="phalanx lengths proximal to distal, mm")
    radii: list[PositiveMM] = Field(description="phalanx cylinder radii proximal to distal, mm")


class PalmBox(BaseModel):
    """One palm cuboid, axis-aligned in the rest pose."""

    model_config = ConfigDict(extra="forbid")
    name: str
    center: Vec3 = Field(description="rest position of the box centre, mm")
    extents: tuple[PositiveMM, PositiveMM, PositiveMM] = Field(description="edge lengths x y z, mm")


class HandGeometry(BaseModel):
    """All dimensions of one hand. ``scale`` multiplies every length (calibration of a user)."""

    model_config = ConfigDict(extra="forbid")
    version: Literal[1] = 1
    scale: Annotated[float, Field(gt=0.2, lt=5.0, allow_inf_nan=False)] = 1.0
    fingers: dict[Literal["T", "I", "M", "R", "L"], FingerGeometry]
    palm: list[PalmBox] = Field(min_length=2, max_length=2)
    cylinder_sections: Annotated[int, Field(ge=6, le=128)] = 24

    @model_validator(mode="after")
    def _check_shape(self) -> HandGeometry:
        missing = [f for f in FINGERS if f not in self.fingers]
        if missing:
            raise ValueError(f"geometry lacks finger(s) {missing}; it needs T, I, M, R, L")
        for f, g in self.fingers.items():
            n = len(FINGER_SEGMENTS[f])
            if len(g.lengths) != n or len(g.radii) != n:
                raise ValueError(
                    f"finger {f} needs {n} lengths and {n} radii, "
                    f"got {len(g.lengths)} and {len(g.radii)}"
                )
        xs = [self.fingers[f].mcp[0] for f in ("L", "R", "M", "I", "T")]
        if xs != sorted(xs):
            raise ValueError(
                "MCP joints must be ordered little, ring, middle, index, thumb along +x "
                f"(a right hand), got x = {xs}"
            )
        return self

    # -- derived, scaled quantities --------------------------------------------------------
    def scaled(self, scale: float) -> HandGeometry:
        """A copy with another uniform scale."""
        return self.model_copy(update={"scale": float(scale)})

    def joint_rest(self) -> dict[str, np.ndarray]:
        """Rest position of every joint (mm, scaled): the 20 joints of ``JOINT_NAMES``."""
        s = self.scale
        out = {"wrist": np.zeros(3)}
        for f in FINGERS:
            g = self.fingers[f]
            p = np.array(g.mcp, dtype=float) * s
            names = FINGER_JOINTS[f]
            out[f"{f}_{names[0]}"] = p.copy()
            for name, length in zip(names[1:], g.lengths, strict=True):
                p = p + np.array([0.0, length * s, 0.0])
                out[f"{f}_{name}"] = p.copy()
        return out

    def lengths(self, finger: str) -> np.ndarray:
        return np.array(self.fingers[finger].lengths, dtype=float) * self.scale

    def radii(self, finger: str) -> np.ndarray:
        return np.array(self.fingers[finger].radii, dtype=float) * self.scale

    # -- files ------------------------------------------------------------------------------
    def to_json(self) -> str:
        return self.model_dump_json(indent=2)

    def save(self, path: str | Path) -> None:
        """Write atomically (:func:`handviz.files.write_atomic`)."""
        write_atomic(path, self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | Path) -> HandGeometry:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise GeometryError(f"cannot read geometry file {path}: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise GeometryError(f"geometry file {path} is not valid JSON: {exc}") from None
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise GeometryError(f"geometry file {path} does not fit the schema:\n{exc}") from None


class GeometryError(ValueError):
    """A geometry file that cannot be read or does not fit the schema (names the file)."""


@dataclass(frozen=True)
class Primitive:
    """One primitive of the observation model, in rest pose.

    In its own frame a cylinder is centred on the origin with its axis along z, a box is centred
    on the origin with edges along the axes (trimesh's conventions). The posed primitive is
    ``frames[segment] @ rest_transform``.
    """

    name: str
    segment: str
    kind: Literal["cylinder", "box"]
    #: cylinder: (radius, height); box: (ex, ey, ez); mm.
    dimensions: tuple[float, ...]
    rest_transform: np.ndarray

    def as_dict(self) -> dict:
        d = {"name": self.name, "segment": self.segment, "kind": self.kind}
        if self.kind == "cylinder":
            d.update(radius=self.dimensions[0], height=self.dimensions[1])
        else:
            d.update(extents=list(self.dimensions))
        d["rest_transform"] = self.rest_transform.tolist()
        return d


# Rx(-90 deg): maps the cylinder's +z axis onto +y, the direction of every rest finger.
_Z_TO_Y = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


def primitives(geometry: HandGeometry, side: str = "right") -> list[Primitive]:
    """The 2 palm boxes and 14 phalanx cylinders, each with its rest transform; a left hand's
    are the right's mirrored in x (``S R S``: still a proper rigid motion, since every primitive
    is symmetric in its own x)."""
    if side == "left":
        s = np.diag([-1.0, 1.0, 1.0, 1.0])
        return [
            Primitive(p.name, p.segment, p.kind, p.dimensions, s @ p.rest_transform @ s)
            for p in primitives(geometry)
        ]
    s = geometry.scale
    out = []
    for box in geometry.palm:
        t = np.eye(4)
        t[:3, 3] = np.array(box.center) * s
        dims = tuple(float(e) * s for e in box.extents)
        out.append(Primitive(box.name, "palm", "box", dims, t))
    joints = geometry.joint_rest()
    for f in FINGERS:
        names = FINGER_JOINTS[f]
        for k, seg in enumerate(FINGER_SEGMENTS[f]):
            a, b = joints[f"{f}_{names[k]}"], joints[f"{f}_{names[k + 1]}"]
            t = np.eye(4)
            t[:3, :3] = _Z_TO_Y
            t[:3, 3] = (a + b) / 2
            radius = float(geometry.radii(f)[k])
            out.append(
                Primitive(f"{f}_{seg}", f"{f}_{seg}", "cylinder", (radius, float(b[1] - a[1])), t)
            )
    return out


_HAND_LENGTH = 190.0
# Buchholz et al. 1992, fractions of hand length (proximal, middle, distal).
_BUCHHOLZ = {
    "T": (0.196, 0.158),
    "I": (0.265, 0.143, 0.097),
    "M": (0.277, 0.170, 0.108),
    "R": (0.259, 0.165, 0.107),
    "L": (0.206, 0.117, 0.093),
}
# MCP rest positions (mm): I, M, R at one height, L lower; the thumb beside the index.
_MCP = {
    "T": (52.0, 40.0, 0.0),
    "I": (30.0, 84.0, 0.0),
    "M": (9.0, 84.0, 0.0),
    "R": (-12.0, 84.0, 0.0),
    "L": (-31.0, 72.0, 0.0),
}
_RADII = {
    "T": (11.0, 9.5),
    "I": (10.0, 9.0, 8.0),
    "M": (10.5, 9.0, 8.0),
    "R": (10.0, 8.5, 7.5),
    "L": (8.5, 7.5, 7.0),
}


def default_geometry() -> HandGeometry:
    """The anthropometric default hand (hand length 190 mm)."""
    fingers = {
        f: FingerGeometry(
            mcp=_MCP[f],
            lengths=[round(k * _HAND_LENGTH, 2) for k in _BUCHHOLZ[f]],
            radii=list(_RADII[f]),
        )
        for f in FINGERS
    }
    palm = [
        # carries I, M, R: from the wrist up to their MCP height
        PalmBox(name="palm_IMR", center=(9.0, 42.0, 0.0), extents=(63.0, 84.0, 24.0)),
        # carries L: beside it, shorter, up to the little finger's MCP
        PalmBox(name="palm_L", center=(-31.5, 36.0, 0.0), extents=(18.0, 72.0, 21.0)),
    ]
    return HandGeometry(fingers=fingers, palm=palm)
