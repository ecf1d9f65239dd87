"""The view panel: how the scene is drawn, and where the camera looks.

It draws each frame's points (cut to the hand, thinned, beside the model or over it, coloured
by depth or by their distance to the model's surface) and frames a tab's camera on the hand:
every new tab starts that way.
"""

from __future__ import annotations

import numpy as np
import viser

from handviz.model import HandModel
from handviz.model.sdf import PrimitiveSet
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.feeds import DEFAULT_MAX_POINTS, Feed, ViewFrame, intrinsics_size
from handviz.viewer.scene import distance_colours, frame_client
from handviz.viewer.state import PANELS_EVERY_S, LatestWorker

SCALE_GRADIENT = "linear-gradient(90deg, rgb(40,170,80), rgb(240,200,40), rgb(220,40,40))"


def legend_html(scale_mm: float) -> str:
    return (
        '<div style="font-size:0.8em;margin:0 0.5em">'
        "distance of each point to the model surface"
        f'<div style="height:10px;border-radius:3px;background:{SCALE_GRADIENT}"></div>'
        '<div style="display:flex;justify-content:space-between">'
        f"<span>0 mm</span><span>{scale_mm / 2:g} mm</span><span>≥ {scale_mm:g} mm</span>"
        "</div></div>"
    )


class DistanceField:
    """Signed distances of points to the posed model's surface (compiled, 3 ms for 8k)."""

    def __init__(self, model: HandModel):
        self._model = model
        self._prims = PrimitiveSet.from_primitives(model.primitives())

    def __call__(self, points: np.ndarray, theta: np.ndarray) -> np.ndarray:
        frames = self._model.forward(theta, clamp=True).frame_array
        d, _, _ = self._prims.nearest(points, self._prims.world_transforms(frames)[None])
        return d[0]


class ViewPanel(Panel):
    """The camera, the points' options and colours, joint frames and labels."""

    title = "View"
    help = (
        "How the scene is drawn: the depth points (beside the model or over it), their "
        "colours, joint frames and labels. **Try:** orbit away with the mouse, then press "
        "*Frame the hand*; click a part of the hand to open its sliders in the Pose tab."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        gui, scene, session = ctx.gui, ctx.scene, ctx.session
        self._distance = DistanceField(ctx.model)
        self._new_feed = False
        self.frame_hand = gui.add_button(
            "Frame the hand",
            icon=viser.Icon.FOCUS_2,
            hint="Move this tab's camera onto the hand, large",
        )
        self.hide_points = gui.add_checkbox("Hide points", False, hint="The model alone")
        self.cloud_apart = gui.add_checkbox(
            "Points beside the model", True, hint="Off: points overlaid on the model"
        )
        self.hand_only = gui.add_checkbox(
            "Hand points only",
            session.hand_only,
            hint="Cut the hand out of the frame (segmentation); off: every point",
        )
        self.max_points = gui.add_slider(
            "Max points", min=1000, max=100_000, step=1000, initial_value=DEFAULT_MAX_POINTS
        )
        self.point_size = gui.add_slider(
            "Point size (mm)", min=0.5, max=8.0, step=0.5, initial_value=2.5
        )
        with gui.add_folder("Points coloured by distance"):
            self.colour = gui.add_checkbox("Colour by distance", True)
            self.scale = gui.add_slider(
                "Scale (mm)", min=2.0, max=50.0, step=1.0, initial_value=20.0
            )
            self.legend = gui.add_html(legend_html(self.scale.value))
            self.distance_text = gui.add_markdown("")
        with gui.add_folder("Joints", expand_by_default=False):
            self.joint_frames = gui.add_checkbox("Joint frames (axes)", False)
            self.joint_labels = gui.add_checkbox("Joint labels", False)
        scene.set_cloud_apart(True)
        #: recolours the points when the pose changes (latest wins)
        self.colour_runner = LatestWorker(self._recolour, "handviz-colours")

        self.frame_hand.on_click(self._on_frame_hand)
        self.hide_points.on_update(lambda e: scene.set_points_hidden(e.target.value))
        self.cloud_apart.on_update(lambda e: scene.set_cloud_apart(e.target.value))
        self.hand_only.on_update(self._on_prepare_option)
        self.max_points.on_update(self._on_prepare_option)
        self.point_size.on_update(lambda e: scene.set_point_size(e.target.value))
        self.colour.on_update(lambda e: self.colour_runner.submit())
        self.scale.on_update(self._on_scale)
        self.joint_frames.on_update(lambda e: scene.set_joint_frames_visible(e.target.value))
        self.joint_labels.on_update(lambda e: scene.set_labels_visible(e.target.value))
        session.on_feed(self._feed_changed)
        session.on_frame(self._draw_frame)
        ctx.on_model(self._model_changed)
        ctx.store.subscribe(self._pose_changed, PANELS_EVERY_S)
        ctx.server.on_client_connect(self._frame_tab)

    def close(self) -> None:
        self.colour_runner.stop()

    # -- camera -----------------------------------------------------------------------------
    def _on_frame_hand(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            frame_client(event.client, self.ctx.scene.hand_extent(with_points=False))

    def _frame_tab(self, client: viser.ClientHandle) -> None:
        """A new tab sees the hand large for its own size (the initial camera assumes one),
        and the points beside it when they are the hand's."""
        if client.client_id not in self.ctx.server.get_clients():
            return  # closed already
        frame_client(client, self.ctx.scene.hand_extent(with_points=bool(self.hand_only.value)))

    def _feed_changed(self, feed: Feed | None, message: str) -> None:
        self._new_feed = feed is not None
        size = None if feed is None else intrinsics_size(feed.intrinsics)
        if size is not None:
            self.ctx.scene.show_sensor(*size)

    # -- points -----------------------------------------------------------------------------
    def _on_prepare_option(self, event: viser.GuiEvent) -> None:
        session = self.ctx.session
        session.hand_only = bool(self.hand_only.value)
        session.max_points = int(self.max_points.value)
        session.refresh()

    def _on_scale(self, event: viser.GuiEvent) -> None:
        self.legend.content = legend_html(event.target.value)
        self.colour_runner.submit()

    def _draw_frame(self, frame: ViewFrame) -> None:
        scene = self.ctx.scene
        scene.show_points(frame.points, self._colours(frame.points, self.ctx.store.theta))
        if self._new_feed:  # new tabs start on the new feed's hand
            self._new_feed = False
            scene.set_camera_home()

    def _colours(self, points: np.ndarray, theta: np.ndarray) -> np.ndarray | None:
        if not self.colour.value or len(points) == 0:
            return None
        d = self._distance(points, theta)
        self.distance_text.content = (
            f"median |distance| **{np.median(np.abs(d)):.1f} mm** over {len(d):,} points"
        )
        return distance_colours(d, float(self.scale.value))

    def _model_changed(self, model: HandModel) -> None:
        self._distance = DistanceField(model)  # a left hand's surface is mirrored

    def _pose_changed(self, theta: np.ndarray, source: str) -> None:
        if self.ctx.session.current is not None:
            self.colour_runner.submit()

    def _recolour(self, _=None) -> None:
        frame = self.ctx.session.current
        if frame is None:
            return
        colours = self._colours(frame.points, self.ctx.store.theta)
        if colours is None:
            self.ctx.scene.show_points(frame.points)  # back to depth colours
        else:
            self.ctx.scene.recolour_points(colours)
