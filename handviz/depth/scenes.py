"""Randomised scenes: a hand in the kinds of rooms real depth sensors see, with per-pixel labels.

The development set of segmentation and fitting (``handviz synth --scene random``, the
benchmarks). Each scene is drawn from a seeded generator and varies what real frames vary:

- the kind of view (:data:`SCENE_KINDS`): a hand raised beside the body (``frontal``), an arm
  seen from the side with the forearm running down off the image (``side``), an arm pointing
  at the camera (``reach``), a hand in front of the torso (``across``), both arms in view
  (``two_arms``), a hand holding a bottle, mug, ball or box (``held_object``), and a
  head-mounted camera looking down at hands over a table with clutter (``egocentric``);
- the hand: right or left, its orientation (palm, edge or back to the sensor), the fingers
  (natural poses and grasps), its size, and its look (rounded fingertips, thicker or thinner
  phalanges and palm than the model's own primitives);
- the body: torso and head at various distances and turns, upper arm and forearm joined at a
  bent wrist, a second arm;
- the room: a wall at some distance or none, a table with clutter;
- the sensor: Kinect v1, a short-range structured-light camera (SR305-like) or a time-of-flight
  camera (Azure-like), with their noise, holes, shadows and flying pixels; the hand 0.3 to 1.2 m
  away.

Labels (:data:`handviz.depth.labels.LABEL_CLASSES`): 0 background (nothing, wall, table), 1
hand, 2 arm, 3 body, 4 object, per pixel of the exact image before sensor effects.
``target`` is the mask of the hand whose pose the scene gives (in ``two_arms`` the other hand
is labelled hand too; the posed one is the nearer).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from handviz.depth.camera import KINECT_V1, SR305, Intrinsics
from handviz.depth.labels import ARM, BACKGROUND, BODY, HAND, OBJECT
from handviz.depth.synthetic import KinectNoise, _Shape, cast
from handviz.model import HandModel
from handviz.model.fingers import FINGER_TABLE
from handviz.model.orientation import exact_palm_angles
from handviz.model.parameters import (
    FINGER_ANGLES,
    INDEX,
    LOWER,
    N_PARAMETERS,
    ORIENTATION,
    UPPER,
)
from handviz.model.presets import preset_theta

#: The kinds of view, with their share of a random set.
SCENE_KINDS: dict[str, float] = {
    "frontal": 0.2,
    "side": 0.15,
    "reach": 0.1,
    "across": 0.1,
    "two_arms": 0.15,
    "held_object": 0.15,
    "egocentric": 0.15,
}
# internal labels while casting (stored as one of the five above)
_OTHER_HAND = 10

_WORLD_TO_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])
_X_MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])
_Z_TO_Y = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])  # Rx(-90 deg)


@dataclass(frozen=True)
class Sensor:
    """A depth camera of the set: its intrinsics and its effects."""

    name: str
    intrinsics: Intrinsics
    noise: KinectNoise
    #: a time-of-flight camera mixes depths at silhouette edges ("flying pixels")
    flying_pixels: float = 0.0


_STRUCTURED = KinectNoise(forearm=False, torso=False, wall_mm=None)
SENSORS: dict[str, Sensor] = {
    "kinect_v1": Sensor("kinect_v1", KINECT_V1, replace(_STRUCTURED, min_range_mm=450.0)),
    "sr305": Sensor(
        "sr305",
        SR305,
        replace(
            _STRUCTURED,
            min_range_mm=200.0,
            max_range_mm=1500.0,
            disparity_step_px=1.0 / 16.0,
            baseline_mm=25.0,
            edge_hole_probability=0.3,
        ),
    ),
    "azure": Sensor(
        "azure",
        Intrinsics(504.0, 504.0, 320.0, 288.0, 640, 576),
        replace(
            _STRUCTURED,
            quantise=False,
            shadow=False,
            min_range_mm=250.0,
            max_range_mm=3800.0,
            edge_hole_probability=0.15,
        ),
        flying_pixels=0.5,
    ),
}


@dataclass
class Scene:
    """One rendered scene: depth (H, W) float32 mm (0 = no reading), labels (H, W) uint8, the
    posed hand's mask and pose, and what was drawn."""

    depth: np.ndarray
    labels: np.ndarray
    target: np.ndarray
    theta: np.ndarray
    side: str
    kind: str
    sensor: Sensor
    scale: float
    info: dict = field(default_factory=dict)

    @property
    def intrinsics(self) -> Intrinsics:
        return self.sensor.intrinsics

    def frame(self, index: int = 0, timestamp: float = 0.0):
        """The scene as a :class:`~handviz.depth.frames.DepthFrame` (with its pose)."""
        from handviz.depth.frames import DepthFrame

        return DepthFrame(self.depth, self.intrinsics, timestamp, index, self.theta)

    def model(self) -> HandModel:
        """The hand model of the posed hand (side and size as drawn)."""
        return HandModel(side=self.side).with_scale(self.scale)

    def meta(self) -> dict:
        """What a recording stores of the scene."""
        return {
            "kind": self.kind,
            "side": self.side,
            "sensor": self.sensor.name,
            "scale": round(self.scale, 4),
            **self.info,
        }


