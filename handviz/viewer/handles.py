"""Handles on the hand: drag a joint and the finger follows by inverse kinematics.

Each fingertip, and on request each PIP, DIP and MCP, carries a translation handle (viser's
transform controls); the palm carries one with rotation rings. What a drag does:

- a fingertip, DIP or PIP: the finger's three parameters move (:func:`handviz.model.ik.solve_ik`
  from the current pose) so that the joint comes as near the handle as it can; the other
  fingers keep their angles. With "Move the hand too" the palm's six follow where the finger
  alone cannot reach.
- an MCP: it sits on the palm, so the palm turns about the wrist to bring it there (and, with
  "Move the hand too", moves).
- the palm: its position and orientation set x, y, z, yaw, pitch and roll; an orientation the
  ranges forbid becomes the nearest reachable one (:func:`handviz.model.ik.place_palm`).

The hand, the sliders and every tab follow during the drag (each update is a change of the
shared pose, one step of the undo history for the whole drag); when the drag ends, every
handle snaps to where its joint really is.

Order: viser hands each drag message to an ``async`` callback on its event loop, which only
queues it; one thread takes the queue in order (start, updates, end) and keeps only the newest
of a run of updates, so a slow solve never piles up and an end is never overtaken.
"""

from __future__ import annotations

import threading
import traceback
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import viser
from scipy.spatial.transform import Rotation

from handviz.model import HandModel
from handviz.model.fingers import FINGERTIPS, JOINT_NAMES
from handviz.model.ik import IKResult, place_palm, solve_ik
from handviz.model.parameters import INDEX, ORIENTATION, PARAMETER_NAMES
from handviz.viewer.scene import sent_together, wxyz_from_matrices
from handviz.viewer.state import PANELS_EVERY_S

if TYPE_CHECKING:
    from handviz.viewer.context import ViewerContext

PALM = "palm"
#: the handle of every joint but the wrist (the palm's handle is at the wrist)
JOINT_HANDLES: tuple[str, ...] = tuple(j for j in JOINT_NAMES if j != "wrist")
#: what the "Handles" control offers: which handles are shown
HANDLE_CHOICES = {
    "fingertips and palm": (*FINGERTIPS, PALM),
    "every joint": (*JOINT_HANDLES, PALM),
    "none": (),
}
#: the gizmos' sizes (mm): the arrows' length, the rings' radius
SCALE_MM = {"tip": 20.0, "joint": 14.0, PALM: 45.0}
#: transform controls limit the translation of one drag; far beyond any hand
_NO_LIMIT = ((-1e6, 1e6),) * 3
#: a drag's values are kept to this many decimals (of a degree, of a mm)
DECIMALS = 6
_WRIST_TURN = tuple(PARAMETER_NAMES[ORIENTATION])  # yaw, pitch, roll


def handle_scale(name: str) -> str:
    """The :data:`SCALE_MM` entry of handle ``name``: "tip", "joint" or "palm"."""
    return PALM if name == PALM else "tip" if name in FINGERTIPS else "joint"


def follow_joint(
    model: HandModel, theta: np.ndarray, joint: str, target: Iterable[float], move_hand: bool
) -> IKResult:
    """The pose with ``joint`` as near ``target`` (world mm) as the drag allows, from ``theta``:
    the joint's finger moves (for an MCP, the palm's orientation); ``move_hand`` frees the
    palm's six where that does not reach."""
    if joint == "wrist" or joint not in JOINT_NAMES:
        raise ValueError(f"no finger joint {joint!r}: the palm's handle places the wrist")
    free = _WRIST_TURN if joint.endswith("_mcp") else None
    return solve_ik(model, {joint: tuple(target)}, theta, free=free, move_hand=move_hand)


def palm_pose(
    model: HandModel, theta: np.ndarray, wxyz: Iterable[float], position: Iterable[float]
) -> np.ndarray:
    """The pose with the palm's frame at ``wxyz`` (scalar first) and the wrist at ``position``,
    the orientation the nearest the ranges allow; the fingers keep their angles."""
    rotation = Rotation.from_quat(np.asarray(tuple(wxyz), dtype=float), scalar_first=True)
    return place_palm(model, theta, rotation, tuple(position)).theta


