"""One depth frame: segment the hand, then fit it (by a tracker, or from no pose)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from handviz.depth.frames import DepthFrame
from handviz.depth.segmentation import HandSegment, segment_hand
from handviz.fitting import FitResult, FitSettings, Tracker, fit_frame
from handviz.fitting.observation import SegmentedDepth
from handviz.model import HandModel


def segmented_depth(segment: HandSegment, intrinsics: object) -> SegmentedDepth:
    """What the fitting reads of a segmentation: depth, mask, intrinsics, the whole frame's
    depth, and the forearm's axis where the segmentation cut at a wrist (it saw a forearm)."""
    axis = segment.info.get("axis") if segment.info.get("wrist") is not None else None
    return SegmentedDepth(
        segment.depth,
        segment.mask,
        intrinsics,
        None if axis is None else np.asarray(axis, dtype=float),
        segment.scene,
    )


def fit_depth_frame(
    frame: DepthFrame,
    model: HandModel,
    tracker: Tracker | None,
    settings: FitSettings | None = None,
    near: tuple[float, float] | None = None,
    sides: Sequence[str] | None = None,
) -> FitResult:
    """Segment one depth frame and fit it: by the tracker when tracking, else from no pose.

    ``near`` (u, v): the pixel where the hand is (the user pointed at it); the segmentation
    takes the hand there. ``sides`` (without a tracker): the hands it may be, the more trusted
    fit kept (a tracker has its own). Raises FitError or SegmentationError when the frame holds
    no hand to fit (or none at ``near``).
    """
    segment = segment_hand(frame, near=near)
    return fit_segment(frame, segment, model, tracker, settings, sides)


def fit_segment(
    frame: DepthFrame,
    segment: HandSegment,
    model: HandModel,
    tracker: Tracker | None,
    settings: FitSettings | None = None,
    sides: Sequence[str] | None = None,
) -> FitResult:
    """Fit a frame's segmented hand: by the tracker when tracking, else from no pose (with each
    of ``sides``, the more trusted kept)."""
    depth = segmented_depth(segment, frame.intrinsics)
    if tracker is not None:
        return tracker.update(segment.points, depth)
    return fit_frame(segment.points, model, depth=depth, settings=settings, sides=sides)


#: what ``side`` may be in the pipeline: a hand, or "auto" (both tried, the more trusted kept)
SIDE_CHOICES = ("right", "left", "auto")


def side_options(model: HandModel, side: str) -> tuple[HandModel, tuple[str, ...]]:
    """The model of a side choice and the sides to try: "auto" is both."""
    if side not in SIDE_CHOICES:
        raise ValueError(f"side must be one of {', '.join(SIDE_CHOICES)}, got {side!r}")
    if side == "auto":
        return model, ("right", "left")
    return model.with_side(side), (side,)


def hand_pixel(segment: HandSegment, intrinsics) -> tuple[float, float]:
    """The pixel (u, v) of a segmented hand's centre: where to look for it in the next frame."""
    x, y, z = segment.points.mean(axis=0)
    return (intrinsics.fx * x / -z + intrinsics.cx, intrinsics.fy * -y / -z + intrinsics.cy)
