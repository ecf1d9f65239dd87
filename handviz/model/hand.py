"""HandModel: the 21-parameter hand, its geometry, forward kinematics and meshes in one object."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from handviz.model import kinematics
from handviz.model.geometry import (
    JOINT_NAMES,
    SEGMENT_NAMES,
    HandGeometry,
    Primitive,
    default_geometry,
    primitives,
)
from handviz.model.parameters import (
    N_PARAMETERS,
    PARAMETER_NAMES,
    prepare_theta,
    prepare_thetas,
)

Theta = Mapping[str, float] | Sequence[float] | np.ndarray


@dataclass(frozen=True)
class Pose:
    """The result of forward kinematics for one pose (mm, world frame)."""

    theta: np.ndarray  # (21,) the values used, after clamping if asked
    clamped: list[str]
    joint_array: np.ndarray  # (20, 3) in JOINT_NAMES order
    frame_array: np.ndarray  # (15, 4, 4) in SEGMENT_NAMES order

    @cached_property
    def joints(self) -> dict[str, np.ndarray]:
        return dict(zip(JOINT_NAMES, self.joint_array, strict=True))

    @cached_property
    def frames(self) -> dict[str, np.ndarray]:
        return dict(zip(SEGMENT_NAMES, self.frame_array, strict=True))

    @property
    def theta_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(PARAMETER_NAMES, self.theta, strict=True)}


Side = Literal["right", "left"]
SIDES: tuple[str, ...] = ("right", "left")


class HandModel:
    """The cylinder-cuboid hand of the seed: 21 parameters, 25 DOF, 14 cylinders, 2 cuboids.

    ``side="left"`` is the mirror image of the right hand (spec, "Left hands"): the same
    parameters, names and ranges with the same anatomical meaning; every left joint is the right
    joint of the same pose mirrored in the plane through the wrist perpendicular to world x.
    """

    joint_names: tuple[str, ...] = JOINT_NAMES
    segment_names: tuple[str, ...] = SEGMENT_NAMES
    parameter_names: tuple[str, ...] = PARAMETER_NAMES

    def __init__(self, geometry: HandGeometry | None = None, side: Side = "right"):
        if side not in SIDES:
            raise ValueError(f"side must be 'right' or 'left', got {side!r}")
        self.geometry = geometry if geometry is not None else default_geometry()
        self.side = side
        self._k = kinematics.chain_constants(self.geometry)
        self._primitives = primitives(self.geometry, side)

    @property
    def is_left(self) -> bool:
        return self.side == "left"

    def with_scale(self, scale: float) -> HandModel:
        """The same hand, uniformly scaled (calibration of a user's hand)."""
        return HandModel(self.geometry.scaled(scale), self.side)

    def with_side(self, side: Side) -> HandModel:
        """The same hand, right or left (itself if it is that side already; the other side's
        model is made once and kept, so caches keyed by the model stay warm)."""
        if side == self.side:
            return self
        twin = getattr(self, "_twin", None)
        if twin is None:
            twin = HandModel(self.geometry, side)
            twin._twin = self
            self._twin = twin
        return twin

    def rest_joints(self) -> dict[str, np.ndarray]:
        rest = self._k.rest_joints
        if self.is_left:
            rest = kinematics.mirror_points(rest[None], np.zeros((1, N_PARAMETERS)))[0]
        return {n: p.copy() for n, p in zip(JOINT_NAMES, rest, strict=True)}

    def primitives(self) -> list[Primitive]:
        return list(self._primitives)

    # -- forward kinematics -------------------------------------------------------------------
    def forward(self, theta: Theta, clamp: bool = False) -> Pose:
        """Joints and segment frames of one pose (degrees, mm; mapping, 21 values or a
        preset's name)."""
        arr, clamped = prepare_theta(theta, clamp)
        frames = kinematics.segment_frames(arr[None], self._k)
        joints = kinematics.joints_from_frames(frames, self._k)
        if self.is_left:
            frames = kinematics.mirror_frames(frames, arr[None])
            joints = kinematics.mirror_points(joints, arr[None])
        return Pose(arr, clamped, joints[0], frames[0])

    def forward_batch(self, thetas: np.ndarray | Sequence, clamp: bool = False) -> np.ndarray:
        """Joint positions (N, 20, 3) of (N, 21) poses, in the order of ``joint_names``."""
        arr, _ = prepare_thetas(thetas, clamp)
        joints = kinematics.joint_positions(arr, self._k)
        return kinematics.mirror_points(joints, arr) if self.is_left else joints

    def frames_batch(self, thetas: np.ndarray | Sequence, clamp: bool = False) -> np.ndarray:
        """Segment frames (N, 15, 4, 4) of (N, 21) poses, in the order of ``segment_names``."""
        arr, _ = prepare_thetas(thetas, clamp)
        frames = kinematics.segment_frames(arr, self._k)
        return kinematics.mirror_frames(frames, arr) if self.is_left else frames

    def chain(self, segment: str, theta: Theta, clamp: bool = False) -> list[kinematics.Factor]:
        """The seed's factors of one segment for a pose, left to right (teaching views); a left
        hand's between the two mirrors (``Sw ... S``)."""
        arr, _ = prepare_theta(theta, clamp)
        chain = kinematics.factor_chain(segment, arr, self.geometry)
        return kinematics.mirrored_chain(chain, arr) if self.is_left else chain

    # -- meshes -------------------------------------------------------------------------------
    def mesh_parts(self, theta: Theta, clamp: bool = False) -> list:
        """One posed, watertight trimesh per primitive (2 boxes, then 14 cylinders)."""
        from handviz.model.mesh import posed_parts

        pose = self.forward(theta, clamp)
        return posed_parts(self._primitives, pose.frame_array, self.geometry.cylinder_sections)

    def mesh(self, theta: Theta | None = None, clamp: bool = False):
        """The posed model as one ``trimesh.Trimesh`` in world coordinates (mm)."""
        import trimesh

        theta = np.zeros(N_PARAMETERS) if theta is None else theta
        return trimesh.util.concatenate(self.mesh_parts(theta, clamp))
