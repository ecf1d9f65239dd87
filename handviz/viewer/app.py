"""The viewer application: one viser server, the shared parts, and the panels, composed.

Data flow: sliders, presets, files and fits write the :class:`PoseStore`; its listeners move
the hand (first, so a slider reaches the scene fastest), then the panels in their order (the
widgets, then the slower views in latest-wins background runners). The session's player shows
each frame's points; the panels listen to it. Adding a panel: a module with a
:class:`~handviz.viewer.context.Panel` subclass, and its line in :data:`PANELS`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import viser

from handviz.model import HandModel
from handviz.viewer.animate import AnimatePanel
from handviz.viewer.annotate import AnnotatePanel
from handviz.viewer.backends import Backends
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.export import ExportPanel
from handviz.viewer.feeds import DEMO_DIR
from handviz.viewer.fitting import FitPanel
from handviz.viewer.handles import PlacedJoints
from handviz.viewer.playback import PlaybackPanel
from handviz.viewer.pose import PosePanel
from handviz.viewer.scene import SceneDrawing
from handviz.viewer.session import Notices, Session
from handviz.viewer.state import PANELS_EVERY_S, PoseStore
from handviz.viewer.teaching import TeachPanel
from handviz.viewer.view import ViewPanel

#: The tabs, in order.
PANELS: tuple[type[Panel], ...] = (
    PosePanel,
    PlaybackPanel,
    ViewPanel,
    FitPanel,
    TeachPanel,
    AnimatePanel,
    AnnotatePanel,
    ExportPanel,
)

P = TypeVar("P", bound=Panel)


class ViewerApp:
    """The viewer: ``ViewerApp(...)`` starts serving at once; ``stop()`` ends it.

    ``idle_without_tabs``: while no tab is open the player plays nothing (tests that drive
    the app without a browser turn it off).
    """

    def __init__(
        self,
        model: HandModel | None = None,
        backends: Backends | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        verbose: bool = False,
        demo_dir: Path = DEMO_DIR,
        idle_without_tabs: bool = True,
    ):
        self.model = model if model is not None else HandModel()
        self.backends = backends if backends is not None else Backends()
        self.host = host
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.gui.configure_theme(
            control_width="large", show_share_button=False, brand_color=(214, 120, 60)
        )
        self.server.gui.set_panel_label("handviz")
        self.store = PoseStore(side=self.model.side)
        self.scene = SceneDrawing(self.server, self.model)
        self.scene.show_pose(self.store.theta)
        # the hand first: a new side's drawing, then each pose
        self.store.on_side(lambda side: self.scene.set_model(self.model.with_side(side)))
        self.store.subscribe(lambda theta, source: self.scene.show_pose(theta))
        self.notices = Notices(self.server)
        self.session = Session(
            self.server, self.store, self.backends, self.notices, demo_dir, idle_without_tabs
        )
        self.player = self.session.player
        placed = PlacedJoints()
        self.store.subscribe(placed.pose_changed, PANELS_EVERY_S)
        self.context = ViewerContext(
            self.server,
            self.model,
            self.store,
            self.scene,
            self.session,
            self.backends,
            self.notices,
            placed,
        )
        self.panels: dict[type[Panel], Panel] = {}
        tabs = self.server.gui.add_tab_group()
        for kind in PANELS:
            with tabs.add_tab(kind.title):
                self.server.gui.add_markdown(kind.help)
                self.panels[kind] = kind(self.context)

    def panel(self, kind: type[P]) -> P:
        """The panel of that class."""
        return self.panels[kind]  # type: ignore[return-value]

    # -- addresses and lifetime -----------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def stop(self) -> None:
        self.session.close()
        for panel in reversed(self.panels.values()):
            panel.close()
        self.server.stop()
