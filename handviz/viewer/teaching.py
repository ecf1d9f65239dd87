"""The teaching panel: a segment's chain of the seed's factors, applied one at a time.

A point P on a segment, given in rest-pose coordinates, lands at ``F1 F2 ... FK P`` in the
world. The product acts on the point from the right: first FK (e.g. P1 = Tr(-m), which puts
the PIP joint at the origin), then F(K-1), and so on up to T8 = Tr(x, y, z). Step k shows the
point (and the segment) after the last k factors, ``F(K-k+1) ... FK P``. Each rotation turns
about an axis through the origin of the coordinates the point is in at that moment: the frame
of the factor's joint. Where that frame sits in the posed hand is the product of the factors
to the left of the current one, drawn as well.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import trimesh
import viser

from handviz.model import HandModel
from handviz.model.geometry import FINGER_JOINTS, FINGER_SEGMENTS, SEGMENT_NAMES
from handviz.model.kinematics import Factor, rot_x, rot_y, rot_z
from handviz.model.parameters import N_PARAMETERS
from handviz.viewer.scene import HandDrawing, camera_view_of, wxyz_from_matrices

FINGER_TITLES = {"T": "thumb", "I": "index", "M": "middle", "R": "ring", "L": "little"}
PATH_SAMPLES = 16  # line segments drawn per factor (arcs for rotations)
HIGHLIGHT = (255, 140, 0)
AXIS_COLOURS = {"x": (230, 40, 40), "y": (40, 180, 40), "z": (40, 90, 230)}


def segment_title(segment: str) -> str:
    if segment == "palm":
        return "palm"
    f, part = segment.split("_")
    return f"{FINGER_TITLES[f]} {part} phalanx"


def segment_points(model: HandModel, segment: str) -> dict[str, np.ndarray]:
    """Named points on a segment in rest coordinates: its distal end, centre, proximal end."""
    rest = model.rest_joints()
    if segment == "palm":
        a, b, b_name, a_name = rest["wrist"], rest["M_mcp"], "M_mcp", "wrist"
    else:
        f, part = segment.split("_")
        k = FINGER_SEGMENTS[f].index(part)
        a_name, b_name = (f"{f}_{FINGER_JOINTS[f][k]}", f"{f}_{FINGER_JOINTS[f][k + 1]}")
        a, b = rest[a_name], rest[b_name]
    return {
        f"distal end ({b_name})": b.copy(),
        "centre": (a + b) / 2,
        f"proximal end ({a_name})": a.copy(),
    }


@dataclass(frozen=True)
class Step:
    """The state after ``applied`` factors (0 = the rest pose)."""

    applied: int
    factor: Factor | None  # the factor applied last (None at step 0)
    partial: np.ndarray  # 4x4: the product of the last ``applied`` factors
    point: np.ndarray  # (3,) partial @ rest point
    #: 4x4: the product of the factors left of ``factor``; maps the coordinates the factor acts
    #: in (its joint's frame) into the world. At the last step it is the identity.
    frame_in_world: np.ndarray


def chain_steps(chain: list[Factor], rest_point: np.ndarray) -> list[Step]:
    """Steps 0..K of a chain applied right to left to a rest-pose point."""
    n = len(chain)
    p = np.append(np.asarray(rest_point, dtype=float), 1.0)
    # lefts[i] = chain[0] @ ... @ chain[i-1]
    lefts = [np.eye(4)]
    for factor in chain[:-1]:
        lefts.append(lefts[-1] @ factor.matrix)
    steps = [Step(0, None, np.eye(4), p[:3].copy(), np.eye(4))]
    partial = np.eye(4)
    for k in range(1, n + 1):
        factor = chain[n - k]
        partial = factor.matrix @ partial
        steps.append(Step(k, factor, partial.copy(), (partial @ p)[:3], lefts[n - k]))
    return steps


def factor_path(factor: Factor, start: np.ndarray, samples: int = PATH_SAMPLES) -> np.ndarray:
    """Where ``start`` passes while ``factor`` is applied gradually: (samples + 1, 3).

    A rotation sweeps its angle from 0 (an arc about the axis through the origin), a
    translation moves in a straight line.
    """
    t = np.linspace(0.0, 1.0, samples + 1)
    if factor.kind == "rotation":
        fn = {"x": rot_x, "y": rot_y, "z": rot_z}[factor.axis]
        mats = fn(np.deg2rad(factor.angle_deg) * t)  # (samples + 1, 4, 4)
        return mats[:, :3, :3] @ start
    return start + t[:, None] * factor.matrix[:3, 3]


def _matrix_text(m: np.ndarray) -> str:
    rows = ["  ".join(f"{v:9.3f}" for v in row) for row in m]
    return "```\n" + "\n".join(rows) + "\n```"


def _value_text(factor: Factor) -> str:
    if factor.kind == "rotation":
        return f"{factor.angle_deg:.1f}°"
    v = factor.matrix[:3, 3]
    return "(" + ", ".join(f"{c:.1f}" for c in v) + ") mm"


def _what(factor: Factor) -> str:
    if factor.kind == "rotation":
        return (
            f"rotates about the {factor.axis} axis of the **{factor.joint}** frame "
            f"(its origin is the origin of the point's coordinates now)"
        )
    if factor.name in ("T1", "P1", "N1"):
        return f"moves the point into the **{factor.joint}** frame (that joint to the origin)"
    if factor.name == "T8":
        return "moves the wrist frame to the wrist position in the world"
    parent = {"T4": "wrist", "P3": f"{factor.joint[0]}_mcp", "N3": f"{factor.joint[0]}_pip"}
    return f"places the **{factor.joint}** frame in the {parent.get(factor.name, '')} frame"


def describe_step(segment: str, point_name: str, steps: list[Step], applied: int) -> str:
    """Markdown for the panel at ``applied`` factors."""
    chain = [s.factor for s in reversed(steps[1:])]
    n = len(chain)
    step = steps[applied]
    names = []
    for i, f in enumerate(chain):
        done = i >= n - applied
        current = i == n - applied
        names.append(f"**[{f.name}]**" if current else (f.name if done else f"_{f.name}_"))
    lines = [
        f"**{segment}** ({segment_title(segment)}), point: {point_name}",
        "",
        "T(θ) = " + " ".join(names),
        "",
        f"Applied right to left: **{applied} of {n}** (plain = applied, _italic_ = not yet).",
        "",
    ]
    if step.factor is None:
        lines.append("Step 0: the rest pose. The next factor is " + f"**{chain[-1].name}**.")
    else:
        f = step.factor
        lines.append(f"Step {applied}: **{f.name} = {f.formula}**, {_value_text(f)}: {_what(f)}.")
    p = step.point
    lines += [
        "",
        f"p{applied} = ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) mm",
        "",
        "| step | factor | formula | value | frame |",
        "|---|---|---|---|---|",
    ]
    for i, f in enumerate(chain):
        at = n - i
        mark = "**" if at == applied else ""
        lines.append(
            f"| {mark}{at}{mark} | {mark}{f.name}{mark} | {f.formula} | {_value_text(f)} "
            f"| {f.joint} |"
        )
    if step.factor is not None:
        lines += ["", f"**{step.factor.name}** (current factor):", _matrix_text(step.factor.matrix)]
    applied_names = " ".join(f.name for f in chain[n - applied :]) or "I"
    whole = " (all of them: the segment's world frame)" if applied == n else ""
    lines += ["", f"Product applied so far, {applied_names}{whole}:", _matrix_text(step.partial)]
    return "\n".join(lines)


def all_matrices_markdown(chain: list[Factor]) -> str:
    return "\n\n".join(
        f"**{f.name} = {f.formula}** ({_value_text(f)}, {f.joint})\n{_matrix_text(f.matrix)}"
        for f in chain
    )


class TeachingPanel:
    """GUI and scene overlay of the teaching view."""

    def __init__(self, server: viser.ViserServer, gui: viser.GuiApi, model: HandModel, store):
        self.server = server
        self.model = model
        self.store = store
        # browser callbacks and the pose runner may call in at once
        self._lock = threading.RLock()
        self._segment = "I_middle"
        self._points = segment_points(model, self._segment)
        self._point_name = next(iter(self._points))
        self._steps: list[Step] = []
        self._nodes_for_k = -1

        self.segment = gui.add_dropdown(
            "Segment", options=list(SEGMENT_NAMES), initial_value=self._segment
        )
        self.point = gui.add_dropdown(
            "Point", options=list(self._points), initial_value=self._point_name
        )
        n = len(model.chain(self._segment, store.theta))
        self.step = gui.add_slider("Factors applied", min=0, max=n, step=1, initial_value=0)
        with gui.add_folder(None):
            self.prev = gui.add_button("◀ previous factor")
            self.next = gui.add_button("next factor ▶")
        self.show = gui.add_checkbox(
            "Show in scene", False, hint="Turned on by any change of segment, point or step"
        )
        self.show_rest = gui.add_checkbox("Show rest-pose hand", True)
        self.look = gui.add_button(
            "Look at the whole path", hint="Move this tab's camera to see rest, path and pose"
        )
        self.look.on_click(self._on_look)
        self.text = gui.add_markdown("")
        with gui.add_folder("All factor matrices", expand_by_default=False):
            self.matrices = gui.add_markdown("")

        self.segment.on_update(self._on_segment)
        self.point.on_update(lambda e: self._set(point=e.target.value, event=e))
        self.step.on_update(self._on_step)
        self.prev.on_click(lambda e: self._nudge(-1))
        self.next.on_click(lambda e: self._nudge(+1))
        self.show.on_update(lambda e: self.refresh())
        self.show_rest.on_update(lambda e: self.refresh())

        scene = server.scene
        self.rest_hand = HandDrawing(
            scene, "/teaching/rest_hand", model, colour=(200, 200, 200), opacity=0.25
        )
        self.rest_hand.update(model.forward(np.zeros(N_PARAMETERS)).frame_array)
        self._build_segment_nodes()
        self.refresh()

    # -- state ------------------------------------------------------------------------------
    @property
    def steps(self) -> list[Step]:
        return self._steps

    def _on_segment(self, event) -> None:
        self._set(segment=event.target.value, event=event)

    def _on_step(self, event) -> None:
        self._show_on_use(event)
        self.refresh()

    def _show_on_use(self, event) -> None:
        """A student who touches the controls wants to see the overlay."""
        if event is not None and event.client is not None and not self.show.value:
            self.show.value = True  # its callback redraws

    def _set(self, segment: str | None = None, point: str | None = None, event=None) -> None:
        with self._lock:
            self._show_on_use(event)
            self._change(segment, point)

    def _change(self, segment: str | None, point: str | None) -> None:
        if segment is not None and segment != self._segment:
            self._segment = segment
            self._points = segment_points(self.model, segment)
            self._point_name = next(iter(self._points))
            self.point.options = list(self._points)
            self.point.value = self._point_name
            n = len(self.model.chain(segment, self.store.theta))
            self.step.max = n
            self.step.value = 0
            self._build_segment_nodes()
        if point is not None and point in self._points:
            self._point_name = point
        self.refresh()

    def view_points(self) -> np.ndarray:
        """What the camera should see: the rest hand, every placement, the posed hand."""
        with self._lock:
            steps = self._steps
        rest = np.array(list(self.model.rest_joints().values()))
        posed = self.model.forward(self.store.theta).joint_array
        return np.concatenate([rest, posed, [s.point for s in steps]])

    def _on_look(self, event) -> None:
        if event.client is None:
            return
        if not self.show.value:
            self.show.value = True
        position, look_at = camera_view_of(self.view_points())
        with event.client.atomic():
            event.client.camera.position = position
            event.client.camera.look_at = look_at

    def _nudge(self, delta: int) -> None:
        if not self.show.value:
            self.show.value = True
        self.step.value = int(min(max(self.step.value + delta, 0), self.step.max))

    # -- scene ------------------------------------------------------------------------------
    def _build_segment_nodes(self) -> None:
        """Nodes whose sizes depend on the segment (its primitive, the path length)."""
        scene = self.server.scene
        prims = [p for p in self.model.primitives() if p.segment == self._segment]
        meshes = []
        for p in prims:
            if p.kind == "cylinder":
                m = trimesh.creation.cylinder(radius=p.dimensions[0], height=p.dimensions[1])
            else:
                m = trimesh.creation.box(extents=p.dimensions)
            m.apply_transform(p.rest_transform)
            meshes.append(m)
        seg_mesh = trimesh.util.concatenate(meshes)
        self.segment_node = scene.add_mesh_simple(
            "/teaching/segment",
            seg_mesh.vertices,
            seg_mesh.faces,
            color=HIGHLIGHT,
            opacity=0.85,
            cast_shadow=False,
            receive_shadow=False,
        )
        n = len(self.model.chain(self._segment, self.store.theta))
        self.path_node = scene.add_line_segments(
            "/teaching/path",
            points=np.zeros((n * PATH_SAMPLES, 2, 3), np.float32),
            colors=np.zeros((n * PATH_SAMPLES, 2, 3), np.uint8),
            thickness=1.5,
        )
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        self.markers = scene.add_batched_meshes_simple(
            "/teaching/points",
            sphere.vertices,
            sphere.faces,
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (n + 1, 1)),
            batched_positions=np.zeros((n + 1, 3)),
            batched_scales=np.zeros(n + 1),
            batched_colors=np.tile(np.array(HIGHLIGHT, np.uint8), (n + 1, 1)),
            lod="off",
            cast_shadow=False,
            receive_shadow=False,
        )
        self.origin_frame = scene.add_frame(
            "/teaching/current_frame", axes_length=45.0, axes_radius=1.6, origin_radius=3.0
        )
        self.origin_label = scene.add_label(
            "/teaching/current_frame/label", "", font_screen_scale=0.8, position=(0, -8, 0)
        )
        self.posed_frame = scene.add_frame(
            "/teaching/posed_frame", axes_length=30.0, axes_radius=1.2, origin_radius=2.5
        )
        self.posed_label = scene.add_label(
            "/teaching/posed_frame/label", "", font_screen_scale=0.8, position=(0, -8, 0)
        )
        self.axis_node = scene.add_line_segments(
            "/teaching/current_axis",
            points=np.zeros((2, 2, 3), np.float32),
            colors=np.tile(np.array(HIGHLIGHT, np.uint8), (2, 2, 1)),
            thickness=3.5,
        )

    def refresh(self, theta: np.ndarray | None = None) -> None:
        """Recompute the chain for the current pose and redraw panel and overlay."""
        with self._lock:
            self._refresh(theta)

    def _refresh(self, theta: np.ndarray | None) -> None:
        theta = self.store.theta if theta is None else theta
        chain = self.model.chain(self._segment, theta)
        point = self._points.get(self._point_name, next(iter(self._points.values())))
        steps = chain_steps(chain, point)
        self._steps = steps
        applied = int(min(max(self.step.value, 0), len(chain)))
        step = steps[applied]
        self.text.content = describe_step(self._segment, self._point_name, steps, applied)
        self.matrices.content = all_matrices_markdown(chain)
        self._draw(steps, applied, step)

    def _draw(self, steps: list[Step], applied: int, step: Step) -> None:
        n = len(steps) - 1
        show = bool(self.show.value)
        with self.server.atomic():
            for node in (
                self.segment_node,
                self.path_node,
                self.markers,
                self.origin_frame,
                self.posed_frame,
                self.axis_node,
            ):
                node.visible = show
            self.rest_hand.visible = show and bool(self.show_rest.value)
            if show:
                # the segment after the applied factors
                self.segment_node.wxyz = wxyz_from_matrices(step.partial[None, :3, :3])[0]
                self.segment_node.position = step.partial[:3, 3]
                # the point's path: arcs and lines up to the current step, collapsed after it
                segs = np.repeat(step.point[None, None], n * PATH_SAMPLES, 0).repeat(2, 1)
                cols = np.zeros((n * PATH_SAMPLES, 2, 3), np.uint8)
                for k in range(1, applied + 1):
                    path = factor_path(steps[k].factor, steps[k - 1].point)
                    rows = slice((k - 1) * PATH_SAMPLES, k * PATH_SAMPLES)
                    segs[rows, 0], segs[rows, 1] = path[:-1], path[1:]
                    cols[rows] = HIGHLIGHT if k == applied else (120, 120, 120)
                self.path_node.points = segs.astype(np.float32)
                self.path_node.colors = cols
                scales = np.zeros(n + 1)
                scales[: applied + 1] = 2.5
                scales[applied] = 4.5
                colours = np.tile(np.array((120, 120, 120), np.uint8), (n + 1, 1))
                colours[applied] = HIGHLIGHT
                self.markers.batched_positions = np.array([s.point for s in steps])
                self.markers.batched_scales = scales
                self.markers.batched_colors = colours
                self._draw_frames(step)
        self.server.flush()

    def _draw_frames(self, step: Step) -> None:
        """For a rotation: the frame it turns about, at the origin of the point's coordinates,
        and the same joint frame in the posed hand, each with the rotation axis drawn."""
        f = step.factor
        if f is None or f.kind != "rotation":
            for node in (self.origin_frame, self.posed_frame, self.axis_node):
                node.visible = False
            return
        self.origin_frame.position = (0.0, 0.0, 0.0)
        self.origin_label.text = f"{f.name} = {f.formula}: {f.axis} axis of the {f.joint} frame"
        world = step.frame_in_world
        self.posed_frame.wxyz = wxyz_from_matrices(world[None, :3, :3])[0]
        self.posed_frame.position = world[:3, 3]
        self.posed_label.text = f"{f.joint} frame in the posed hand"
        axis = np.eye(3)["xyz".index(f.axis)]
        near = np.stack([-70 * axis, 70 * axis])
        far = (world[:3, :3] @ (0.7 * near).T).T + world[:3, 3]
        self.axis_node.points = np.stack([near, far]).astype(np.float32)
        self.axis_node.colors = np.tile(np.array(AXIS_COLOURS[f.axis], np.uint8), (2, 2, 1))