# -- shapes -----------------------------------------------------------------------------------


def _pose(rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = position
    return out


def _towards(direction: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``direction`` (any roll)."""
    z = np.asarray(direction, dtype=float)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _capsule(a: np.ndarray, b: np.ndarray, radii: tuple[float, float], label: int) -> list:
    """A limb from world point a to b: an elliptic cylinder with rounded ends (world frame)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rot = _towards(b - a)
    length = float(np.linalg.norm(b - a))
    mid = _pose(rot, (a + b) / 2)
    r = float(np.mean(radii))
    return [
        ("cylinder", mid, (radii[0], radii[1], length), label),
        ("ellipsoid", _pose(rot, a), (radii[0], radii[1], r), label),
        ("ellipsoid", _pose(rot, b), (radii[0], radii[1], r), label),
    ]


def _in_camera(shapes: list) -> list[_Shape]:
    return [
        _Shape(kind, _WORLD_TO_CAMERA @ pose, dims, label) for kind, pose, dims, label in shapes
    ]


def _hand_shapes(model: HandModel, theta: np.ndarray, look: dict, label: int) -> list:
    """The posed hand as world shapes, with the scene's look (radii, rounded tips, palm)."""
    frames = model.frames_batch(theta[None])[0]
    out = []
    for prim in model.primitives():
        pose = frames[model.segment_names.index(prim.segment)] @ prim.rest_transform
        if prim.kind == "box":
            ex, ey, ez = prim.dimensions
            ex, ez = ex * look["palm_width"], ez * look["palm_thickness"]
            if not look.get("round_palm"):
                out.append(("box", pose, (ex, ey, ez), label))
                continue
            # a real palm's edges curve away: a box a little smaller inside an ellipsoid that
            # rounds its outline and its faces, and for the big box the balls of the thumb
            # and the little finger on the palm side
            out.append(("box", pose, (ex * 0.9, ey * 0.95, ez * 0.8), label))
            out.append(("ellipsoid", pose, (ex * 0.58, ey * 0.56, ez * 0.62), label))
            if ex > 40.0:
                for side, rx in ((1.0, 18.0), (-1.0, 14.0)):
                    at = pose @ np.array([side * ex * 0.3, -ey * 0.2, ez * 0.35, 1.0])
                    dims = (rx * look["radius"], 26.0, 10.0 * look["palm_thickness"])
                    out.append(("ellipsoid", _pose(pose[:3, :3], at[:3]), dims, label))
            continue
        radius, height = prim.dimensions
        radius *= look["radius"]
        out.append(("cylinder", pose, (radius, radius, height), label))
        if look["round_tips"] and prim.segment.endswith("distal"):
            tip = pose @ np.array([0.0, 0.0, height / 2, 1.0])
            out.append(("ellipsoid", _pose(pose[:3, :3], tip[:3]), (radius,) * 3, label))
    return out


# -- poses ------------------------------------------------------------------------------------

_ANGLES = np.arange(N_PARAMETERS)[ORIENTATION]
_FINGERS = np.arange(N_PARAMETERS)[FINGER_ANGLES]


def theta_for(rotation: np.ndarray, wrist: np.ndarray) -> np.ndarray | None:
    """The pose whose palm has this world rotation and wrist position (fingers at 0), or None
    if no yaw, pitch and roll inside their ranges give it (the palm's ranges are limited)."""
    angles = exact_palm_angles(Rotation.from_matrix(rotation))
    if angles is None:
        return None
    theta = np.zeros(N_PARAMETERS)
    theta[:3] = wrist
    theta[_ANGLES] = angles
    return theta


_NATURAL = ("open hand", "fist", "pointing", "pinch", "OK")


def natural_fingers(rng: np.random.Generator) -> np.ndarray:
    """Finger angles (15,) of a natural hand: a preset, blended towards another, jittered."""
    a, b = rng.choice(len(_NATURAL), size=2)
    blend = rng.uniform(0.0, 0.6)
    fingers = (1 - blend) * preset_theta(_NATURAL[a]) + blend * preset_theta(_NATURAL[b])
    fingers = fingers[FINGER_ANGLES] + rng.normal(0.0, 8.0, 15)
    if rng.random() < 0.25:  # sometimes anything inside the ranges
        fingers = rng.uniform(LOWER[_FINGERS], UPPER[_FINGERS])
    return np.clip(fingers, LOWER[_FINGERS], UPPER[_FINGERS])


def grasp_fingers(rng: np.random.Generator, closure: float) -> np.ndarray:
    """Finger angles (15,) closed around an object (``closure`` 0 open .. 1 tight)."""
    theta = np.zeros(N_PARAMETERS)
    for f in FINGER_TABLE:
        if f.letter == "T":
            theta[INDEX[f.mcp_x]] = rng.uniform(15, 45) * (0.5 + closure)
            theta[INDEX[f.mcp_z]] = -rng.uniform(40, 75)
            theta[INDEX[f.flexion]] = rng.uniform(10, 40) * (0.5 + closure)
        else:
            theta[INDEX[f.mcp_x]] = rng.uniform(30, 60) * (0.6 + 0.6 * closure)
            theta[INDEX[f.mcp_z]] = 0.0
            theta[INDEX[f.flexion]] = rng.uniform(40, 80) * (0.6 + 0.6 * closure)
    return np.clip(theta[FINGER_ANGLES], LOWER[_FINGERS], UPPER[_FINGERS])


def _rot(axis: str, degrees: float) -> np.ndarray:
    return Rotation.from_euler(axis, degrees, degrees=True).as_matrix()


def _jitter(rng: np.random.Generator, degrees: float) -> np.ndarray:
    return Rotation.from_rotvec(rng.normal(0.0, np.deg2rad(degrees), 3)).as_matrix()


# -- the generator ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneOptions:
    """What a random set draws from (the defaults: every kind, both sides, every sensor)."""

    kinds: tuple[str, ...] = tuple(SCENE_KINDS)
    sides: tuple[str, ...] = ("right", "left")
    sensors: tuple[str, ...] = tuple(SENSORS)
    distance_mm: tuple[float, float] = (300.0, 1200.0)
    scale: tuple[float, float] = (0.94, 1.06)
    #: a hand must show at least this share of its pixels unoccluded and this many pixels
    min_visible: float = 0.5
    min_pixels: int = 250

    def __post_init__(self) -> None:
        for kind in self.kinds:
            if kind not in SCENE_KINDS:
                raise ValueError(f"unknown scene kind {kind!r}; kinds are {', '.join(SCENE_KINDS)}")
        for name in self.sensors:
            if name not in SENSORS:
                raise ValueError(f"unknown sensor {name!r}; sensors are {', '.join(SENSORS)}")
        for side in self.sides:
            if side not in ("right", "left"):
                raise ValueError(f"unknown side {side!r}; sides are right and left")


def random_scene(
    rng: np.random.Generator,
    options: SceneOptions | None = None,
    kind: str | None = None,
) -> Scene:
    """One random scene (see the module's docstring); ``kind`` fixes the kind of view."""
    options = options or SceneOptions()
    if kind is None:
        weights = np.array([SCENE_KINDS[k] for k in options.kinds])
        kind = str(rng.choice(options.kinds, p=weights / weights.sum()))
    elif kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; kinds are {', '.join(SCENE_KINDS)}")
    for _ in range(200):
        scene = _try_scene(rng, options, kind)
        if scene is not None:
            return scene
    raise RuntimeError(f"no visible hand in 200 tries of a {kind!r} scene")  # pragma: no cover


def _try_scene(rng: np.random.Generator, options: SceneOptions, kind: str) -> Scene | None:
    side = str(rng.choice(options.sides))
    scale = float(rng.uniform(*options.scale))
    lo, hi = options.distance_mm
    distance = float(rng.uniform(lo, hi))
    # a sensor that sees that near (Kinect v1 starts at about 0.5 m)
    names = [n for n in options.sensors if SENSORS[n].noise.min_range_mm < distance - 60]
    if not names:
        return None
    sensor = SENSORS[str(rng.choice(names))]
    layout = _LAYOUTS[kind](rng, distance)
    if layout is None:
        return None
    rotation, wrist, fingers, extra = layout
    theta = theta_for(rotation, wrist)
    if theta is None:
        return None
    theta[FINGER_ANGLES] = fingers
    model = HandModel().with_scale(scale)
    look = {
        "radius": float(rng.uniform(0.9, 1.2)),
        "palm_width": float(rng.uniform(0.95, 1.1)),
        "palm_thickness": float(rng.uniform(0.9, 1.35)),
        "round_tips": bool(rng.random() < 0.7),
        "round_palm": bool(rng.random() < 0.7),
    }
    shapes = _hand_shapes(model, theta, look, HAND)
    frames = model.frames_batch(theta[None])[0]
    shapes += _arm(rng, frames[0], extra, scale)
    shapes += extra.get("shapes", [])
    shapes += _room(rng, distance, extra)
    if side == "left":  # the whole scene mirrored: a left hand posed with x negated
        shapes = [(k, _X_MIRROR @ pose @ _X_MIRROR, dims, label) for k, pose, dims, label in shapes]
        theta[0] = -theta[0]
    camera_shapes = _in_camera(shapes)
    intr = sensor.intrinsics
    # the hand in view: at most one of its joints beyond the image's edge (a real user's hand
    # may be cut by the edge too, but then no method sees the hand)
    joints = HandModel(side=side).with_scale(scale).forward(theta).joint_array
    u = intr.fx * joints[:, 0] / -joints[:, 2] + intr.cx
    v = intr.fy * -joints[:, 1] / -joints[:, 2] + intr.cy
    outside = (u < 0) | (u >= intr.width) | (v < 0) | (v >= intr.height) | (joints[:, 2] >= 0)
    if outside.sum() > 1:
        return None
    exact, lab = cast(camera_shapes, intr, labels=True)
    # how much of the hand is hidden (by its object, the other arm, the body)
    alone, _ = cast([s for s in camera_shapes if s.label == HAND], intr)
    target = lab == HAND
    if target.sum() < options.min_pixels or target.sum() < options.min_visible * (alone > 0).sum():
        return None
    depth = sensor.noise.apply(exact, intr, rng)
    if sensor.flying_pixels > 0:
        depth = _flying_pixels(depth, exact, rng, sensor.flying_pixels)
    if (target & (depth > 0)).sum() < options.min_pixels:
        return None
    labels = np.where(lab == _OTHER_HAND, HAND, lab).astype(np.uint8)
    info = {k: v for k, v in extra.items() if k != "shapes" and not k.startswith("_")}
    info["look"] = look
    return Scene(depth, labels, target, theta, side, kind, sensor, scale, info)


def _flying_pixels(
    depth: np.ndarray, exact: np.ndarray, rng: np.random.Generator, p: float
) -> np.ndarray:
    """Time of flight at a depth edge: a pixel that sees both surfaces reads in between."""
    out = depth.copy()
    z = exact
    edge = np.zeros(z.shape, dtype=bool)
    far = np.zeros(z.shape, dtype=np.float32)
    for axis in (0, 1):
        a = np.swapaxes(z, 0, axis)
        e = np.swapaxes(edge, 0, axis)
        f = np.swapaxes(far, 0, axis)
        jump = (np.abs(a[1:] - a[:-1]) > 40.0) & (a[1:] > 0) & (a[:-1] > 0)
        e[:-1] |= jump
        f[:-1] = np.where(jump, np.maximum(a[1:], a[:-1]), f[:-1])
    pick = edge & (out > 0) & (rng.random(z.shape) < p)
    mix = rng.uniform(0.1, 0.9, z.shape).astype(np.float32)
    out[pick] = (out + mix * (far - out))[pick]
    return out


# Each layout returns the palm's world rotation, the wrist, the finger angles and extras for the
# arm and the room: where the elbow goes (the forearm's direction from the wrist), where the
# shoulder goes from the elbow, the torso, objects. World frame: x right, y up, z towards the
# camera (the camera at the origin looks along -z). A right hand held up palm to the camera,
# fingers up, is the rest orientation; the person's body is then at +x of it.


def _frontal(rng, distance):
    rotation = (
        _rot("y", rng.uniform(-25, 70))
        @ _rot("x", rng.uniform(-35, 35))
        @ _rot("z", rng.uniform(-35, 50))
    )
    wrist = np.array([rng.uniform(-0.35, 0.25), rng.uniform(-0.25, 0.15), -1.0]) * distance
    wrist[2] = -distance
    extra = {"_forearm": -rotation[:, 1], "_upper": _unit([0.25, -0.2, -1.0]), "_torso": "shoulder"}
    return rotation, wrist, natural_fingers(rng), extra


def _side(rng, distance):
    # edge-on: the palm faces along x, fingers up; the forearm runs down and back off the image
    facing = rng.choice([-90.0, 90.0])
    rotation = _rot("y", facing + rng.uniform(-25, 25)) @ _rot("x", rng.uniform(-20, 25))
    wrist = np.array([rng.uniform(-0.2, 0.2), rng.uniform(0.0, 0.25), 0.0]) * distance
    wrist[2] = -distance
    forearm = _unit([rng.uniform(-0.15, 0.15), -1.0, rng.uniform(-0.5, 0.1)])
    extra = {
        "_forearm": forearm,
        "_upper": _unit([rng.uniform(-0.3, 0.3), -0.6, -0.5]),
        "_torso": "shoulder",
        "_turn": float(np.sign(facing)) * 90.0,
    }
    return rotation, wrist, natural_fingers(rng), extra


def _reach(rng, distance):
    # fingers towards the camera: the forearm points away from it
    rotation = (
        _rot("x", rng.uniform(55, 90))
        @ _rot("y", rng.uniform(-40, 40))
        @ _rot("z", rng.uniform(-30, 30))
    )
    wrist = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.2, 0.15), 0.0]) * distance
    wrist[2] = -distance
    extra = {
        "_forearm": _unit(-rotation[:, 1] + rng.normal(0, 0.15, 3)),
        "_upper": _unit([0.2, -0.3, -1.0]),
        "_torso": "shoulder",
    }
    return rotation, wrist, natural_fingers(rng), extra


