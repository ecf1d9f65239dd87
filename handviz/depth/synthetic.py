"""A synthetic Kinect: the posed model rendered into depth images, with the sensor's effects.

Rendering is exact analytic ray casting of the observation model (flat-capped cylinders and
boxes, the same primitives as the meshes): every pixel's ray is intersected with each primitive
in closed form, only inside that primitive's projected bounding box, and the nearest hit wins.
Rays are scaled so that their camera z is 1, so the ray parameter is the depth itself.

:class:`KinectNoise` adds what makes a frame look like Kinect v1 (spec section 5) and gives
segmentation work to do: a forearm that runs off the image, a torso-like blob about as near as the
hand, a wall; axial noise growing with the square of depth, disparity quantisation, the
projector's shadow and ragged holes at silhouette edges, a few dropped pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from handviz.depth.camera import KINECT_V1, Intrinsics, _ray_grid
from handviz.model import HandModel
from handviz.model.parameters import (
    INDEX,
    LOWER,
    N_PARAMETERS,
    UPPER,
    prepare_theta,
    prepare_thetas,
)

# Label values of :meth:`SceneRenderer.render` (what each pixel shows).
NOTHING, HAND, FOREARM, TORSO, WALL = 0, 1, 2, 3, 4

_WORLD_TO_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])
_Z_TO_Y = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # Rx(-90 deg)
_NEAR_MM = 1.0


@dataclass(frozen=True)
class _Shape:
    """A primitive posed in the camera frame: kind, 4x4 pose, dimensions (mm), label."""

    kind: str  # "box" (ex, ey, ez), "cylinder" (rx, ry, height; axis z), "ellipsoid" (rx, ry, rz)
    pose: np.ndarray
    dims: tuple[float, float, float]
    label: int

    @property
    def half_extents(self) -> np.ndarray:
        d = np.asarray(self.dims, dtype=float)
        if self.kind == "box":
            return d / 2
        if self.kind == "cylinder":
            return np.array([d[0], d[1], d[2] / 2])
        return d


def _pixel_box(shape: _Shape, intr: Intrinsics) -> tuple[int, int, int, int] | None:
    """The pixel rectangle (u0, v0, u1, v1), end exclusive, that holds the shape's projection."""
    hx, hy, hz = shape.half_extents
    corners = np.array(np.meshgrid([-hx, hx], [-hy, hy], [-hz, hz])).reshape(3, -1)
    cam = shape.pose[:3, :3] @ corners + shape.pose[:3, 3:4]
    if (cam[2] <= _NEAR_MM).all():
        return None
    if (cam[2] <= _NEAR_MM).any():  # straddles the camera plane: test every pixel
        return 0, 0, intr.width, intr.height
    u = intr.fx * cam[0] / cam[2] + intr.cx
    v = intr.fy * cam[1] / cam[2] + intr.cy
    u0, u1 = max(int(np.floor(u.min())), 0), min(int(np.ceil(u.max())) + 1, intr.width)
    v0, v1 = max(int(np.floor(v.min())), 0), min(int(np.ceil(v.max())) + 1, intr.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


def _intersect(shape: _Shape, ru: np.ndarray, rv: np.ndarray) -> np.ndarray:
    """Depth (h, w) of the first hit of the rays (ru, rv, 1) with the shape; inf where missed."""
    rot, t = shape.pose[:3, :3], shape.pose[:3, 3]
    o = -rot.T @ t  # the camera origin in the shape's frame (one point for all rays)
    # ray directions in the shape's frame: R^T (ru, rv, 1), built from outer sums
    d = [rot[0, k] * ru[None, :] + (rot[1, k] * rv + rot[2, k])[:, None] for k in range(3)]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if shape.kind == "box":
            h = shape.half_extents
            near = np.full(d[0].shape, -np.inf)
            far = np.full(d[0].shape, np.inf)
            for k in range(3):
                inv = 1.0 / d[k]
                t1, t2 = (-h[k] - o[k]) * inv, (h[k] - o[k]) * inv
                near = np.fmax(near, np.fmin(t1, t2))
                far = np.fmin(far, np.fmax(t1, t2))
            return np.where((near <= far) & (near > 0), near, np.inf)
        if shape.kind == "cylinder":
            rx, ry, height = shape.dims
            ox, oy, oz = o[0] / rx, o[1] / ry, o[2]
            dx, dy, dz = d[0] / rx, d[1] / ry, d[2]
            a = dx * dx + dy * dy
            b = 2.0 * (ox * dx + oy * dy)
            c = ox * ox + oy * oy - 1.0
            disc = b * b - 4.0 * a * c
            side = (-b - np.sqrt(disc)) / (2.0 * a)
            zs = oz + side * dz
            side = np.where((disc >= 0) & (side > 0) & (np.abs(zs) <= height / 2), side, np.inf)
            best = side
            for cap in (-height / 2, height / 2):
                tc = (cap - oz) / dz
                xc, yc = ox + tc * dx, oy + tc * dy
                tc = np.where((tc > 0) & (xc * xc + yc * yc <= 1.0), tc, np.inf)
                best = np.fmin(best, tc)
            return best
        # ellipsoid
        r = np.asarray(shape.dims, dtype=float)
        oo = o / r
        dd = [d[k] / r[k] for k in range(3)]
        a = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]
        b = 2.0 * (oo[0] * dd[0] + oo[1] * dd[1] + oo[2] * dd[2])
        c = float(oo @ oo) - 1.0
        disc = b * b - 4.0 * a * c
        hit = (-b - np.sqrt(disc)) / (2.0 * a)
        return np.where((disc >= 0) & (hit > 0), hit, np.inf)


