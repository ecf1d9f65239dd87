"""The teaching panel: a segment's chain of the seed's factors, applied one at a time.

A point P on a segment, given in rest-pose coordinates, lands at ``T(θ) P = F1 F2 ... FK P`` in
the world: T(θ) maps rest-pose coordinates to world coordinates. The product acts on the point
from the right: first FK (e.g. P1 = Tr(-m), which puts the PIP joint at the origin), then
F(K-1), and so on up to T8 = Tr(x, y, z). Step k shows the point (and the segment) after the
last k factors, ``F(K-k+1) ... FK P``. Each rotation turns about an axis through the origin of
the coordinates the point is in at that moment: the frame of the factor's joint. Where that
frame sits in the posed hand is the product of the factors to the left of the current one,
drawn as well.

Where it is drawn: the steps before T8 are in rest-pose coordinates, whose origin is the world
origin, where the sensor sits, far from the hand. They are drawn shifted to sit beside the
posed hand (their origin at the wrist plus :data:`BESIDE_THE_HAND`); T8, the last step, takes
the point from there onto the posed hand.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import trimesh

from handviz.model import HandModel
from handviz.model.fingers import FINGER, FINGER_JOINTS, FINGER_SEGMENTS, SEGMENT_NAMES
from handviz.model.kinematics import Factor, rot_x, rot_y, rot_z
from handviz.model.parameters import N_PARAMETERS
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.scene import (
    HandDrawing,
    frame_client,
    segment_title,
    sent_together,
    wxyz_from_matrices,
)
from handviz.viewer.state import PANELS_EVERY_S, LatestWorker

PATH_SAMPLES = 16  # line segments drawn per factor (arcs for rotations)
HIGHLIGHT = (255, 140, 0)
JOINT_COLOUR = (200, 30, 160)
AXIS_COLOURS = {"x": (230, 40, 40), "y": (40, 180, 40), "z": (40, 90, 230)}
#: where the rest-pose coordinates' origin is drawn, from the posed wrist (mm): to its right
BESIDE_THE_HAND = np.array([250.0, 0.0, 0.0])


def segment_joint(segment: str) -> str:
    """The joint a segment turns about: its proximal end (the wrist for the palm)."""
    if segment == "palm":
        return "wrist"
    letter, part = segment.split("_")
    finger = FINGER[letter]
    return finger.joint_names[finger.segments.index(part)]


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


def _vector_text(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.1f}" for c in v) + ")"


def _matrix_text(m: np.ndarray) -> str:
    rows = ["  ".join(f"{v:9.3f}" for v in row) for row in m]
    return "```\n" + "\n".join(rows) + "\n```"


def _value_text(factor: Factor) -> str:
    if factor.kind == "rotation":
        return f"{factor.angle_deg:.1f}°"
    return _vector_text(factor.matrix[:3, 3]) + " mm"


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


def describe_step(
    segment: str,
    point_name: str,
    steps: list[Step],
    applied: int,
    joint: tuple[str, np.ndarray] | None = None,
) -> str:
    """Markdown for the panel at ``applied`` factors; ``joint``: the segment's joint and its
    rest-pose position, to say where the whole product takes it."""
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
    if applied < n:
        lines += ["", f"Product applied so far, {applied_names}:", _matrix_text(step.partial)]
        return "\n".join(lines)
    lines += [
        "",
        f"The whole product, **T(θ) = {applied_names}**: it maps rest-pose coordinates to "
        "world coordinates, p_world = T(θ) p_rest.",
        _matrix_text(step.partial),
        f"Its translation {_vector_text(step.partial[:3, 3])} mm is where the rest-pose "
        "origin goes, not a joint.",
    ]
    if joint is not None:
        name, rest = joint
        world = (step.partial @ np.append(rest, 1.0))[:3]
        lines.append(
            f"The segment's joint **{name}**, at {_vector_text(rest)} mm in the rest pose, goes "
            f"to T(θ) {_vector_text(rest)} = **{_vector_text(world)} mm**: the posed "
            f"{name} (the magenta dot)."
        )
    return "\n".join(lines)


def all_matrices_markdown(chain: list[Factor]) -> str:
    return "\n\n".join(
        f"**{f.name} = {f.formula}** ({_value_text(f)}, {f.joint})\n{_matrix_text(f.matrix)}"
        for f in chain
    )


class TeachPanel(Panel):
    """GUI and scene overlay of the teaching view."""

    title = "Teach"
    help = (
        "How forward kinematics places a segment: its chain of the seed's factors, applied to a "
        "point one at a time, right to left. The rest-pose steps are drawn beside the posed hand "
        "(their origin at the wrist + (250, 0, 0) mm); the last factor, T8, takes the point onto "
        "the hand. **Try:** press *next factor ▶* a few times, then *Look at the whole path*."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        self.server, self.store = ctx.server, ctx.store
        gui = ctx.gui
        # browser callbacks and the pose runner may call in at once
        self._lock = threading.RLock()
        self._segment = "I_middle"
        self._points = segment_points(self.model, self._segment)
        self._point_name = next(iter(self._points))
        self._steps: list[Step] = []
        #: where the rest-pose coordinates' origin is drawn (world mm)
        self.origin = np.zeros(3)

        self.segment = gui.add_dropdown(
            "Segment", options=list(SEGMENT_NAMES), initial_value=self._segment
        )
        self.point = gui.add_dropdown(
            "Point", options=list(self._points), initial_value=self._point_name
        )
        n = len(self.model.chain(self._segment, self.store.theta))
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
        self.text = gui.add_markdown("")
        with gui.add_folder("All factor matrices", expand_by_default=False):
            self.matrices = gui.add_markdown("")

        self.look.on_click(self._on_look)
        self.segment.on_update(lambda e: self._set(segment=e.target.value, event=e))
        self.point.on_update(lambda e: self._set(point=e.target.value, event=e))
        self.step.on_update(self._on_step)
        self.prev.on_click(lambda e: self._nudge(-1))
        self.next.on_click(lambda e: self._nudge(+1))
        self.show.on_update(lambda e: self.refresh())
        self.show_rest.on_update(lambda e: self.refresh())

        scene = self.server.scene
        self.rest_hand = HandDrawing(
            scene, "/teaching/rest_hand", self.model, colour=(200, 200, 200), opacity=0.25
        )
        self._rest_frames = self.model.forward(np.zeros(N_PARAMETERS)).frame_array
        self._build_segment_nodes()
        self.refresh()
        self.runner = LatestWorker(lambda _: self.refresh(), "handviz-teaching")
        ctx.on_model(self._model_changed)
        ctx.store.subscribe(lambda theta, source: self.runner.submit(), PANELS_EVERY_S)

    def close(self) -> None:
        self.runner.stop()

    @property
    def model(self) -> HandModel:
        """The hand taught: the one shown (a left hand's chain has its two mirrors)."""
        return self.ctx.model

    def _model_changed(self, model: HandModel) -> None:
        with self._lock:
            self.rest_hand.set_model(model)
            self._rest_frames = model.forward(np.zeros(N_PARAMETERS)).frame_array
            point, self._points = self._point_name, segment_points(model, self._segment)
            self._point_name = point if point in self._points else next(iter(self._points))
            self.step.max = len(model.chain(self._segment, self.store.theta))
            self.step.value = min(self.step.value, self.step.max)
            self._build_segment_nodes()
        self.runner.submit()

    # -- state ------------------------------------------------------------------------------
    @property
    def steps(self) -> list[Step]:
        return self._steps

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

    def _drawn(self, k: int, point: np.ndarray) -> np.ndarray:
        """Where step ``k``'s point is drawn: the last step in the world, the others beside
        the hand."""
        return point if k == len(self._steps) - 1 else point + self.origin

    def view_points(self) -> np.ndarray:
        """What "Look at the whole path" shows: the rest hand and the steps' points where they
        are drawn, the posed frame, the posed hand."""
        with self._lock:
            steps, origin = self._steps, self.origin
            drawn = np.array([self._drawn(k, s.point) for k, s in enumerate(steps)])
        rest = np.array(list(self.model.rest_joints().values())) + origin
        posed = self.model.forward(self.store.theta).joint_array
        return np.concatenate([rest, posed, drawn])

    def _on_look(self, event) -> None:
        if event.client is None:
            return
        if not self.show.value:
            self.show.value = True
        frame_client(event.client, self.view_points(), fill=0.85)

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
        self.rest_origin = scene.add_frame(
            "/teaching/rest_origin", axes_length=25.0, axes_radius=0.8, origin_radius=2.0
        )
        self.rest_origin_label = scene.add_label(
            "/teaching/rest_origin/label",
            "origin of the rest-pose coordinates (drawn beside the hand)",
            font_screen_scale=0.7,
            position=(0, -30, 0),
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
        self.joint_node = scene.add_icosphere(
            "/teaching/posed_joint", radius=4.0, color=JOINT_COLOUR, subdivisions=2
        )
        self.joint_label = scene.add_label(
            "/teaching/posed_joint/label", "", font_screen_scale=0.8, position=(0, 10, 0)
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
        self.origin = np.asarray(theta[:3], dtype=float) + BESIDE_THE_HAND
        applied = int(min(max(self.step.value, 0), len(chain)))
        joint = segment_joint(self._segment)
        rest_joint = self.model.rest_joints()[joint]
        self.text.content = describe_step(
            self._segment, self._point_name, steps, applied, (joint, rest_joint)
        )
        self.matrices.content = all_matrices_markdown(chain)
        self._draw(steps, applied, steps[applied], (joint, rest_joint))

    def _draw(
        self, steps: list[Step], applied: int, step: Step, joint: tuple[str, np.ndarray]
    ) -> None:
        n = len(steps) - 1
        show = bool(self.show.value)
        self.ctx.scene.set_sensor_visible(not show)  # at the world origin: in the way
        with sent_together(self.server):
            for node in (
                self.segment_node,
                self.path_node,
                self.markers,
                self.rest_origin,
                self.origin_frame,
                self.posed_frame,
                self.axis_node,
            ):
                node.visible = show
            self.rest_hand.visible = show and bool(self.show_rest.value)
            self.joint_node.visible = show and applied == n
            if show:
                rest = self._rest_frames.copy()
                rest[:, :3, 3] += self.origin
                self.rest_hand.update(rest)
                self.rest_origin.position = self.origin
                # the segment after the applied factors
                self.segment_node.wxyz = wxyz_from_matrices(step.partial[None, :3, :3])[0]
                self.segment_node.position = self._drawn(applied, step.partial[:3, 3])
                drawn = np.array([self._drawn(k, s.point) for k, s in enumerate(steps)])
                # the point's path: arcs and lines up to the current step, collapsed after it
                segs = np.repeat(drawn[applied][None, None], n * PATH_SAMPLES, 0).repeat(2, 1)
                cols = np.zeros((n * PATH_SAMPLES, 2, 3), np.uint8)
                for k in range(1, applied + 1):
                    if k < n:
                        path = factor_path(steps[k].factor, steps[k - 1].point) + self.origin
                    else:  # T8: from beside the hand onto it
                        path = np.linspace(drawn[k - 1], drawn[k], PATH_SAMPLES + 1)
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
                self.markers.batched_positions = drawn
                self.markers.batched_scales = scales
                self.markers.batched_colors = colours
                self._draw_frames(step)
                if applied == n:
                    name, rest_joint = joint
                    self.joint_node.position = (step.partial @ np.append(rest_joint, 1.0))[:3]
                    self.joint_label.text = f"{name} = T(θ) · rest {name}"

    def _draw_frames(self, step: Step) -> None:
        """For a rotation: the frame it turns about, at the origin of the point's coordinates
        (drawn beside the hand), and the same joint frame in the posed hand, each with the
        rotation axis drawn."""
        f = step.factor
        if f is None or f.kind != "rotation":
            for node in (self.origin_frame, self.posed_frame, self.axis_node):
                node.visible = False
            return
        self.origin_frame.position = self.origin
        self.origin_label.text = f"{f.name} = {f.formula}: {f.axis} axis of the {f.joint} frame"
        world = step.frame_in_world
        self.posed_frame.wxyz = wxyz_from_matrices(world[None, :3, :3])[0]
        self.posed_frame.position = world[:3, 3]
        self.posed_label.text = f"{f.joint} frame in the posed hand"
        axis = np.eye(3)["xyz".index(f.axis)]
        near = np.stack([-70 * axis, 70 * axis])
        far = (world[:3, :3] @ (0.7 * near).T).T + world[:3, 3]
        self.axis_node.points = np.stack([near + self.origin, far]).astype(np.float32)
        self.axis_node.colors = np.tile(np.array(AXIS_COLOURS[f.axis], np.uint8), (2, 2, 1))