def _across(rng, distance):
    # in front of the torso, palm to the camera or down, fingers across the body
    rotation = (
        _rot("z", rng.uniform(-40, 30))
        @ _rot("x", rng.uniform(-50, 20))
        @ _rot("y", rng.uniform(-30, 40))
    )
    wrist = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.25, 0.05), 0.0]) * distance
    wrist[2] = -distance
    extra = {
        "_forearm": _unit(-rotation[:, 1] + [-0.4, -0.4, -0.2]),
        "_upper": _unit([-0.3, 0.4, -0.8]),
        "_torso": "behind",
        "_behind": np.array([rng.uniform(-80, 80), -150.0, -rng.uniform(120.0, 300.0)]),
    }
    return rotation, wrist, natural_fingers(rng), extra


def _two_arms(rng, distance):
    rotation, wrist, fingers, extra = _frontal(rng, distance)
    # the other (left) hand: farther away and further along +x, beside the torso
    other = np.zeros(N_PARAMETERS)
    other_wrist = wrist + [rng.uniform(250, 450), rng.uniform(-150, 100), -rng.uniform(150, 400)]
    other_rot = _rot("y", rng.uniform(-40, 40)) @ _rot("z", rng.uniform(-30, 30))
    angles = theta_for(other_rot, other_wrist)
    if angles is None:
        return None
    other = angles
    other[FINGER_ANGLES] = natural_fingers(rng)
    # the other hand is a left hand: mirrored about its own wrist plane
    left = HandModel(side="left")
    look = {"radius": 1.0, "palm_width": 1.0, "palm_thickness": 1.0, "round_tips": True}
    shapes = _hand_shapes(left, other, look, _OTHER_HAND)
    palm = left.frames_batch(other[None])[0, 0]
    elbow = other_wrist + 250.0 * _unit(-palm[:3, 1] + [0.1, -0.3, -0.3])
    shapes += _capsule(other_wrist, elbow, (29.0, 22.0), ARM)
    shapes += _capsule(elbow, elbow + 280.0 * _unit([-0.2, 0.3, -0.9]), (40.0, 38.0), ARM)
    extra["shapes"] = shapes
    extra["other_hand_mm"] = round(float(np.linalg.norm(other_wrist - wrist)))
    return rotation, wrist, fingers, extra