def cast(
    shapes: list[_Shape],
    intr: Intrinsics,
    labels: bool = False,
    background: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Z-buffer the shapes: depth (H, W) float32 mm (0 = nothing) and optionally labels.

    ``background`` (depth with inf for nothing, labels) is what lies behind the shapes.
    """
    ru, rv = _ray_grid(intr)
    if background is None:
        depth = np.full(intr.shape, np.inf, dtype=np.float32)
        lab = np.zeros(intr.shape, dtype=np.uint8) if labels else None
    else:
        depth = background[0].copy()
        lab = background[1].copy() if labels else None
    for shape in shapes:
        box = _pixel_box(shape, intr)
        if box is None:
            continue
        u0, v0, u1, v1 = box
        hit = _intersect(shape, ru[u0:u1], rv[v0:v1])
        sub = depth[v0:v1, u0:u1]
        if lab is not None:
            lab[v0:v1, u0:u1][hit < sub] = shape.label
        np.fmin(sub, hit, out=sub, casting="unsafe")
    depth[np.isinf(depth)] = 0.0
    return depth, lab


def hand_shapes(model: HandModel, frames: np.ndarray) -> list[_Shape]:
    """The model's 16 primitives posed by segment frames (15, 4, 4), in the camera frame."""
    out = []
    for prim in model.primitives():
        pose = _WORLD_TO_CAMERA @ frames[model.segment_names.index(prim.segment)]
        pose = pose @ prim.rest_transform
        if prim.kind == "cylinder":
            radius, height = prim.dimensions
            dims = (radius, radius, height)
        else:
            dims = tuple(prim.dimensions)
        out.append(_Shape(prim.kind, pose, dims, HAND))
    return out


def render_depth(model: HandModel, theta, intrinsics: Intrinsics = KINECT_V1) -> np.ndarray:
    """The posed model alone as a depth image (H, W) float32 mm; 0 where no primitive is hit.

    ``theta`` is one pose (21 values or a name-keyed mapping), checked against the ranges.
    """
    arr, _ = prepare_theta(theta)
    frames = model.frames_batch(arr[None])[0]
    return cast(hand_shapes(model, frames), intrinsics)[0]


# -- the Kinect v1 effects and the scene around the hand ----------------------------------------
@dataclass(frozen=True)
class KinectNoise:
    """Kinect v1 sensor effects, and the scene that surrounds the hand.

    Sensor: axial noise ``sigma = 1.2 + 1.9 (z - 0.4)^2`` mm with z in m (Nguyen et al. 2012),
    disparity quantised in steps of ``disparity_step_px`` (depth = f b / disparity, so the step in
    depth grows with z^2: about 1 mm at 0.6 m, 3 mm at 1 m), the projector's shadow (the projector
    sits ``baseline_mm`` to the camera's right, so surfaces it cannot light, just left of near
    objects, read 0), ragged holes at silhouette edges, scattered dropped pixels and the usable
    range. Scene: a forearm from the wrist running off the image, a torso-like ellipsoid beside
    and about as near as the hand, and a wall behind (``wall_mm`` None: none).
    """

    # sensor effects
    axial_noise: bool = True
    quantise: bool = True
    disparity_step_px: float = 1.0 / 8.0
    baseline_mm: float = 75.0
    shadow: bool = True
    edge_jump_mm: float = 30.0
    edge_hole_probability: float = 0.5
    speckle_probability: float = 0.002
    min_range_mm: float = 400.0
    max_range_mm: float = 4000.0
    # scene
    forearm: bool = True
    forearm_length_mm: float = 600.0
    forearm_radii_mm: tuple[float, float] = (30.0, 19.0)  # across the palm, along its normal
    torso: bool = True
    torso_radii_mm: tuple[float, float, float] = (180.0, 280.0, 110.0)
    #: torso centre relative to the mean wrist position of a recording, world frame (mm)
    torso_offset_mm: tuple[float, float, float] = (260.0, -220.0, -150.0)
    wall_mm: float | None = 1800.0
    wall_tilt_deg: float = 12.0

    def sensor_free(self) -> KinectNoise:
        """The same scene without any sensor effect (exact depth, no holes)."""
        return replace(
            self,
            axial_noise=False,
            quantise=False,
            shadow=False,
            edge_hole_probability=0.0,
            speckle_probability=0.0,
        )

    @staticmethod
    def axial_sigma_mm(z_mm: np.ndarray) -> np.ndarray:
        """Axial noise sigma (mm) at depth z (mm): 1.2 + 1.9 (z/1000 - 0.4)^2 * 1000 / 1000."""
        zm = np.asarray(z_mm, dtype=np.float32) * np.float32(1e-3) - np.float32(0.4)
        return np.float32(1.2) + np.float32(1.9) * zm * zm

    def apply(self, depth: np.ndarray, intr: Intrinsics, rng: np.random.Generator) -> np.ndarray:
        """The sensor effects applied to an exact depth image (H, W) mm; returns a new image."""
        z = np.asarray(depth, dtype=np.float32)
        valid = z > 0
        drop = ~valid
        if self.shadow:
            drop |= self.shadow_mask(z, intr)
        if self.edge_hole_probability > 0:
            edges = _silhouette_edges(z, self.edge_jump_mm)
            ring = edges.copy()
            ring[1:] |= edges[:-1]
            ring[:-1] |= edges[1:]
            ring[:, 1:] |= edges[:, :-1]
            ring[:, :-1] |= edges[:, 1:]
            at = np.flatnonzero(ring)
            p = np.where(edges.ravel()[at], np.float32(1), np.float32(0.5))
            p *= np.float32(self.edge_hole_probability)
            drop.ravel()[at[rng.random(len(at), dtype=np.float32) < p]] = True
        out = z
        if self.axial_noise:
            noise = rng.standard_normal(z.shape, dtype=np.float32)
            out = z + self.axial_sigma_mm(z) * noise
        if self.quantise:
            fb = np.float32(intr.fx * self.baseline_mm)
            step = np.float32(self.disparity_step_px)
            disparity = fb / np.maximum(out, np.float32(1))
            q = np.maximum(np.rint(disparity / step), np.float32(1)) * step
            out = fb / q
        elif out is z:
            out = z.copy()
        if self.speckle_probability > 0:
            n = rng.binomial(z.size, self.speckle_probability)
            drop.ravel()[rng.integers(0, z.size, n)] = True
        out[drop | (out < self.min_range_mm) | (out > self.max_range_mm)] = 0.0
        return out

    def shadow_mask(self, depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
        """(H, W) bool: pixels the projector cannot light (it sits baseline_mm along +X).

        A pixel u (depth z) is in shadow when some pixel u' > u on its row holds a point nearer
        than the segment from the pixel's point to the projector; on a rectified row that is
        ``f b / z(u') - u' > f b / z(u) - u``, so one reversed running maximum per row decides.
        """
        z = np.asarray(depth, dtype=np.float32)
        fb = np.float32(intr.fx * self.baseline_mm)
        with np.errstate(divide="ignore"):
            h = np.where(z > 0, fb / np.maximum(z, 1.0), 0.0).astype(np.float32)
        h -= np.arange(z.shape[1], dtype=np.float32)[None, :]
        right_max = np.maximum.accumulate(h[:, ::-1], axis=1)[:, ::-1]
        shadow = np.zeros(z.shape, dtype=bool)
        shadow[:, :-1] = right_max[:, 1:] > h[:, :-1] + np.float32(0.5)
        return shadow & (z > 0)


def _silhouette_edges(z: np.ndarray, jump_mm: float) -> np.ndarray:
    """Pixels with a reading next to a depth jump or to a pixel without reading."""
    valid = z > 0
    edge = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        a = np.swapaxes(z, 0, axis)
        e = np.swapaxes(edge, 0, axis)
        v = np.swapaxes(valid, 0, axis)
        jump = (np.abs(a[1:] - a[:-1]) > jump_mm) | (v[1:] != v[:-1])
        e[1:] |= jump
        e[:-1] |= jump
    return edge & valid


class SceneRenderer:
    """Renders the hand with its forearm, torso and wall for one model and one camera."""

    def __init__(
        self,
        model: HandModel,
        intrinsics: Intrinsics = KINECT_V1,
        noise: KinectNoise | None = None,
    ):
        self.model = model
        self.intrinsics = intrinsics
        self.noise = noise if noise is not None else KinectNoise()
        self._wall = None
        self._background: tuple | None = None  # (torso centre, depth, labels): the static part

    def forearm_shapes(self, palm_frame: np.ndarray) -> list[_Shape]:
        """The forearm (camera frame): from 10 mm inside the palm along the wrist's -y."""
        n = self.noise
        if not n.forearm:
            return []
        along = np.eye(4)
        along[1, 3] = 10.0 - n.forearm_length_mm / 2
        pose = _WORLD_TO_CAMERA @ palm_frame @ along @ _Z_TO_Y
        rx, ry = n.forearm_radii_mm
        return [_Shape("cylinder", pose, (rx, ry, n.forearm_length_mm), FOREARM)]

    def background(self, torso_centre: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The static scene: torso and wall, depth (inf = nothing) and labels (cached)."""
        key = None if torso_centre is None else tuple(np.asarray(torso_centre, dtype=float))
        if self._background is not None and self._background[0] == key:
            return self._background[1], self._background[2]
        shapes = []
        if self.noise.torso and torso_centre is not None:
            pose = np.eye(4)
            pose[:3, 3] = np.asarray(torso_centre, dtype=float) * [1.0, -1.0, -1.0]
            shapes.append(_Shape("ellipsoid", pose, tuple(self.noise.torso_radii_mm), TORSO))
        depth, lab = cast(shapes, self.intrinsics, labels=True)
        empty = depth == 0
        if self.noise.wall_mm is not None:
            depth[empty] = self.wall_depth()[empty]
            lab[empty] = WALL
        else:
            depth[empty] = np.inf
        self._background = (key, depth, lab)
        return depth, lab

    def wall_depth(self) -> np.ndarray:
        """The wall's depth at every pixel (cached): a plane at wall_mm, tilted about y."""
        if self._wall is None:
            ru, rv = _ray_grid(self.intrinsics)
            a = np.deg2rad(self.noise.wall_tilt_deg)
            normal = np.array([np.sin(a), 0.0, np.cos(a)])
            denom = normal[0] * ru[None, :] + normal[1] * rv[:, None] + normal[2]
            self._wall = (self.noise.wall_mm * normal[2] / denom).astype(np.float32)
        return self._wall

    def torso_centre(self, thetas: np.ndarray, rng: np.random.Generator | None = None):
        """Where the torso stands for a motion: beside its mean wrist, jittered by ``rng``."""
        centre = np.asarray(thetas, dtype=float).reshape(-1, N_PARAMETERS)[:, :3].mean(axis=0)
        centre = centre + np.asarray(self.noise.torso_offset_mm)
        if rng is not None:
            centre = centre + rng.uniform([-30, -40, -40], [30, 40, 60])
        return centre

    def render(
        self,
        theta,
        torso_centre: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        labels: bool = False,
        frames: np.ndarray | None = None,
    ):
        """One frame: depth (H, W) float32 mm with the sensor effects if ``rng`` is given.

        With ``labels`` also returns what each pixel of the exact image shows (HAND, FOREARM,
        TORSO, WALL or NOTHING) before any sensor effect.
        """
        if frames is None:
            arr, _ = prepare_theta(theta)
            frames = self.model.frames_batch(arr[None])[0]
        shapes = hand_shapes(self.model, frames) + self.forearm_shapes(frames[0])
        depth, lab = cast(shapes, self.intrinsics, labels, self.background(torso_centre))
        if rng is not None:
            depth = self.noise.apply(depth, self.intrinsics, rng)
        return (depth, lab) if labels else depth


# -- scripted motions ---------------------------------------------------------------------------
Motion = Callable[..., np.ndarray]

_OPEN = {
    "mcp_z_T": -35.0, "mcp_x_T": 10.0, "dip_T": 5.0,
    "mcp_z_I": -8.0, "mcp_z_R": 6.0, "mcp_z_L": 12.0,
    "mcp_x_I": 5.0, "mcp_x_M": 5.0, "mcp_x_R": 5.0, "mcp_x_L": 5.0,
    "pip_I": 5.0, "pip_M": 5.0, "pip_R": 5.0, "pip_L": 5.0,
}  # fmt: skip
_FIST = {
    "mcp_z_T": -15.0, "mcp_x_T": 55.0, "dip_T": 60.0,
    "mcp_z_I": 0.0, "mcp_z_R": 0.0, "mcp_z_L": 0.0,
    "mcp_x_I": 85.0, "mcp_x_M": 88.0, "mcp_x_R": 88.0, "mcp_x_L": 88.0,
    "pip_I": 100.0, "pip_M": 105.0, "pip_R": 105.0, "pip_L": 100.0,
}  # fmt: skip


def _pose(values: dict[str, float], n: int) -> np.ndarray:
    out = np.zeros((n, N_PARAMETERS))
    for name, v in values.items():
        out[:, INDEX[name]] = v
    return out


def _base(n: int, rng: np.random.Generator) -> np.ndarray:
    """The hand held up in front of the camera, palm to the sensor, slightly jittered."""
    theta = np.zeros((n, N_PARAMETERS))
    theta[:, :3] = [-120.0, -90.0, -650.0] + rng.uniform([-30, -20, -60], [30, 20, 60])
    theta[:, INDEX["pitch"]] = rng.uniform(0.0, 15.0)
    theta[:, INDEX["roll"]] = rng.uniform(-10.0, 10.0)
    return theta


def _cycle(n: int, fps: float, period_s: float, rng: np.random.Generator) -> np.ndarray:
    """0 .. 1 .. 0 once per period (smooth), starting at a random phase near 0."""
    t = np.arange(n) / fps
    phase = rng.uniform(0.0, 0.1)
    return 0.5 - 0.5 * np.cos(2 * np.pi * (t / period_s + phase))


def _blend(a: dict, b: dict, w: np.ndarray) -> np.ndarray:
    pa, pb = _pose(a, len(w)), _pose(b, len(w))
    return pa + (pb - pa) * w[:, None]


def _finish(theta: np.ndarray) -> np.ndarray:
    return prepare_thetas(theta, clamp=True)[0]


def open_to_fist(n_frames: int, seed: int = 0, fps: float = 30.0) -> np.ndarray:
    """The open hand closes to a fist and opens again, once every 3 s."""
    rng = np.random.default_rng(seed)
    theta = _base(n_frames, rng)
    w = _cycle(n_frames, fps, 3.0, rng)
    theta[:, 6:] = _blend(_OPEN, _FIST, w)[:, 6:]
    return _finish(theta)


def pointing(n_frames: int, seed: int = 0, fps: float = 30.0) -> np.ndarray:
    """The index points while the other fingers stay curled; the wrist sways."""
    rng = np.random.default_rng(seed)
    theta = _base(n_frames, rng)
    point = dict(_FIST, mcp_x_I=0.0, pip_I=0.0, mcp_z_I=-5.0)
    theta[:, 6:] = _pose(point, n_frames)[:, 6:]
    t = np.arange(n_frames) / fps
    theta[:, INDEX["yaw"]] = 20.0 * np.sin(2 * np.pi * t / 4.0)
    theta[:, INDEX["roll"]] += 15.0 * np.sin(2 * np.pi * t / 3.0 + 1.0)
    theta[:, INDEX["mcp_x_I"]] = 20.0 * _cycle(n_frames, fps, 2.0, rng)
    return _finish(theta)


def pinch(n_frames: int, seed: int = 0, fps: float = 30.0) -> np.ndarray:
    """Thumb and index close on each other and part again, once every 2.5 s."""
    rng = np.random.default_rng(seed)
    theta = _base(n_frames, rng)
    closed = dict(
        _OPEN, mcp_x_T=45.0, mcp_z_T=-20.0, dip_T=25.0, mcp_x_I=40.0, pip_I=45.0, mcp_z_I=-4.0
    )
    theta[:, 6:] = _blend(_OPEN, closed, _cycle(n_frames, fps, 2.5, rng))[:, 6:]
    return _finish(theta)


def wrist_rotation(n_frames: int, seed: int = 0, fps: float = 30.0) -> np.ndarray:
    """The open hand turns: roll in the image plane, pitch turning the palm aside, some yaw."""
    rng = np.random.default_rng(seed)
    theta = _base(n_frames, rng)
    theta[:, 6:] = _pose(_OPEN, n_frames)[:, 6:]
    t = np.arange(n_frames) / fps
    theta[:, INDEX["roll"]] = 35.0 * np.sin(2 * np.pi * t / 4.0)
    theta[:, INDEX["pitch"]] = 60.0 * _cycle(n_frames, fps, 3.0, rng)
    theta[:, INDEX["yaw"]] = 20.0 * np.sin(2 * np.pi * t / 5.0 + 0.5)
    return _finish(theta)


# sub-ranges for the random walk's global motion (the palm stays roughly towards the camera)
_WALK_RANGES = {"yaw": (-35.0, 35.0), "pitch": (0.0, 60.0), "roll": (-30.0, 50.0)}


def random_walk(n_frames: int, seed: int = 0, fps: float = 30.0) -> np.ndarray:
    """A smooth random walk of every parameter inside its range (positions in a box)."""
    rng = np.random.default_rng(seed)
    base = _base(1, rng)[0]
    lo, hi = LOWER.copy(), UPPER.copy()
    lo[:3], hi[:3] = base[:3] - [60, 40, 80], base[:3] + [60, 40, 80]
    for name, (a, b) in _WALK_RANGES.items():
        lo[INDEX[name]], hi[INDEX[name]] = a, b
    # low-pass noise, squashed into (0, 1) so every value stays strictly inside its range
    raw = gaussian_filter1d(
        rng.standard_normal((n_frames + 60, N_PARAMETERS)), sigma=0.4 * fps, axis=0
    )
    raw = raw[30 : 30 + n_frames] / max(raw.std(), 1e-9)
    w = 1.0 / (1.0 + np.exp(-1.2 * raw))
    return _finish(lo + (hi - lo) * w)


MOTIONS: dict[str, Motion] = {
    "open_to_fist": open_to_fist,
    "pointing": pointing,
    "pinch": pinch,
    "wrist_rotation": wrist_rotation,
    "random_walk": random_walk,
}
DEFAULT_MOTION = "open_to_fist"


def motion_thetas(
    motion: str | Motion | np.ndarray, n_frames: int, seed: int = 0, fps: float = 30.0
):
    """The (n, 21) poses of a motion given by name (a key of MOTIONS), as a function, or as
    the poses themselves (an (n, 21) array, e.g. an animation's frames)."""
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if isinstance(motion, np.ndarray):
        if len(motion) != n_frames:
            raise ValueError(f"{len(motion)} poses given for {n_frames} frames")
        return prepare_thetas(motion)[0]
    if isinstance(motion, str):
        if motion not in MOTIONS:
            raise ValueError(f"unknown motion {motion!r}; choose one of {', '.join(MOTIONS)}")
        motion = MOTIONS[motion]
    return prepare_thetas(motion(n_frames, seed, fps=fps))[0]


class SyntheticScene:
    """One synthetic recording's worth of frames, rendered on demand.

    The poses come from the motion; the torso stands beside their mean wrist (jittered by the
    seed); frame k's sensor noise is seeded by (seed, k), so a frame is the same every time it is
    rendered, in whatever order.
    """

    def __init__(
        self,
        motion: str | Motion | np.ndarray = DEFAULT_MOTION,
        n_frames: int = 90,
        seed: int = 0,
        intrinsics: Intrinsics = KINECT_V1,
        noise: bool | KinectNoise = True,
        fps: float = 30.0,
        model: HandModel | None = None,
    ):
        self.model = model or HandModel()
        self.seed = int(seed)
        self.fps = float(fps)
        self.intrinsics = intrinsics
        self.thetas = motion_thetas(motion, n_frames, seed, fps)
        if isinstance(noise, KinectNoise):
            effects = noise
        else:
            effects = KinectNoise() if noise else KinectNoise().sensor_free()
        self.renderer = SceneRenderer(self.model, intrinsics, effects)
        self.torso = self.renderer.torso_centre(self.thetas, np.random.default_rng([seed, 1]))
        self._frames = self.model.frames_batch(self.thetas)

    def __len__(self) -> int:
        return len(self.thetas)

    @property
    def timestamps(self) -> np.ndarray:
        return np.arange(len(self)) / self.fps

    def depth(self, k: int) -> np.ndarray:
        """Frame k: (H, W) float32 mm, rounded to whole mm as a recording stores it."""
        rng = np.random.default_rng([self.seed, 2, k])
        d = self.renderer.render(self.thetas[k], self.torso, rng, frames=self._frames[k])
        return np.rint(d)


def synthesize(
    motion: str | Motion | np.ndarray = DEFAULT_MOTION,
    n_frames: int = 90,
    seed: int = 0,
    intrinsics: Intrinsics = KINECT_V1,
    noise: bool | KinectNoise = True,
    fps: float = 30.0,
    model: HandModel | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, np.ndarray]:
    """A synthetic recording: the arrays :func:`save_recording` takes.

    ``motion`` is a motion's name (a key of MOTIONS), a function ``(n_frames, seed, fps)`` of
    the poses, or the poses themselves, an (n_frames, 21) array.
    Returns ``depth`` (N, H, W) uint16 mm, ``intrinsics`` (the object), ``timestamps`` (N,) s and
    ``theta`` (N, 21) ground truth. ``noise`` True uses :class:`KinectNoise` defaults, False the
    same scene without sensor effects, or pass a :class:`KinectNoise`. ``progress(1)`` is called
    after each frame.
    """
    scene = SyntheticScene(motion, n_frames, seed, intrinsics, noise, fps, model)
    depth = np.empty((n_frames, *intrinsics.shape), dtype=np.uint16)
    for k in range(n_frames):
        depth[k] = np.clip(scene.depth(k), 0, 65535)
        if progress is not None:
            progress(1)
    return {
        "depth": depth,
        "intrinsics": intrinsics,
        "timestamps": scene.timestamps,
        "theta": scene.thetas,
    }
