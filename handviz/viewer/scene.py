"""Scene drawing in the world frame of the spec (x right, +y up, z towards the camera; mm).

The hand is drawn as two batched meshes (one unit cylinder and one unit box, instanced per
primitive with per-axis scales), so a new pose is one update of positions and orientations per
node rather than 16 node updates. The depth frame's points are one point cloud node whose
arrays are replaced in place. Every update is grouped and sent at once by :func:`sent_together`
(otherwise viser waits for its 1/60 s window).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator

import numpy as np
import trimesh
import viser
from scipy.spatial.transform import Rotation

from handviz.model import HandModel
from handviz.model.fingers import FINGER, JOINT_NAMES, JOINT_SEGMENT, SEGMENT_NAMES
from handviz.model.mesh import part_colour
from handviz.model.parameters import N_PARAMETERS

GHOST_COLOUR = (70, 90, 140)
#: the marker of the point where the user said the hand is
HAND_POINT_COLOUR = (230, 40, 160)
HAND_POINT_RADIUS_MM = 6.0
#: Rotation from the camera frame (x right, y down, z forward) to the world frame: 180 deg about x.
CAMERA_TO_WORLD_WXYZ = (0.0, 1.0, 0.0, 0.0)


def wxyz_from_matrices(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4), scalar first, of rotation matrices (N, 3, 3).

    The matrices are taken as rotations (the model's frames are): SciPy's checks of that cost
    more than the conversion, which runs for every pose shown."""
    xyzw = Rotation.from_matrix(rot, assume_valid=True).as_quat()
    return np.ascontiguousarray(np.roll(xyzw, 1, axis=-1))


_nesting = threading.local()


@contextlib.contextmanager
def sent_together(
    target: viser.ViserServer | viser.ClientHandle, flush: bool = True
) -> Iterator[None]:
    """Group the messages of the block (viser's ``atomic``) and send them at once when the
    outermost such block of this thread ends: however many drawings a change reaches, one
    message window and one wake of viser's event loop.

    ``flush`` (the outermost block's) also cuts viser's wait of 1/60 s before its next window:
    wanted for a reply to the user's hand, not for frames that come every 1/30 s anyway (each
    flush wakes the event loop once more)."""
    depth: dict[int, int] = _nesting.__dict__.setdefault("depth", {})
    key = id(target)
    outermost = key not in depth
    depth[key] = depth.get(key, 0) + 1
    try:
        with target.atomic():
            yield
    finally:
        depth[key] -= 1
        if outermost:
            del depth[key]
            if flush:
                target.flush()


def segment_title(segment: str) -> str:
    """A segment's name in words: "palm", "index middle phalanx"."""
    if segment == "palm":
        return "palm"
    letter, part = segment.split("_")
    return f"{FINGER[letter].title} {part} phalanx"


_JOINT_SEGMENT_INDEX = np.array([SEGMENT_NAMES.index(JOINT_SEGMENT[j]) for j in JOINT_NAMES])

#: from what is looked at towards the camera: in front of, right of and above it
VIEW_DIRECTION = np.array([0.45, 0.3, 0.84]) / np.linalg.norm([0.45, 0.3, 0.84])
#: the viewer's control panel covers about this much of a tab's width, on the right
PANEL_WIDTH_PX = 400.0
#: the tab size assumed for the initial camera of new tabs (a laptop's browser window)
ASSUMED_TAB = (1200, 800)


