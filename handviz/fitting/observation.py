"""What one frame offers the energies: world points, and the segmented depth image in a crop.

The camera is the world origin looking along -z (spec section 3: world = (X, -Y, -Z) of the
pinhole camera frame). The model-to-data term needs an image: the segmented depth image when the
caller has one, else one made from the points with a coarse virtual camera of the same pose.
Only a crop around the hand is kept, with the distance of every pixel to the nearest hand pixel
and that pixel's coordinates (one Euclidean distance transform per frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from handviz.fitting.knobs import Knobs
from handviz.fitting.results import FitError

if TYPE_CHECKING:
    from handviz.fitting.settings import FitSettings

#: pixels of margin kept around the hand's bounding box in the crop
_CROP_MARGIN = 24
#: ... with the whole frame's depth: wide enough for a palm the segmentation cut short
SCENE_MARGIN = 48


@dataclass(frozen=True)
class ObservationSettings(Knobs):
    """What of a frame the energies read."""

    #: a frame's points are first thinned to at most this many (a seeded random subset); the
    #: residuals reported are over these
    frame_points: int = 2000
    #: data-to-model uses at most this many of them (a seeded random subset)
    max_points: int = 400
    #: fewer points than this is no hand: a FitError
    min_points: int = 30
    #: the model-to-data term reads every image_stride-th pixel of a depth image
    image_stride: int = 2
    #: pixel size (mm) of the image built from a bare point cloud for the model-to-data term
    cloud_pixel_mm: float = 4.0

    def check(self) -> None:
        if self.image_stride < 1:
            self.fail("image_stride", f"must be at least 1, got {self.image_stride}")
        if self.min_points < 4:
            self.fail("min_points", f"must be at least 4, got {self.min_points}")


@dataclass(frozen=True)
class ImageEvidence:
    """A crop of a segmented depth image with its pinhole intrinsics (pixels of the full image)."""

    fx: float
    fy: float
    cx: float
    cy: float
    u0: int  # crop origin in the full image
    v0: int
    mask: np.ndarray  # (h, w) bool: hand pixels
    #: (h, w) camera Z (mm) of the nearest hand surface within a pixel of each pixel, 0 where
    #: none: a model surface is in free space only when in front of all of them (at a depth
    #: edge, as at a finger's outline over the palm, a pixel sees both)
    depth: np.ndarray
    #: (2, h, w) row and column (crop coordinates) of the nearest hand pixel
    nearest: np.ndarray
    #: (h, w) camera Z (mm) of the whole frame (0: no reading), or None: off the silhouette, a
    #: model surface at or behind what the sensor saw there is hidden or unsegmented (a palm
    #: cut short at the wrist), not in free space
    scene: np.ndarray | None = None

    @classmethod
    def from_image(
        cls,
        depth_mm: np.ndarray,
        mask: np.ndarray,
        intrinsics: object,
        margin: int | None = None,
        stride: int = 1,
        scene: np.ndarray | None = None,
    ) -> ImageEvidence:
        """From a depth image (camera Z, mm) and the hand mask of the same shape.

        ``intrinsics``: an object with ``fx fy cx cy`` or those four numbers. ``scene``: the
        whole frame's depth (camera Z, mm, same shape), if the caller has it.

        ``stride`` keeps every stride-th pixel (the intrinsics scaled to match): the silhouette
        needs no finer pixels than the model's surface samples are apart.
        """
        mask = np.asarray(mask, dtype=bool)
        depth_mm = np.asarray(depth_mm)
        if mask.shape != depth_mm.shape:
            raise FitError(f"hand mask {mask.shape} and depth image {depth_mm.shape} differ")
        if margin is None:
            margin = _CROP_MARGIN if scene is None else SCENE_MARGIN
        if scene is not None:
            scene = np.asarray(scene)
            if scene.shape != mask.shape:
                raise FitError(f"scene depth {scene.shape} and hand mask {mask.shape} differ")
        if hasattr(intrinsics, "fx"):  # handviz.depth.Intrinsics, or alike
            intrinsics = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        if stride > 1:
            # pixel (stride i, stride j) becomes (i, j): centres stay on integers
            mask, depth_mm = mask[::stride, ::stride], depth_mm[::stride, ::stride]
            scene = None if scene is None else scene[::stride, ::stride]
            fx, fy, cx, cy = fx / stride, fy / stride, cx / stride, cy / stride
            margin = max(margin // stride, 2)
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            raise FitError("the hand mask is empty: no hand pixel to fit")
        v0, v1 = max(rows.min() - margin, 0), min(rows.max() + margin + 1, mask.shape[0])
        u0, u1 = max(cols.min() - margin, 0), min(cols.max() + margin + 1, mask.shape[1])
        crop_mask = mask[v0:v1, u0:u1]
        crop = depth_mm[v0:v1, u0:u1].astype(float)
        crop_depth = _nearest_surface(crop_mask & (crop > 0), crop)
        crop_scene = None if scene is None else np.asarray(scene[v0:v1, u0:u1], dtype=float)
        return cls(
            fx, fy, cx, cy, int(u0), int(v0), crop_mask, crop_depth, _nearest(crop_mask), crop_scene
        )

    @classmethod
    def from_points(cls, points: np.ndarray, pixel_mm: float) -> ImageEvidence:
        """A coarse virtual image of a point cloud: a pixel is about ``pixel_mm`` at its depth."""
        z_cam = -points[:, 2]
        if np.any(z_cam <= 0):
            raise FitError(
                "points must lie in front of the camera (world z < 0); "
                f"{int(np.sum(z_cam <= 0))} do not"
            )
        f = float(np.median(z_cam)) / pixel_mm
        u = f * points[:, 0] / z_cam
        v = f * -points[:, 1] / z_cam
        cols, rows = np.floor(u + 0.5).astype(int), np.floor(v + 0.5).astype(int)
        u0 = int(cols.min()) - _CROP_MARGIN // 2
        v0 = int(rows.min()) - _CROP_MARGIN // 2
        cols -= u0
        rows -= v0
        h, w = rows.max() + _CROP_MARGIN // 2 + 1, cols.max() + _CROP_MARGIN // 2 + 1
        depth = np.full((h, w), np.inf)
        np.minimum.at(depth, (rows, cols), z_cam)  # the surface nearest to the camera
        mask = np.isfinite(depth)
        # A coarse pixel is hand when any point falls in it; the silhouette then grows by one
        # pixel, as a model surface on the outline covers half a pixel beyond the points. The
        # grown pixels have no depth (nothing to be in front of).
        silhouette = ndimage.binary_dilation(mask, iterations=1)
        depth = _nearest_surface(mask, depth)
        return cls(f, f, 0.0, 0.0, u0, v0, silhouette, depth, _nearest(silhouette))


def _nearest_surface(valid: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """The smallest valid depth in each pixel's 3x3 neighbourhood (0 where there is none)."""
    near = ndimage.minimum_filter(
        np.where(valid, depth, np.inf), size=3, mode="constant", cval=np.inf
    )
    return np.where(np.isfinite(near), near, 0.0)


