"""Pinhole intrinsics, and moving between depth pixels and the world frame (spec section 3).

Camera frame: OpenCV pinhole, ``X = (u - cx) Z / fx``, ``Y = (v - cy) Z / fy``, ``Z`` = depth,
x right in the image, y down, z forward, mm. World frame: ``(x, y, z) = (X, -Y, -Z)``, a
rotation of 180 degrees about the camera x axis, so a hand in front of the sensor has negative z.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

#: The rotation from the camera frame into the world frame (it is its own inverse).
CAMERA_TO_WORLD = np.diag([1.0, -1.0, -1.0])
_FLIP = np.array([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth image: focal lengths and principal point in pixels, size."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"intrinsics {name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"intrinsics {name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value <= 0:
                raise ValueError(f"intrinsics {name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width): the shape of a depth image with these intrinsics."""
        return (self.height, self.width)

    def as_array(self) -> np.ndarray:
        """(4,) fx, fy, cx, cy: the ``intrinsics`` entry of a native recording."""
        return np.array([self.fx, self.fy, self.cx, self.cy])

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> Intrinsics:
        """From a mapping with fx, fy, cx, cy, width, height (extra keys are ignored)."""
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
        if missing:
            raise ValueError(f"intrinsics lack {', '.join(missing)}")
        return cls(*(data[k] for k in ("fx", "fy", "cx", "cy", "width", "height")))

    @classmethod
    def from_array(cls, values: np.ndarray, width: int, height: int) -> Intrinsics:
        """From (4,) fx, fy, cx, cy and the image size."""
        fx, fy, cx, cy = (float(v) for v in np.asarray(values, dtype=float).reshape(4))
        return cls(fx, fy, cx, cy, width, height)

    def subsampled(self, stride: int) -> Intrinsics:
        """The intrinsics of ``image[::stride, ::stride]`` (coarse pixel k is full pixel s*k)."""
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        return Intrinsics(
            self.fx / stride,
            self.fy / stride,
            self.cx / stride,
            self.cy / stride,
            -(-self.width // stride),
            -(-self.height // stride),
        )


#: Kinect v1 and the NYU hand data set (spec section 5).
KINECT_V1 = Intrinsics(588.03, 587.07, 320.0, 240.0, 640, 480)
#: Intel RealSense SR305, as recorded in ../shared/data/realsense-sr305-hand.
SR305 = Intrinsics(476.0068, 476.0068, 313.6830139, 242.7547302, 640, 480)


@lru_cache(maxsize=16)
def _ray_grid(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel (u - cx) / fx along a row and (v - cy) / fy down a column (cached)."""
    ru = (np.arange(intr.width) - intr.cx) / intr.fx
    rv = (np.arange(intr.height) - intr.cy) / intr.fy
    return ru, rv


def ray_directions(intr: Intrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame ray of every pixel, scaled so that its Z is 1 (t = depth)."""
    ru, rv = _ray_grid(intr)
    rays = np.empty((intr.height, intr.width, 3))
    rays[..., 0] = ru[None, :]
    rays[..., 1] = rv[:, None]
    rays[..., 2] = 1.0
    return rays


def pixels_to_world(
    u: np.ndarray, v: np.ndarray, depth_mm: np.ndarray, intr: Intrinsics
) -> np.ndarray:
    """World points (P, 3) of pixel coordinates (P,) with their depths (P,) in mm."""
    z = np.asarray(depth_mm, dtype=float)
    out = np.empty((z.shape[0], 3))
    out[:, 0] = (np.asarray(u) - intr.cx) * (z / intr.fx)
    out[:, 1] = (np.asarray(v) - intr.cy) * (z / -intr.fy)
    np.negative(z, out=out[:, 2])
    return out


def backproject(
    depth_mm: np.ndarray, intr: Intrinsics, mask: np.ndarray | None = None
) -> np.ndarray:
    """World points (P, 3) of every pixel with a reading (depth > 0), row-major order.

    ``mask`` (H, W) bool restricts the pixels further. Depth 0 (no reading) gives no point.
    """
    depth_mm = np.asarray(depth_mm)
    if depth_mm.shape != intr.shape:
        raise ValueError(f"depth image has shape {depth_mm.shape}, the intrinsics {intr.shape}")
    keep = depth_mm > 0
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != depth_mm.shape:
            raise ValueError(f"mask has shape {mask.shape}, the depth image {depth_mm.shape}")
        keep &= mask
    if np.count_nonzero(keep) < keep.size // 2:
        v, u = np.nonzero(keep)
        return pixels_to_world(u, v, depth_mm[v, u], intr)
    # mostly full: pick from the ray grids directly (cheaper than pixel indices)
    ru, rv = _ray_grid(intr)
    z = depth_mm[keep].astype(float)
    out = np.empty((len(z), 3))
    np.multiply(np.broadcast_to(ru, keep.shape)[keep], z, out=out[:, 0])
    np.multiply(np.broadcast_to(rv[:, None], keep.shape)[keep], -z, out=out[:, 1])
    np.negative(z, out=out[:, 2])
    return out


def project(
    points_world: np.ndarray, intr: Intrinsics
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates u (P,), v (P,) and depth (P,) mm of world points (P, 3).

    The inverse of :func:`backproject` (u, v are continuous; pixel centres are integers).
    Points at or behind the camera plane (depth <= 0) get u = v = NaN.
    """
    p = np.asarray(points_world, dtype=float).reshape(-1, 3)
    depth = -p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(depth > 0, 1.0 / depth, np.nan)
    u = intr.fx * p[:, 0] * inv + intr.cx
    v = -intr.fy * p[:, 1] * inv + intr.cy
    return u, v, depth


def camera_to_world(points_camera: np.ndarray) -> np.ndarray:
    """(..., 3) points from the OpenCV camera frame to the world frame: (X, -Y, -Z)."""
    return np.asarray(points_camera, dtype=float) * _FLIP


def world_to_camera(points_world: np.ndarray) -> np.ndarray:
    """(..., 3) points from the world frame to the OpenCV camera frame (the same flip)."""
    return np.asarray(points_world, dtype=float) * _FLIP


def downsample(points: np.ndarray, max_points: int | None, seed: int = 0) -> np.ndarray:
    """At most ``max_points`` of the points, drawn uniformly without replacement, order kept."""
    points = np.asarray(points)
    if max_points is None or len(points) <= max_points:
        return points
    if max_points < 0:
        raise ValueError(f"max_points must be >= 0, got {max_points}")
    rng = np.random.default_rng(seed)
    keep = np.sort(rng.choice(len(points), size=int(max_points), replace=False))
    return points[keep]