def framing(
    points: np.ndarray,
    fov: float,
    aspect: float,
    covered: float = 0.0,
    fill: float = 0.8,
    direction: np.ndarray = VIEW_DIRECTION,
) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of a camera that sees ``points`` from ``direction`` filling
    ``fill`` of the view, in the part the control panel leaves free.

    ``fov`` is the vertical field of view (radians), ``aspect`` width / height, ``covered``
    the fraction of the width the panel covers on the right. Exact for a pinhole camera: each
    point's distance from the camera's axis over its depth stays inside the free part.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    forward = -np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    right = np.cross(forward, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    ty = np.tan(fov / 2)
    tx = ty * aspect
    half_width = fill * (1.0 - covered)  # of the free part, in normalised device units
    middle = -covered  # the free part's middle, in normalised device units
    q = pts - centre
    depth = q @ forward
    # a point's offset from the free part's middle over its depth, for a camera looking at
    # ``centre`` shifted right by covered * distance * tx (so the centre sits in that middle)
    across = np.abs(q @ right - middle * tx * depth) / (half_width * tx)
    need = np.maximum(across, np.abs(q @ up) / (fill * ty)) - depth
    distance = max(float(need.max()), float((-depth).max()) + 30.0, 60.0)
    look_at = centre + right * covered * distance * tx
    return look_at - forward * distance, look_at


def assumed_framing(points: np.ndarray, fill: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """:func:`framing` for a tab of the assumed size (75 degrees, viser's field of view)."""
    width, height = ASSUMED_TAB
    return framing(points, np.deg2rad(75.0), width / height, PANEL_WIDTH_PX / width, fill)


def frame_client(client: viser.ClientHandle, points: np.ndarray, fill: float = 0.8) -> None:
    """Move a tab's camera to see ``points`` large, in the part its panel leaves free."""
    camera = client.camera
    width = max(int(camera.image_width), 1)
    covered = min(PANEL_WIDTH_PX / width, 0.5)
    position, look_at = framing(points, camera.fov, camera.aspect, covered, fill)
    with sent_together(client):
        camera.up_direction = (0.0, 1.0, 0.0)
        camera.position = position
        camera.look_at = look_at


class HandDrawing:
    """The posed cylinder-cuboid hand as two batched-mesh nodes under ``name``."""

    def __init__(
        self,
        scene: viser.SceneApi,
        name: str,
        model: HandModel,
        colour: tuple[int, int, int] | None = None,
        opacity: float | None = None,
        visible: bool = True,
        wireframe: bool = False,
    ):
        self.name = name
        self.side = model.side
        prims = model.primitives()
        self._groups = []
        unit = {
            "cylinder": trimesh.creation.cylinder(
                radius=1.0, height=1.0, sections=12 if wireframe else 32
            ),
            "box": trimesh.creation.box(extents=(1.0, 1.0, 1.0)),
        }
        for kind in ("box", "cylinder"):
            idx = [i for i, p in enumerate(prims) if p.kind == kind]
            segs = np.array([SEGMENT_NAMES.index(prims[i].segment) for i in idx])
            if kind == "cylinder":
                scales = np.array([(p.dimensions[0],) * 2 + (p.dimensions[1],) for p in prims])
                scales = scales[idx]
            else:
                scales = np.array([prims[i].dimensions for i in idx])
            colours = np.array(
                [colour or part_colour(prims[i].segment)[:3] for i in idx], dtype=np.uint8
            )
            handle = scene.add_batched_meshes_simple(
                f"{name}/{'boxes' if kind == 'box' else 'cylinders'}",
                unit[kind].vertices,
                unit[kind].faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(idx), 1)),
                batched_positions=np.zeros((len(idx), 3)),
                batched_scales=scales,
                batched_colors=colours,
                opacity=opacity,
                wireframe=wireframe,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
                flat_shading=kind == "box" and not wireframe,
                visible=visible,
            )
            self._groups.append((handle, segs, np.stack([prims[i].rest_transform for i in idx])))

    def set_model(self, model: HandModel) -> None:
        """Draw the hand of ``model`` from the next :meth:`update` (a left hand's primitives sit
        mirrored in their segments)."""
        prims = model.primitives()
        for k, kind in enumerate(("box", "cylinder")):
            handle, segs, _ = self._groups[k]
            rest = np.stack([p.rest_transform for p in prims if p.kind == kind])
            self._groups[k] = (handle, segs, rest)
        self.side = model.side

    def on_click(self, callback: Callable[[str, viser.SceneNodePointerEvent], None]) -> None:
        """``callback(segment name, event)`` when a tab clicks a part of this hand."""
        for handle, segs, _ in self._groups:

            def clicked(event: viser.SceneNodePointerEvent, segs: np.ndarray = segs) -> None:
                if event.instance_index is not None:
                    callback(SEGMENT_NAMES[segs[event.instance_index]], event)

            handle.on_click(clicked)

    def placements(self, frames: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(wxyz, position) of every instance, per node, for segment frames (15, 4, 4)."""
        tfs = [frames[segs] @ rest for _, segs, rest in self._groups]
        wxyz = wxyz_from_matrices(np.concatenate(tfs)[:, :3, :3])  # one conversion for all
        ends = np.cumsum([len(tf) for tf in tfs])[:-1]
        return [(q, tf[:, :3, 3].copy()) for q, tf in zip(np.split(wxyz, ends), tfs, strict=True)]

    def update(self, frames: np.ndarray) -> None:
        for (handle, _, _), (wxyz, pos) in zip(self._groups, self.placements(frames), strict=True):
            handle.batched_wxyzs = wxyz
            handle.batched_positions = pos

    @property
    def visible(self) -> bool:
        return self._groups[0][0].visible

    @visible.setter
    def visible(self, value: bool) -> None:
        for handle, _, _ in self._groups:
            handle.visible = value


def distance_colours(distance_mm: np.ndarray, scale_mm: float) -> np.ndarray:
    """Point colours (N, 3) uint8 for distances to the model: green at 0, yellow, red at scale."""
    t = np.clip(np.abs(distance_mm) / max(scale_mm, 1e-6), 0.0, 1.0)
    # piecewise: green (40, 170, 80) -> yellow (240, 200, 40) -> red (220, 40, 40)
    lo = np.array([40.0, 170.0, 80.0])
    mid = np.array([240.0, 200.0, 40.0])
    hi = np.array([220.0, 40.0, 40.0])
    a = np.clip(t * 2, 0, 1)[:, None]
    b = np.clip(t * 2 - 1, 0, 1)[:, None]
    rgb = np.where(t[:, None] < 0.5, lo + (mid - lo) * a, mid + (hi - mid) * b)
    return rgb.astype(np.uint8)


def depth_colours(points: np.ndarray) -> np.ndarray:
    """Point colours by depth (world z): near points light blue, far ones dark blue."""
    if len(points) == 0:
        return np.zeros((0, 3), np.uint8)
    z = points[:, 2]
    lo, hi = float(z.min()), float(z.max())
    t = (z - lo) / (hi - lo) if hi > lo else np.zeros_like(z)  # t = 1 nearest the camera
    near = np.array([150.0, 210.0, 255.0])
    far = np.array([20.0, 60.0, 150.0])
    return (far + (near - far) * t[:, None]).astype(np.uint8)


class SceneDrawing:
    """Everything in the 3D view: the hand, the ghost, the points, the sensor, joint frames."""

    #: where "points beside the model" puts them: to the left, away from the panel
    CLOUD_APART_OFFSET = np.array([-220.0, 0.0, 0.0])
    #: how far from the hand's joints its surface reaches (the thickest radius), for framing
    HAND_MARGIN_MM = 12.0

    def __init__(self, server: viser.ViserServer, model: HandModel):
        self.server = server
        self.model = model
        self.lock = threading.RLock()
        scene = server.scene
        scene.set_up_direction("+y")
        self.grid = scene.add_grid(
            "/grid",
            width=1000.0,
            height=1000.0,
            plane="xz",
            cell_size=50.0,
            section_size=250.0,
            position=(0.0, -150.0, 0.0),
            fade_distance=3000.0,
            infinite_grid=False,
        )
        self.hand = HandDrawing(scene, "/hand", model)
        # the ground truth as a wireframe: visible through and around the fitted hand
        self.ghost = HandDrawing(
            scene, "/ground_truth", model, colour=GHOST_COLOUR, visible=False, wireframe=True
        )
        self.cloud = scene.add_point_cloud(
            "/cloud",
            points=np.zeros((1, 3), np.float32),
            colors=np.zeros((1, 3), np.uint8),
            point_size=2.5,
            precision="float32",
            point_shape="circle",
            visible=False,
        )
        self._cloud_count = 0
        self.hand_point = scene.add_icosphere(
            "/hand_point",
            radius=HAND_POINT_RADIUS_MM,
            color=HAND_POINT_COLOUR,
            subdivisions=2,
            visible=False,
        )
        self._hand_point: np.ndarray | None = None  # in the frame's world, without the offset
        self.cloud_apart = False
        self.points_hidden = False
        self.sensor = None
        self.sensor_visible = True
        self.joint_axes = scene.add_batched_axes(
            "/joint_frames",
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(JOINT_NAMES), 1)),
            batched_positions=np.zeros((len(JOINT_NAMES), 3)),
            axes_length=14.0,
            axes_radius=0.9,
            visible=False,
        )
        self.labels = [
            scene.add_label(f"/joint_labels/{name}", name, font_screen_scale=0.7, visible=False)
            for name in JOINT_NAMES
        ]
        self.labels_visible = False
        self.frames = model.forward(np.zeros(N_PARAMETERS)).frame_array
        self.joints = model.forward(np.zeros(N_PARAMETERS)).joint_array
        self._cloud_drawn = np.zeros((0, 3))  # where the points are drawn (offset included)
        cam = self.server.initial_camera
        cam.near = 5.0
        cam.far = 20000.0
        self.set_camera_home()

    # -- camera and sensor ----------------------------------------------------------------
    def hand_extent(self, with_points: bool = True) -> np.ndarray:
        """Points that bound the posed hand (its joints, grown by its radius) and, with
        ``with_points``, the depth points as drawn (beside it or over it)."""
        with self.lock:
            joints, drawn = self.joints.copy(), self._cloud_drawn
        m = self.HAND_MARGIN_MM
        corners = np.concatenate([joints.min(axis=0) - m, joints.max(axis=0) + m]).reshape(2, 3)
        if with_points and len(drawn) and self.cloud.visible:
            lo, hi = np.percentile(drawn, [1, 99], axis=0)  # a stray point does not shrink it
            corners = np.concatenate([corners, lo[None], hi[None]])
        return corners

    def set_camera_home(self) -> None:
        """Initial camera for new tabs (and "reset view"): the hand and its points large; the
        grid a little below the hand."""
        position, look_at = assumed_framing(self.hand_extent())
        cam = self.server.initial_camera
        cam.position = tuple(position)
        cam.look_at = tuple(look_at)
        with self.lock:
            wrist = self.joints[0]
        self.grid.position = tuple(wrist + np.array([0.0, -150.0, 0.0]))

    def set_sensor_visible(self, visible: bool) -> None:
        with self.lock:
            if visible == self.sensor_visible:
                return  # the teaching panel says so at every redraw
            self.sensor_visible = visible
            if self.sensor is not None:
                self.sensor.visible = visible
                self.server.flush()

    def show_sensor(self, width: int, height: int, fy: float) -> None:
        """The sensor's frustum at the world origin (the camera centre), looking along -z."""
        fov = 2.0 * np.arctan2(height / 2.0, fy)
        with self.lock:
            self.sensor = self.server.scene.add_camera_frustum(
                "/sensor",
                fov=float(fov),
                aspect=width / height,
                scale=60.0,
                thickness=1.0,
                color=(60, 60, 60),
                wxyz=CAMERA_TO_WORLD_WXYZ,
                position=(0.0, 0.0, 0.0),
                visible=self.sensor_visible,
            )
            self.server.scene.add_label("/sensor/label", "sensor", font_screen_scale=0.7)

    # -- the posed hand -------------------------------------------------------------------
    def show_pose(self, theta: np.ndarray) -> None:
        """Move the hand (and joint frames and labels, where shown) to ``theta``; sent now."""
        pose = self.model.forward(theta)
        with self.lock:
            self.frames, self.joints = pose.frame_array, pose.joint_array
            with sent_together(self.server):
                self.hand.update(self.frames)
                if self.joint_axes.visible:
                    self._update_joint_frames()
                if self.labels_visible:
                    self._update_labels()

    def set_model(self, model: HandModel) -> None:
        """Draw the hand as ``model``'s (the other side) from the next :meth:`show_pose`."""
        with self.lock:
            self.model = model
            self.hand.set_model(model)

    def show_ghost(self, theta: np.ndarray | None, side: str = "right") -> None:
        """The ground truth ``theta`` (None hides it) as a hand of ``side``."""
        with self.lock:
            with sent_together(self.server):
                if theta is None:
                    self.ghost.visible = False
                else:
                    model = self.model.with_side(side)
                    if self.ghost.side != side:
                        self.ghost.set_model(model)
                    self.ghost.update(model.forward(theta, clamp=True).frame_array)
                    self.ghost.visible = True

    def set_joint_frames_visible(self, visible: bool) -> None:
        with self.lock:
            if visible:
                self._update_joint_frames()
            self.joint_axes.visible = visible
            self.server.flush()

    def set_labels_visible(self, visible: bool) -> None:
        with self.lock:
            self.labels_visible = visible
            with sent_together(self.server):
                if visible:
                    self._update_labels()
                for label in self.labels:
                    label.visible = visible

    def _update_joint_frames(self) -> None:
        f = self.frames[_JOINT_SEGMENT_INDEX]
        self.joint_axes.batched_wxyzs = wxyz_from_matrices(f[:, :3, :3])
        self.joint_axes.batched_positions = self.joints

    def _update_labels(self) -> None:
        for label, pos in zip(self.labels, self.joints, strict=True):
            label.position = pos + np.array([0.0, 0.0, 12.0])

    # -- the depth points -----------------------------------------------------------------
    def show_points(self, points: np.ndarray, colours: np.ndarray | None = None) -> None:
        """Replace the point cloud (world mm); colours by depth unless given."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        cols = depth_colours(pts) if colours is None else np.asarray(colours, np.uint8)
        with self.lock:
            with sent_together(self.server):
                if len(pts):
                    # points and colours together: a changed count must change both at once
                    self.cloud.points = pts
                    self.cloud.colors = cols
                self.cloud.visible = len(pts) > 0 and not self.points_hidden
                self._cloud_count = len(pts)
                self._cloud_drawn = pts + self._cloud_offset()

    def recolour_points(self, colours: np.ndarray) -> None:
        with self.lock:
            if len(colours) != self._cloud_count or self._cloud_count == 0:
                return  # a newer frame arrived meanwhile
            self.cloud.colors = np.asarray(colours, np.uint8)
            self.server.flush()

    def _cloud_offset(self) -> np.ndarray:
        return self.CLOUD_APART_OFFSET if self.cloud_apart else np.zeros(3)

    def drawn_cloud(self) -> tuple[np.ndarray, np.ndarray]:
        """(the points as drawn, none while hidden; the offset they are drawn at): what a
        click can land on, and how to take it back to the frame's world."""
        with self.lock:
            drawn = self._cloud_drawn if self.cloud.visible else np.zeros((0, 3))
            return drawn, self._cloud_offset()

    def show_hand_point(self, point: np.ndarray | None) -> None:
        """The marker at a point of the frame's world (drawn where its points are), or none."""
        with self.lock:
            self._hand_point = None if point is None else np.asarray(point, dtype=float)
            with sent_together(self.server):
                if point is not None:
                    self.hand_point.position = tuple(self._hand_point + self._cloud_offset())
                self.hand_point.visible = point is not None

    def set_cloud_apart(self, apart: bool) -> None:
        with self.lock:
            moved = self._cloud_offset()
            self.cloud_apart = apart
            self.cloud.position = tuple(self._cloud_offset())
            self._cloud_drawn = self._cloud_drawn - moved + self._cloud_offset()
            if self._hand_point is not None:
                self.hand_point.position = tuple(self._hand_point + self._cloud_offset())
            self.server.flush()

    def set_points_hidden(self, hidden: bool) -> None:
        with self.lock:
            self.points_hidden = hidden
            self.cloud.visible = self._cloud_count > 0 and not hidden
            self.server.flush()

    def set_point_size(self, size: float) -> None:
        with self.lock:
            self.cloud.point_size = float(size)
            self.server.flush()