def _nearest(mask: np.ndarray) -> np.ndarray:
    """For every pixel the indices of the nearest mask pixel (itself when on the mask)."""
    _, indices = ndimage.distance_transform_edt(~mask, return_indices=True)
    return indices


@dataclass(frozen=True)
class SegmentedDepth:
    """The segmented depth image the model-to-data term reads: depth (camera Z, mm), the hand's
    mask, intrinsics (``fx fy cx cy`` attributes or 4 numbers); optionally the forearm's direction
    the segmentation found (``arm_axis``, world, towards the fingers), which a fit from no pose
    starts from, and the whole frame's depth (``scene``), which tells free space from a surface
    the segmentation left out."""

    depth: np.ndarray
    mask: np.ndarray
    intrinsics: object
    arm_axis: np.ndarray | None = None
    scene: np.ndarray | None = None


@dataclass(frozen=True)
class Observation:
    """One frame for the energies: all points, the subset data-to-model uses, the image."""

    points: np.ndarray  # (P, 3) world mm
    subset: np.ndarray  # (S, 3) the points data-to-model uses
    image: ImageEvidence

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        image: ImageEvidence | None,
        settings: ObservationSettings,
        seed: int,
    ) -> Observation:
        """The frame's points thinned (seeded), their subset, and ``image`` or one made from
        the points."""
        pts = check_points(points, settings.min_points)
        rng = np.random.default_rng(seed)
        if len(pts) > settings.frame_points:
            pts = pts[np.sort(rng.choice(len(pts), settings.frame_points, replace=False))]
        if len(pts) > settings.max_points:
            pick = rng.choice(len(pts), settings.max_points, replace=False)
            subset = pts[np.sort(pick)]
        else:
            subset = pts
        if image is None:
            image = ImageEvidence.from_points(pts, settings.cloud_pixel_mm)
        return cls(pts, subset, image)

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)


def check_points(points: object, min_points: int) -> np.ndarray:
    """A (P, 3) float array of finite world points, or a FitError that says what is wrong."""
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise FitError(f"points must be an (P, 3) array of numbers: {exc}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        if pts.size == 0:
            raise FitError("the point cloud is empty: no hand to fit")
        raise FitError(f"points must be an (P, 3) array, got shape {pts.shape}")
    finite = np.isfinite(pts).all(axis=1)
    pts = pts[finite]
    if len(pts) == 0:
        raise FitError("the point cloud is empty: no hand to fit")
    if len(pts) < min_points:
        raise FitError(
            f"the point cloud has {len(pts)} points; at least {min_points} are needed to fit a hand"
        )
    return pts


def image_evidence(depth: object, stride: int) -> ImageEvidence | None:
    """The caller's segmented depth image as ImageEvidence (None stays None).

    Accepts ImageEvidence itself, or an object with ``depth`` (H, W) camera Z in mm, ``mask``
    (H, W) and ``intrinsics`` (``fx fy cx cy`` attributes or a 4-sequence), and optionally
    ``scene`` (H, W), the whole frame's depth; every ``stride``-th pixel is kept.
    """
    if depth is None or isinstance(depth, ImageEvidence):
        return depth
    try:
        image, mask, intr = depth.depth, depth.mask, depth.intrinsics
    except AttributeError:
        raise FitError(
            "depth must be a segmented depth image with .depth, .mask and .intrinsics, "
            f"got {type(depth).__name__}"
        ) from None
    scene = getattr(depth, "scene", None)
    return ImageEvidence.from_image(image, mask, intr, stride=stride, scene=scene)


def observe(points: np.ndarray, depth: object, settings: FitSettings) -> Observation:
    """The frame's points and its segmented depth image (if any) as the energies see them."""
    image = image_evidence(depth, settings.observation.image_stride)
    return Observation.build(points, image, settings.observation, settings.seed)
