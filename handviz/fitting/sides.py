"""Left hands: fitted as the right hand's mirror image, by mirroring the data, not the model.

A left hand posed with theta is the right hand posed with theta mirrored in the plane x = x of
the wrist (spec, "Left hands"); equivalently, mirrored in the world's plane x = 0, the left hand
at theta is the right hand at theta with x negated. So a left hand is fitted by mirroring the
frame in x = 0 (the points' x, the depth image's columns about the principal point), fitting
the right hand, and negating the result's x; the energies, solvers and Jacobian tables stay
those of the right hand.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handviz.fitting.observation import ImageEvidence, SegmentedDepth
from handviz.fitting.results import FitResult


def mirror_points(points: np.ndarray) -> np.ndarray:
    """World points (..., 3) mirrored in the plane x = 0."""
    out = np.array(points, dtype=float, copy=True)
    out[..., 0] = -out[..., 0]
    return out


def mirror_theta(theta: np.ndarray | None) -> np.ndarray | None:
    """A pose of one side as the other side's pose of the mirrored frame: x negated."""
    if theta is None:
        return None
    out = np.array(theta, dtype=float, copy=True)
    out[..., 0] = -out[..., 0]
    return out


def _intrinsics(intrinsics: object) -> tuple[float, float, float, float]:
    if hasattr(intrinsics, "fx"):
        return (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    return fx, fy, cx, cy


def mirror_depth(depth: object) -> object:
    """A segmented depth image mirrored in the world's plane x = 0: its columns reversed, the
    principal point moved to match (pixel u becomes W - 1 - u: X = (u - cx) Z / fx turns into
    -X), the forearm's axis mirrored. None stays None."""
    if depth is None:
        return None
    if isinstance(depth, ImageEvidence):
        raise TypeError("mirror the segmented depth image before it becomes ImageEvidence")
    fx, fy, cx, cy = _intrinsics(depth.intrinsics)
    width = np.asarray(depth.depth).shape[1]
    axis = getattr(depth, "arm_axis", None)
    scene = getattr(depth, "scene", None)
    return SegmentedDepth(
        np.ascontiguousarray(np.asarray(depth.depth)[:, ::-1]),
        np.ascontiguousarray(np.asarray(depth.mask)[:, ::-1]),
        (fx, fy, width - 1 - cx, cy),
        None if axis is None else mirror_points(axis),
        None if scene is None else np.ascontiguousarray(np.asarray(scene)[:, ::-1]),
    )


def mirror_result(result: FitResult, side: str) -> FitResult:
    """A fit of the mirrored frame as the fit of the frame itself, by a hand of ``side``."""
    return replace(
        result, theta=mirror_theta(result.theta), joints=mirror_points(result.joints), side=side
    )