def handle_poses(model: HandModel, theta: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(position, wxyz) of every handle for a pose: each joint's at the joint, unturned; the
    palm's at the wrist, turned as the palm's frame."""
    pose = model.forward(theta)
    unturned = np.array([1.0, 0.0, 0.0, 0.0])
    out = {name: (pose.joints[name], unturned) for name in JOINT_HANDLES}
    palm = pose.frames["palm"]
    out[PALM] = (palm[:3, 3].copy(), wxyz_from_matrices(palm[None, :3, :3])[0])
    return out


class PlacedJoints:
    """The joints placed by hand (dragged) since the pose last came from elsewhere: "Refine
    from here" keeps them near where they are. A pose from a fit, a preset, a file, a reset, a
    side switch, an undo or redo forgets them; sliders and other drags keep them."""

    KEEP = ("drag", "slider", "position box")

    def __init__(self):
        self._lock = threading.Lock()
        self._names: list[str] = []

    @property
    def names(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(self._names)

    def add(self, joint: str) -> None:
        with self._lock:
            if joint not in self._names:
                self._names.append(joint)

    def pose_changed(self, theta: np.ndarray, source: str) -> None:
        if source not in self.KEEP:
            with self._lock:
                self._names.clear()

    def targets(self, model: HandModel, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Each placed joint at its position in ``theta`` (world mm)."""
        joints = model.forward(theta).joints
        return {name: joints[name].copy() for name in self.names}


@dataclass
class _Message:
    phase: str  # "start", "update", "end"
    name: str  # the handle's: a joint or "palm"
    position: np.ndarray
    wxyz: np.ndarray
    client_id: int | None


class Handles:
    """The handles in the scene, their drags written into the shared pose, and their snapping."""

    def __init__(self, ctx: ViewerContext):
        self.ctx = ctx
        self.server, self.store = ctx.server, ctx.store
        self.move_hand = False
        self.shown: tuple[str, ...] = HANDLE_CHOICES["fingertips and palm"]
        self._lock = threading.RLock()  # the handles' poses and who drags which
        self._dragging: dict[str, int] = {}  # handle -> its drag's number (its history step)
        self._drags = 0
        self._solved: dict[str, tuple] = {}  # handle -> where its drag was solved for last
        self.solves = 0  # drag updates solved (for tests and the benchmark)
        poses = handle_poses(ctx.model, self.store.theta)
        self.controls: dict[str, viser.TransformControlsHandle] = {}
        for name in (*JOINT_HANDLES, PALM):
            position, wxyz = poses[name]
            control = self.server.scene.add_transform_controls(
                f"/handles/{name}",
                scale=SCALE_MM[handle_scale(name)],
                line_width=3.0 if name == PALM else 2.0,
                disable_rotations=name != PALM,
                disable_sliders=name != PALM and name not in FINGERTIPS,
                translation_limits=_NO_LIMIT,
                depth_test=False,
                position=position,
                wxyz=wxyz,
                visible=name in self.shown,
            )
            control.on_update(self._received)
            self.controls[name] = control
        self._queue: deque[_Message] = deque()
        self._cond = threading.Condition()
        self._busy = False
        self._stopped = False
        self._thread = threading.Thread(target=self._work, name="handviz-drag", daemon=True)
        self._thread.start()
        ctx.store.subscribe(self._pose_changed, PANELS_EVERY_S)

    def close(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)

    # -- what is shown ----------------------------------------------------------------------
    def show(self, choice: str) -> None:
        """Show the handles of a :data:`HANDLE_CHOICES` entry (placed first, then shown)."""
        names = HANDLE_CHOICES[choice]
        with self._lock:
            self.shown = names
            self._place(handle_poses(self.ctx.model, self.store.theta), names)
            with sent_together(self.server):
                for name, control in self.controls.items():
                    control.visible = name in names

    def _place(self, poses: dict, names: Iterable[str]) -> None:
        """Move handles to their joints (with the lock held), but those being dragged."""
        with sent_together(self.server):
            for name in names:
                if name in self._dragging:
                    continue
                position, wxyz = poses[name]
                control = self.controls[name]
                control.position = position
                if name == PALM:
                    control.wxyz = wxyz

    def _pose_changed(self, theta: np.ndarray, source: str) -> None:
        with self._lock:
            self._place(handle_poses(self.ctx.model, theta), self.shown)

    # -- drags ------------------------------------------------------------------------------
    async def _received(self, event: viser.TransformControlsEvent) -> None:
        """On viser's event loop: queue the message; an update replaces a waiting one of the
        same handle."""
        name = event.target.name.rsplit("/", 1)[-1]
        message = _Message(
            event.phase,
            name,
            np.array(event.target.position, dtype=float),
            np.array(event.target.wxyz, dtype=float),
            event.client_id,
        )
        with self._cond:
            last = self._queue[-1] if self._queue else None
            if (
                message.phase == "update"
                and last is not None
                and last.phase == "update"
                and last.name == name
            ):
                self._queue[-1] = message
            else:
                self._queue.append(message)
            self._cond.notify_all()

    def idle(self, timeout: float = 5.0) -> bool:
        """Wait until every queued drag message has been handled (tests and benchmarks)."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._queue and not self._busy, timeout)

    def _work(self) -> None:
        # load the compiled solver now (numba's cache, or on a fresh install its compilation,
        # seconds), not at the first drag
        try:
            follow_joint(self.ctx.model, self.store.theta, "I_tip", (0.0, 0.0, 0.0), False)
        except Exception:
            traceback.print_exc()
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._queue or self._stopped)
                if self._stopped:
                    return
                message = self._queue.popleft()
                self._busy = True
            try:
                self._handle(message)
            except Exception:  # a bad drag must not stop the handles
                traceback.print_exc()
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _handle(self, message: _Message) -> None:
        name = message.name
        with self._lock:
            if message.phase == "start" or name not in self._dragging:
                if message.phase == "end":
                    return  # an end without its drag (the handle was shown mid-drag)
                self._drags += 1
                self._dragging[name] = self._drags
            drag = self._dragging[name]
            where = (drag, tuple(message.position), tuple(message.wxyz))
            new = message.phase != "start" and self._solved.get(name) != where
            self._solved[name] = where
        if new:  # an end where the last update was adds nothing
            self.drag_to(name, message.position, message.wxyz, drag)
        if message.phase == "end":
            with self._lock:
                self._dragging.pop(name, None)
                self._solved.pop(name, None)
                if name != PALM:
                    self.ctx.placed.add(name)
                # every handle where its joint is, the dragged one included
                self._place(handle_poses(self.ctx.model, self.store.theta), self.shown)

    def drag_to(
        self, name: str, position: np.ndarray, wxyz: np.ndarray, drag: int | None = None
    ) -> bool:
        """Move the pose as a drag of handle ``name`` to ``position`` (and the palm's to
        ``wxyz``) does; ``drag`` numbers the drag (its changes are one history step)."""
        model, theta = self.ctx.model, self.store.theta
        if name == PALM:
            new, names = palm_pose(model, theta, wxyz, position), PARAMETER_NAMES[:6]
        else:
            result = follow_joint(model, theta, name, position, self.move_hand)
            new, names = result.theta, result.free
        # the solver's last bits off (a -1e-12 would show as -0.0; + 0.0 makes -0.0 a 0)
        changed = {p: round(float(new[INDEX[p]]), DECIMALS) + 0.0 for p in names}
        self.solves += 1
        # only what the drag moves: a slider moved meanwhile in another tab keeps its value
        gesture = None if drag is None else ("drag", drag)
        return self.store.set_values(changed, "drag", gesture=gesture)