def _held_object(rng, distance):
    base = _frontal if rng.random() < 0.6 else _side
    rotation, wrist, _, extra = base(rng, distance)
    kind = str(rng.choice(["bottle", "mug", "ball", "box"]))
    extra["object"] = kind
    extra["_grasp"] = kind
    return rotation, wrist, grasp_fingers(rng, rng.uniform(0.2, 0.8)), extra


def _egocentric(rng, distance):
    # a head-mounted camera looking down at a table: laid out in the room (level, y up), then
    # turned into the camera's frame by the head's pitch. The hand above the table in front of
    # the body, palm down (the back of the hand to the camera) or edge-on, holding something or
    # not; the forearm runs back towards the body, off the bottom of the image.
    down = rng.uniform(25.0, 60.0)
    room = _rot("x", down)  # room -> camera: looking down turns the room up in the image
    height = rng.uniform(420.0, 560.0)  # the eyes above the table top
    wrist_room = np.array(
        [rng.uniform(-250, 250), -height + rng.uniform(60, 260), -rng.uniform(280, 600)]
    )
    palm_room = _rot("y", rng.uniform(-50, 50)) @ _rot("x", -rng.uniform(60, 100))
    palm_room = palm_room @ _rot("y", rng.uniform(-40, 40))
    holding = rng.random() < 0.5
    extra = {
        "_forearm": room @ _unit([rng.uniform(-0.3, 0.3), -0.25, 1.0]),
        "_upper": room @ _unit([rng.uniform(-0.2, 0.2), 0.5, 0.8]),
        "_torso": None,
        "_table": {"room": room, "height": height},
        "holding": bool(holding),
        "head_down_deg": round(float(down), 1),
    }
    fingers = natural_fingers(rng)
    if holding:
        kind = str(rng.choice(["bottle", "mug", "ball", "box"]))
        extra["object"] = kind
        extra["_grasp"] = kind
        fingers = grasp_fingers(rng, rng.uniform(0.2, 0.8))
    return room @ palm_room, room @ wrist_room, fingers, extra


