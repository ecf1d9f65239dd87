""" "The hand is here": one click on the depth points says where the hand is (issue 12).

A click anywhere in the scene comes as a ray (viser's scene click). The point it lands on is the
drawn point nearest the camera within a few millimetres of the ray; taken back to the frame's
world (the points may be drawn beside the model) and projected with the frame's intrinsics, it
is the pixel the segmentation looks for the hand at (``segment_hand(frame, near=(u, v))``). The
frame on screen is cut around it at once, so the next fit gets that hand; each new frame looks
for the hand where the previous one found it, so tracking follows it from there
(:meth:`handviz.viewer.session.Session.point_at`). A marker shows the point; a click on the
marker, or *Clear*, forgets it. A click on the model is the model's (it opens that part's
sliders); a click on nothing is a notice in that tab.
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from handviz.depth.camera import project
from handviz.viewer.context import ViewerContext
from handviz.viewer.feeds import Feed, ViewFrame
from handviz.viewer.scene import HAND_POINT_RADIUS_MM
from handviz.viewer.session import reason
from handviz.viewer.view import DistanceField

#: a click lands on a point within this many point sizes of its ray (at least PICK_MIN_MM)
PICK_POINT_SIZES = 3.0
PICK_MIN_MM = 6.0
#: the ray is probed for the model's surface this finely (mm)
RAY_STEP_MM = 1.0


def pick_point(
    points: np.ndarray, origin: np.ndarray, direction: np.ndarray, radius_mm: float
) -> tuple[int, float] | None:
    """(index, distance along the ray) of the point a click's ray lands on: the nearest to the
    camera of the points in front of it within ``radius_mm`` of the ray; None if there is none."""
    if len(points) == 0:
        return None
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    rel = np.asarray(points, dtype=float) - np.asarray(origin, dtype=float)
    along = rel @ d
    across = np.linalg.norm(rel - along[:, None] * d, axis=1)
    near = (along > 0) & (across <= radius_mm)
    if not near.any():
        return None
    index = int(np.argmin(np.where(near, along, np.inf)))
    return index, float(along[index])


def ray_passes(point: np.ndarray, origin: np.ndarray, direction: np.ndarray, radius: float) -> bool:
    """Whether the ray passes within ``radius`` of ``point``, in front of its origin."""
    return pick_point(np.asarray(point)[None], origin, direction, radius) is not None


def pixel_of(point: np.ndarray, intrinsics) -> tuple[float, float]:
    """The pixel (u, v) a world point (mm) is seen at by a camera with ``intrinsics``."""
    u, v, depth = project(np.asarray(point, dtype=float)[None], intrinsics)
    if not depth[0] > 0:
        raise ValueError(f"the point {np.round(point, 1).tolist()} is behind the sensor")
    return float(u[0]), float(v[0])


class HandPointer:
    """The Fit tab's "The hand is here": the scene's clicks, the marker, a status and Clear."""

    def __init__(self, ctx: ViewerContext):
        self.ctx = ctx
        self._lock = threading.Lock()
        self._distance = DistanceField(ctx.model)
        gui = ctx.gui
        with gui.add_folder("The hand is here"):
            self.status = gui.add_markdown(self._idle_text())
            self.clear = gui.add_button(
                "Clear the hand's point", disabled=True, hint="Let the segmentation find it"
            )
        self.clear.on_click(lambda event: self.forget(event.client))
        ctx.server.scene.on_click()(self._on_click)
        ctx.session.on_frame(self._frame_shown)
        ctx.session.on_feed(self._feed_changed)

    @staticmethod
    def _idle_text() -> str:
        return (
            "_Click on the depth points where the hand is: the next fit (and the points "
            "shown) take the hand there, and tracking follows it._"
        )

    # -- clicks -----------------------------------------------------------------------------
    def _on_click(self, event: viser.SceneClickEvent) -> None:
        with self._lock:
            self.click(event.client, np.array(event.ray_origin), np.array(event.ray_direction))

    def click(
        self, client: viser.ClientHandle | None, origin: np.ndarray, direction: np.ndarray
    ) -> str:
        """One click's ray (world mm): "set", "cleared", "model" (the model's click), "nothing"
        (no point there: a notice) or "refused" (no hand there: a notice)."""
        scene, session = self.ctx.scene, self.ctx.session
        drawn, offset = scene.drawn_cloud()
        at = session.hand_at
        marker = 1.5 * HAND_POINT_RADIUS_MM
        if at is not None and ray_passes(at.point + offset, origin, direction, marker):
            self.forget(client)
            return "cleared"
        radius = max(PICK_POINT_SIZES * float(scene.cloud.point_size), PICK_MIN_MM)
        hit = pick_point(drawn, origin, direction, radius)
        on_model = self._model_along(origin, direction)
        if on_model is not None and (hit is None or on_model < hit[1]):
            return "model"
        if hit is None:
            self.ctx.notify(
                client,
                "No depth point there",
                "That click is on no point of the frame. Click on the depth points where the "
                "hand is (View: Hide points off; Hand points only off shows every point).",
            )
            return "nothing"
        point = drawn[hit[0]] - offset
        frame = session.current
        try:
            if frame is None:
                raise ValueError("there is no frame on screen")
            intr = getattr(frame.raw, "intrinsics", None)
            if intr is None:
                raise ValueError("this source's frames have no intrinsics to find the pixel")
            pixel = pixel_of(point, intr)
            shown = session.point_at(pixel, point)
        except ValueError as exc:
            self.ctx.notify(client, "No hand at that point", reason(exc) + " Nothing changed.")
            return "refused"
        if client is not None:
            client.add_notification(
                "The hand is here",
                f"{len(shown.hand.points):,} points of the hand at pixel ({pixel[0]:.0f}, "
                f"{pixel[1]:.0f}). Click the marker to clear it.",
                auto_close_seconds=4.0,
            )
        return "set"

    def _model_along(self, origin: np.ndarray, direction: np.ndarray) -> float | None:
        """How far along the ray it enters the posed model, None if it misses it."""
        joints = self.ctx.scene.joints
        d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
        along = (joints - origin) @ d
        lo, hi = max(along.min() - 60.0, 0.0), along.max() + 60.0
        if hi <= lo:
            return None
        t = np.arange(lo, hi, RAY_STEP_MM)
        inside = self._distance(origin + t[:, None] * d, self.ctx.store.theta) <= 0
        return float(t[np.argmax(inside)]) if inside.any() else None

    def forget(self, client: viser.ClientHandle | None = None) -> None:
        """Clear the point: the segmentation finds the hand by itself again."""
        self.ctx.session.clear_hand_at()
        self.ctx.scene.show_hand_point(None)
        self.clear.disabled = True
        self.status.content = self._idle_text()

    # -- the frames -------------------------------------------------------------------------
    def _show(self, frame: ViewFrame) -> None:
        at = self.ctx.session.hand_at
        if at is None:
            return
        self.ctx.scene.show_hand_point(at.point)
        self.clear.disabled = False
        u, v = at.pixel
        if frame.hand is None:
            self.status.content = (
                f"**The hand is here**: pixel ({u:.0f}, {v:.0f}); _frame {frame.index}: "
                f"{frame.note}_"
            )
            return
        self.status.content = (
            f"**The hand is here**: pixel ({u:.0f}, {v:.0f}) in frame {frame.index}, "
            f"{len(frame.hand.points):,} points. The points shown and fitted are the hand "
            "there; each new frame looks for it where the last one found it. Click the "
            "marker, or *Clear*, to let the segmentation choose again."
        )

    def _frame_shown(self, frame: ViewFrame) -> None:
        self._show(frame)

    def _feed_changed(self, feed: Feed | None, message: str) -> None:
        self.ctx.scene.show_hand_point(None)
        self.clear.disabled = True
        self.status.content = self._idle_text()
