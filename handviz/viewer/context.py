"""What the panels share (:class:`ViewerContext`), and what a panel is (:class:`Panel`).

A panel is one tab: a module with one :class:`Panel` subclass that builds its GUI handles from
the context, owns their callbacks, and listens to the shared state it shows (the pose store,
the session's frames). Panels talk to each other only through that shared state.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import viser

from handviz.model import HandModel
from handviz.viewer.backends import Backends
from handviz.viewer.handles import PlacedJoints
from handviz.viewer.player import Player
from handviz.viewer.scene import SceneDrawing
from handviz.viewer.session import Notices, Session
from handviz.viewer.state import PoseStore


@dataclass(frozen=True)
class ViewerContext:
    """The viewer's shared parts, given to every panel."""

    server: viser.ViserServer
    hand: HandModel  # the viewer's hand (its geometry); see ``model`` for the side shown
    store: PoseStore  # the one pose (and side) every tab sees
    scene: SceneDrawing  # the hand, the ghost, the points, the sensor
    session: Session  # the feed, the frame on screen, the home pose
    backends: Backends
    notices: Notices
    placed: PlacedJoints  # the joints dragged into place ("Refine from here" keeps them)

    @property
    def gui(self) -> viser.GuiApi:
        return self.server.gui

    @property
    def player(self) -> Player:
        return self.session.player

    @property
    def model(self) -> HandModel:
        """The hand drawn, fitted, solved for and taught now: the store's side of ``hand``."""
        return self.hand.with_side(self.store.side)

    def on_model(self, listener: Callable[[HandModel], None]) -> None:
        """``listener(model)`` when the hand changes side (the switch, an undo), before the
        pose's listeners hear of the change; use ``ctx.model`` rather than keeping one."""
        self.store.on_side(lambda side: listener(self.hand.with_side(side)))

    def notify(self, client: viser.ClientHandle | None, title: str, body: str) -> None:
        """An error notice in one tab (``client``) or in every tab (None)."""
        self.notices.notify(client, title, body)


class Panel:
    """One tab of the viewer. Subclasses name the tab (``title``: six fit in one row of the
    panel without icons), say in ``help`` what the panel does and one thing to try, and build
    their GUI in ``__init__``."""

    title: ClassVar[str]
    help: ClassVar[str]

    def __init__(self, ctx: ViewerContext):
        self.ctx = ctx

    def close(self) -> None:
        """Stop what the panel started (threads, processes); the viewer is stopping."""