_LAYOUTS = {
    "frontal": _frontal,
    "side": _side,
    "reach": _reach,
    "across": _across,
    "two_arms": _two_arms,
    "held_object": _held_object,
    "egocentric": _egocentric,
}


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _arm(rng, palm: np.ndarray, extra: dict, scale: float) -> list:
    """Forearm from the wrist (bent by up to 30 degrees from the palm's axis), upper arm, torso,
    head, and a held object, as world shapes."""
    wrist = palm[:3, 3]
    along = _unit(-palm[:3, 1])  # the palm's axis, wrist to elbow
    forearm = _unit(extra["_forearm"])
    bend = np.degrees(np.arccos(np.clip(along @ forearm, -1, 1)))
    if bend > 35.0:  # the wrist bends this far at most: turn the forearm back towards the palm
        t = 35.0 / bend
        forearm = _unit((1 - t) * along + t * forearm)
    length = rng.uniform(230.0, 270.0) * scale
    elbow = wrist + (length + 15.0) * forearm
    start = wrist + 15.0 * forearm  # the forearm starts just inside the palm
    radii = (rng.uniform(25, 32) * scale, rng.uniform(19, 24) * scale)
    shapes = _capsule(start, elbow, radii, ARM)
    if rng.random() < 0.6:  # a sleeve from somewhere along the forearm up to the elbow
        cuff = start + rng.uniform(0.15, 0.8) * (elbow - start)
        loose = rng.uniform(1.1, 1.5)
        shapes += _capsule(cuff, elbow, (radii[0] * loose, radii[1] * loose), ARM)
    upper = _unit(extra["_upper"] + rng.normal(0, 0.15, 3))
    shoulder = elbow + rng.uniform(270, 310) * scale * upper
    upper_r = rng.uniform(36.0, 55.0) * scale  # bare, or in a sleeve
    shapes += _capsule(elbow, shoulder, (upper_r, upper_r * rng.uniform(0.85, 1.0)), ARM)
    torso = extra.get("_torso")
    if torso is not None:
        rot = _rot("y", extra.get("_turn", 0.0) + rng.uniform(-25, 25))
        if torso == "behind":  # the hand in front of the torso
            centre = wrist + extra["_behind"]
        else:  # the right shoulder's torso: to its medial side (+x facing the camera), below
            centre = shoulder + rot @ np.array([170.0, -230.0, -60.0])
        shapes += _body(rng, rot, centre)
    grasp = extra.get("_grasp")
    if grasp is not None:
        shapes += _object_in_hand(rng, palm, grasp, scale)
    return shapes


