"""The pose panel: 21 sliders in the seed's groups, derived DIPs, presets, pose files, /fk body,
undo and redo, the hand's side, and the handles on the hand.

Every tab sees the same sliders (they are server-level GUI elements) and the same pose (the
:class:`PoseStore`). A slider writes into the store; a change from anywhere else (a fit, a
preset, a file, a handle) is written back into the sliders, which then see no change and stop.
The groups start closed; clicking a part of the hand in the 3D view opens its finger's (the
palm: the wrist's). A slider's messages less than :data:`SLIDER_PAUSE_S` apart are one step of
the undo history (one drag of the slider).
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Mapping

import numpy as np
import viser

from handviz.model.fingers import finger_of
from handviz.model.parameters import (
    INDEX,
    PARAMETERS,
    ParameterError,
    dip_from_pip,
    prepare_theta,
    theta_to_mapping,
)
from handviz.model.presets import PRESETS, preset_theta
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.handles import HANDLE_CHOICES, Handles
from handviz.viewer.scene import segment_title
from handviz.viewer.state import PANELS_EVERY_S

#: Working range of the wrist position sliders (mm); the number boxes take any value.
POSITION_RANGES = {"x": (-500.0, 500.0), "y": (-500.0, 500.0), "z": (-1500.0, 500.0)}
ANGLE_STEP = 0.5
POSITION_STEP = 1.0
#: a slider's updates closer together than this (s) are one drag: one step of the history
SLIDER_PAUSE_S = 1.0

GROUP_TITLES = {
    "wrist position": "Wrist position (mm)",
    "wrist rotation": "Wrist rotation (deg)",
    "thumb": "Thumb (T)",
    "index": "Index (I)",
    "middle": "Middle (M)",
    "ring": "Ring (R)",
    "little": "Little (L)",
}


def pose_document(theta: np.ndarray) -> dict:
    """The pose as the body of ``POST /fk``; also the pose file the viewer saves and loads."""
    return {"theta": theta_to_mapping(theta), "clamp": False}


def pose_text(theta: np.ndarray) -> str:
    """The /fk body as readable JSON, rounded to 1e-4 (well below any slider step)."""
    rounded = {k: round(v, 4) + 0.0 for k, v in theta_to_mapping(theta).items()}
    return json.dumps({"theta": rounded, "clamp": False}, indent=1)


def parse_pose_document(data: bytes | str | Mapping | list) -> np.ndarray:
    """A pose file's content as a checked 21-array.

    Accepts ``{"theta": {name: value}}``, ``{"theta": [21 numbers]}`` (with optional ``clamp``),
    a bare mapping or a list. Raises ValueError (ParameterError) naming the problem.
    """
    if isinstance(data, bytes | str):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"not valid JSON: {exc}") from None
    clamp = False
    if isinstance(data, Mapping) and "theta" in data:
        clamp = bool(data.get("clamp", False))
        data = data["theta"]
    if not isinstance(data, Mapping | list):
        raise ValueError('expected {"theta": {name: value, ...}} or a list of 21 numbers')
    theta, _ = prepare_theta(data, clamp=clamp)
    return theta


#: the parameter groups a click on a segment opens: its finger's, or the wrist's for the palm
WRIST_GROUPS = ("wrist position", "wrist rotation")


def groups_of(segment: str) -> tuple[str, ...]:
    """The slider groups that move ``segment``: its finger, or (the palm) the wrist."""
    finger = finger_of(segment)
    return WRIST_GROUPS if finger is None else (finger.title,)


class PosePanel(Panel):
    """The 21 sliders in the seed's groups, presets, pose files and the /fk body."""

    title = "Pose"
    help = (
        "The 21 pose parameters of the hand, in the seed's groups (degrees and mm); every tab "
        "sees the same pose. **Try:** drag a fingertip's handle in the 3D view, then *Undo*; "
        "click a finger to open its sliders here, or press *fist*."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        self.store = ctx.store
        self._lock = threading.RLock()  # the sliders are rebuilt when a folder is opened
        self.sliders: dict[str, viser.GuiSliderHandle] = {}
        self.dip_boxes: dict[str, viser.GuiNumberHandle] = {}
        self.folders: dict[str, viser.GuiFolderHandle] = {}
        self._holders: dict[str, viser.GuiFolderHandle] = {}
        self._params: dict[str, list] = {}
        for p in PARAMETERS:
            self._params.setdefault(p.group, []).append(p)
        gui = ctx.gui
        self._gestures: dict[str, tuple[tuple, float]] = {}  # slider -> (its drag, last time)
        self._gesture_count = itertools.count()

        with gui.add_folder("Pose tools", expand_by_default=True):
            with gui.add_folder(None):
                self.undo = gui.add_button(
                    "Undo", icon=viser.Icon.ARROW_BACK_UP, disabled=True, hint="The last change"
                )
                self.redo = gui.add_button(
                    "Redo", icon=viser.Icon.ARROW_FORWARD_UP, disabled=True, hint="Again"
                )
            self.undo.on_click(lambda event: self.store.undo())
            self.redo.on_click(lambda event: self.store.redo())
            self.side = gui.add_dropdown(
                "Hand",
                options=("right", "left"),
                initial_value=self.store.side,
                hint="A left hand is the right one's mirror image (the same parameters)",
            )
            self.side.on_update(self._on_side)
            self.presets = gui.add_button_group("Preset", options=list(PRESETS))
            self.presets.on_click(self._on_preset)
            self.reset = gui.add_button(
                "Reset", hint="Rest pose (fingers straight) at the starting wrist placement"
            )
            self.reset.on_click(lambda event: self.store.set(ctx.session.home, "reset"))
            self.save = gui.add_button("Save pose (JSON)", hint="Download the pose file")
            self.save.on_click(self._on_save)
            self.load = gui.add_upload_button(
                "Load pose (JSON)", mime_type="application/json", hint="A pose file or /fk body"
            )
            self.load.on_upload(self._on_load)

        with gui.add_folder("Handles on the hand", expand_by_default=True):
            gui.add_markdown(
                "Drag a handle: the finger follows (the other fingers stay); the palm's rings "
                "turn the hand. Then *Refine from here* in the Fit tab fits the frame from "
                "your pose."
            )
            self.handle_choice = gui.add_dropdown(
                "Handles",
                options=list(HANDLE_CHOICES),
                initial_value="fingertips and palm",
                hint="Every joint: the MCP, PIP and DIP handles too",
            )
            self.move_hand = gui.add_checkbox(
                "Move the hand too",
                False,
                hint="Where the finger alone cannot reach the handle, the palm follows",
            )
        self.handles = Handles(ctx)
        self.handle_choice.on_update(lambda event: self.handles.show(event.target.value))
        self.move_hand.on_update(
            lambda event: setattr(self.handles, "move_hand", bool(event.target.value))
        )

        for group in self._params:
            # a folder opens only when made: each sits in a frameless one, to be made again
            self._holders[group] = gui.add_folder(None)
            self._build_group(group, expanded=False)

        with gui.add_folder("Pose as POST /fk body", expand_by_default=False):
            self.body = gui.add_text(
                "JSON",
                pose_text(self.store.theta),
                multiline=True,
                hint="Copy this as the body of POST /fk; paste a body here to apply it",
            )
            self.body.on_update(self._on_body_edit)
            # typing goes through half-written JSON: its problems are a line here, not notices
            self.body_status = gui.add_markdown("")

        ctx.store.subscribe(self._on_pose, PANELS_EVERY_S)
        ctx.scene.hand.on_click(self._on_segment_click)

    def close(self) -> None:
        self.handles.close()

    # -- building -------------------------------------------------------------------------
    def _build_group(self, group: str, expanded: bool) -> None:
        gui = self.ctx.gui
        theta = self.store.theta
        with (
            self._holders[group],
            gui.add_folder(GROUP_TITLES[group], expand_by_default=expanded) as folder,
        ):
            self.folders[group] = folder
            for p in self._params[group]:
                self.sliders[p.name] = self._add_slider(gui, p, theta[INDEX[p.name]])
            if group == "wrist position":
                self.position_box = gui.add_vector3(
                    "x y z (any)",
                    tuple(float(v) for v in theta[:3]),
                    step=POSITION_STEP,
                    hint="Wrist position in mm, any value (the sliders cover a working range)",
                )
                self.position_box.on_update(self._on_position_box)
            finger = finger_of(self._params[group][0].name)
            if finger is not None and finger.coupled:
                pip = theta[INDEX[finger.flexion]]
                self.dip_boxes[finger.letter] = gui.add_number(
                    f"dip_{finger.letter} = 2/3 pip",
                    float(dip_from_pip(pip)),
                    disabled=True,
                    hint="Derived: the DIP follows 2/3 of the PIP (not a parameter)",
                )

    def _add_slider(self, gui: viser.GuiApi, p, value: float) -> viser.GuiSliderHandle:
        if p.unit == "mm":
            lo, hi = POSITION_RANGES[p.name]
            lo, hi = min(lo, value), max(hi, value)
            step = POSITION_STEP
        else:
            lo, hi, step = p.min, p.max, ANGLE_STEP
        slider = gui.add_slider(
            p.name,
            min=float(lo),
            max=float(hi),
            step=step,
            initial_value=float(value),
            hint=f"{p.meaning}, {p.range_text}",
        )

        def on_update(event: viser.GuiEvent, name: str = p.name) -> None:
            if event.client is None:
                return  # set by the server from the store: nothing new
            value = float(event.target.value)
            self.store.set_values({name: value}, "slider", gesture=self._slider_drag(name))

        slider.on_update(on_update)
        return slider

    def _slider_drag(self, name: str) -> tuple:
        """The drag a slider's update belongs to: the last one if it came less than
        :data:`SLIDER_PAUSE_S` ago, else a new one."""
        now = time.monotonic()
        with self._lock:
            drag, last = self._gestures.get(name, ((), -SLIDER_PAUSE_S))
            if now - last >= SLIDER_PAUSE_S:
                drag = ("slider", name, next(self._gesture_count))
            self._gestures[name] = (drag, now)
        return drag

    def open_group(self, group: str) -> None:
        """Open (expand) a group's folder in every tab: viser opens a folder only when it is
        made, so it is made again, open, with the current values."""
        with self._lock:
            self.folders[group].remove()
            self._build_group(group, expanded=True)

    def _on_segment_click(self, segment: str, event: viser.SceneNodePointerEvent) -> None:
        groups = groups_of(segment)
        for group in groups:
            self.open_group(group)
        names = " and ".join(GROUP_TITLES[g] for g in groups)
        event.client.add_notification(
            f"{segment_title(segment)}: {names}",
            "Its sliders are open in the Pose tab.",
            auto_close_seconds=3.0,
        )

    # -- store -> widgets -----------------------------------------------------------------
    def _on_pose(self, theta: np.ndarray, source: str) -> None:
        with self._lock:
            for name, slider in self.sliders.items():
                v = float(theta[INDEX[name]])
                if name in POSITION_RANGES and not (slider.min <= v <= slider.max):
                    slider.min, slider.max = min(slider.min, v), max(slider.max, v)
                slider.value = v
            self.position_box.value = tuple(float(v) for v in theta[:3])
            for letter, box in self.dip_boxes.items():
                box.value = round(float(dip_from_pip(theta[INDEX[f"pip_{letter}"]])), 3)
            self.body.value = pose_text(theta)
            self.side.value = self.store.side
            history = self.store.history
            if self.undo.disabled != (history.undo_steps == 0):
                self.undo.disabled = history.undo_steps == 0
            if self.redo.disabled != (history.redo_steps == 0):
                self.redo.disabled = history.redo_steps == 0

    # -- widgets -> store -----------------------------------------------------------------
    def _on_position_box(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        x, y, z = (float(v) for v in event.target.value)
        try:
            self.store.set_values({"x": x, "y": y, "z": z}, "position box")
        except ParameterError as exc:
            self.ctx.notify(event.client, "Position not applied", str(exc))

    def _on_side(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            self.store.set_side(event.target.value)

    def _on_preset(self, event: viser.GuiEvent) -> None:
        self.store.set(preset_theta(event.target.value, self.store.theta), "preset")

    def _on_save(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        data = json.dumps(pose_document(self.store.theta), indent=2).encode()
        event.client.send_file_download("pose.json", data, save_immediately=True)

    def _on_load(self, event: viser.GuiEvent) -> None:
        upload = event.target.value
        try:
            theta = parse_pose_document(upload.content)
        except ValueError as exc:
            self.ctx.notify(event.client, f"Pose file {upload.name!r} not loaded", str(exc))
            return
        self.store.set(theta, "file")

    def _on_body_edit(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # our own update of the text
        try:
            theta = parse_pose_document(event.target.value)
        except ValueError as exc:
            self.body_status.content = f"_Not applied: {exc}_"
            return
        self.body_status.content = "_Applied._"
        self.store.set(theta, "text")