def _body(rng, rot: np.ndarray, centre: np.ndarray) -> list:
    """Torso with shoulders and folds of clothing, neck and head (nose, ears, hair)."""
    rx, ry, rz = rng.uniform(150, 190), rng.uniform(240, 290), rng.uniform(95, 125)
    shapes = [("ellipsoid", _pose(rot, centre), (rx, ry, rz), BODY)]
    for side in (-1.0, 1.0):  # shoulders
        at = centre + rot @ np.array([side * rx * 0.8, ry * 0.75, 0.0])
        shapes.append(("ellipsoid", _pose(rot, at), (70.0, 55.0, 60.0), BODY))
    for _ in range(int(rng.integers(2, 9))):  # folds: flat bumps on the front of the torso
        u, v = rng.uniform(-0.7, 0.7, 2)
        front = np.array([u * rx, v * ry, rz * np.sqrt(max(1 - u * u - v * v, 0.05))])
        fold = _pose(rot @ _rot("z", rng.uniform(0, 180)), centre + rot @ front)
        dims = (rng.uniform(40, 130), rng.uniform(15, 40), rng.uniform(6, 20))
        shapes.append(("ellipsoid", fold, dims, BODY))
    neck = centre + rot @ np.array([0.0, ry + 25.0, -10.0])
    shapes += _capsule(neck - rot[:, 1] * 40.0, neck + rot[:, 1] * 50.0, (48.0, 45.0), BODY)
    hx, hy, hz = rng.uniform(72, 85), rng.uniform(95, 115), rng.uniform(88, 100)
    head = neck + rot @ np.array([0.0, hy + 20.0, 10.0])
    shapes.append(("ellipsoid", _pose(rot, head), (hx, hy, hz), BODY))
    face = rot @ _rot("y", rng.uniform(-60, 60))  # where the face looks
    nose = head + face @ np.array([0.0, -10.0, hz - 5.0])
    shapes.append(("ellipsoid", _pose(face, nose), (13.0, 22.0, 20.0), BODY))
    for side in (-1.0, 1.0):
        ear = head + face @ np.array([side * (hx - 5.0), 0.0, 0.0])
        shapes.append(("ellipsoid", _pose(face, ear), (12.0, 28.0, 18.0), BODY))
    if rng.random() < 0.7:  # hair: a cap over the top and back of the head
        cap = head + face @ np.array([0.0, 25.0, -15.0])
        shapes.append(("ellipsoid", _pose(face, cap), (hx + 8, hy - 10, hz + 5), BODY))
    return shapes


def _object_in_hand(rng, palm: np.ndarray, kind: str, scale: float) -> list:
    """An object in the grasp: against the palm's inside (+z of the palm), across the fingers."""
    rot, origin = palm[:3, :3], palm[:3, 3]
    centre_local = np.array([5.0, 60.0 * scale, 0.0])
    if kind == "ball":
        r = rng.uniform(30, 50)
        centre = origin + rot @ (centre_local + [0, 0, 12 + r])
        return [("ellipsoid", _pose(rot, centre), (r, r, r), OBJECT)]
    if kind == "box":
        dims = (rng.uniform(50, 80), rng.uniform(90, 140), rng.uniform(40, 70))
        centre = origin + rot @ (centre_local + [0, 0, 12 + dims[2] / 2])
        tilt = rot @ _rot("z", 90) @ _jitter(rng, 8)
        return [("box", _pose(tilt, centre), dims, OBJECT)]
    r = rng.uniform(28, 40) if kind == "bottle" else rng.uniform(38, 45)
    h = rng.uniform(160, 230) if kind == "bottle" else rng.uniform(80, 100)
    centre = origin + rot @ (centre_local + [0, 0, 10 + r])
    # the axis across the palm (the palm's x), like a bottle held in a fist
    axis_rot = rot @ _rot("y", 90) @ _jitter(rng, 10)
    return [("cylinder", _pose(axis_rot, centre), (r, r, h), OBJECT)]


def _room(rng, distance: float, extra: dict) -> list:
    """Wall or none, and for head-mounted views a table with clutter, as world shapes."""
    shapes = []
    table = extra.get("_table")
    if table is not None:
        room, height = _pose(table["room"], np.zeros(3)), table["height"]
        near, far = rng.uniform(150.0, 300.0), rng.uniform(1100.0, 1600.0)
        top = np.array([rng.uniform(-150, 150), -height, -(near + far) / 2])
        size = (rng.uniform(1400, 2200), 40.0, far - near)
        things = [("box", _pose(np.eye(3), top - [0, 20, 0]), size, BACKGROUND)]
        for _ in range(int(rng.integers(3, 9))):
            spot = np.array([rng.uniform(-600, 600), -height, -rng.uniform(near + 100, far)])
            things += _clutter(rng, spot)
        shapes += [(k, room @ pose, d, label) for k, pose, d, label in things]
    elif rng.random() < 0.5:  # furniture in the room: a desk, a chair, a shelf
        for _ in range(int(rng.integers(1, 4))):
            at = np.array(
                [rng.uniform(-900, 900), rng.uniform(-700, -200), -distance - rng.uniform(100, 900)]
            )
            dims = (rng.uniform(200, 900), rng.uniform(30, 500), rng.uniform(200, 700))
            shapes.append(("box", _pose(_rot("y", rng.uniform(-40, 40)), at), dims, OBJECT))
    wall = rng.random()
    if wall < 0.6:
        at = distance + rng.uniform(600.0, 2500.0)
        tilt = _rot("y", rng.uniform(-30, 30))
        shapes.append(("box", _pose(tilt, [0.0, 0.0, -at - 20.0]), (8000, 8000, 40), BACKGROUND))
    return shapes


def _clutter(rng, spot: np.ndarray) -> list:
    """One thing standing on the table at ``spot`` (its base), in the room's frame."""
    kind = rng.choice(["box", "cylinder", "sphere", "bowl"])
    if kind == "box":
        d = (rng.uniform(40, 200), rng.uniform(30, 180), rng.uniform(40, 200))
        return [("box", _pose(_rot("y", rng.uniform(0, 90)), spot + [0, d[1] / 2, 0]), d, OBJECT)]
    if kind == "cylinder":
        r, h = rng.uniform(25, 60), rng.uniform(60, 250)
        return [("cylinder", _pose(_rot("x", 90), spot + [0, h / 2, 0]), (r, r, h), OBJECT)]
    if kind == "sphere":
        r = rng.uniform(25, 70)
        return [("ellipsoid", _pose(np.eye(3), spot + [0, r, 0]), (r, r, r), OBJECT)]
    r = rng.uniform(60, 110)  # a bowl: a flattened half-sphere
    return [("ellipsoid", _pose(np.eye(3), spot), (r, 0.6 * r, r), OBJECT)]


def random_scenes(
    n: int, seed: int = 0, options: SceneOptions | None = None, kind: str | None = None
):
    """``n`` scenes, scene k from the seeds (seed, k): the same every time, in any order."""
    for k in range(n):
        yield random_scene(np.random.default_rng([seed, k]), options, kind)


def scene_recording(
    n_frames: int,
    seed: int = 0,
    sensor: str = "kinect_v1",
    fps: float = 30.0,
    options: SceneOptions | None = None,
    progress=None,
) -> dict:
    """A recording of ``n_frames`` random scenes seen by one sensor: the arrays
    :func:`~handviz.depth.recordings.save_recording` takes (depth uint16 mm, intrinsics,
    timestamps, theta, labels) and ``scenes``, what each frame shows (kind, side, ...).
    ``progress(1)`` after each frame."""
    if sensor not in SENSORS:
        raise ValueError(f"unknown sensor {sensor!r}; sensors are {', '.join(SENSORS)}")
    options = replace(options or SceneOptions(), sensors=(sensor,))
    intr = SENSORS[sensor].intrinsics
    depth = np.empty((n_frames, *intr.shape), dtype=np.uint16)
    labels = np.empty((n_frames, *intr.shape), dtype=np.uint8)
    theta = np.empty((n_frames, N_PARAMETERS))
    scenes = []
    for k, scene in enumerate(random_scenes(n_frames, seed, options)):
        depth[k] = np.clip(np.rint(scene.depth), 0, 65535)
        labels[k] = scene.labels
        theta[k] = scene.theta
        scenes.append(scene.meta())
        if progress is not None:
            progress(1)
    return {
        "depth": depth,
        "intrinsics": intr,
        "timestamps": np.arange(n_frames) / fps,
        "theta": theta,
        "labels": labels,
        "scenes": scenes,
    }
