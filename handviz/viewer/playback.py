"""The playback panel: the source, play and pause, the scrubber, speed, loop, what is on screen.

The feeds are in :mod:`handviz.viewer.feeds`, the thread that plays them in
:mod:`handviz.viewer.player`, the feed and frame every tab shares in
:mod:`handviz.viewer.session`; this is their GUI.
"""

from __future__ import annotations

import viser

from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.feeds import Feed, ViewFrame


class PlaybackPanel(Panel):
    """Source, play and pause, scrubber, speed, loop, and what is on screen."""

    title = "Playback"
    help = (
        "Depth frames beside the model: a bundled demo recording (with ground truth), a file, "
        "or a live sensor. **Try:** press *Play*, or drag *Frame* to step through it."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        session, player = ctx.session, ctx.player
        gui = ctx.gui
        options = session.source_choices()
        self.source = gui.add_dropdown("Source", options=options, initial_value=options[0])
        self.path = gui.add_text("Recording path", "", hint="A recording file; then Open")
        self.open = gui.add_button("Open")
        self.open.on_click(lambda e: session.open(self.path.value.strip() or self.source.value))
        with gui.add_folder(None):
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, disabled=True)
        self.frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0, disabled=True)
        self.speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.05, initial_value=1.0)
        self.loop = gui.add_checkbox("Loop", True)
        self.status = gui.add_markdown("No frames yet.")
        player.loop = bool(self.loop.value)
        player.speed = float(self.speed.value)

        self.play.on_click(lambda e: player.play())
        self.pause.on_click(lambda e: player.pause())
        self.frame.on_update(self._on_scrub)
        self.speed.on_update(lambda e: player.set_speed(e.target.value))
        self.loop.on_update(lambda e: setattr(player, "loop", bool(e.target.value)))
        session.on_feed(self._feed_changed)
        session.on_frame(self._frame_shown)
        session.on_state(self._state_changed)

    def _on_scrub(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # the player moved the scrubber
        self.ctx.player.seek(int(event.target.value))

    def _feed_changed(self, feed: Feed | None, message: str) -> None:
        if feed is None:
            self.play.disabled = self.pause.disabled = True
            self.frame.disabled = True
            self.status.content = message
            return
        self.play.disabled = self.pause.disabled = False
        self.frame.disabled = feed.live
        if not feed.live:
            self.frame.max = max(feed.n_frames - 1, 1)
        self.frame.value = 0
        self.status.content = f"Opened **{feed.name}**" + (
            " (live)" if feed.live else f": {feed.n_frames} frames at {feed.fps:g} fps"
        )

    def _state_changed(self) -> None:
        frame = self.ctx.session.current
        if frame is not None:
            self._frame_shown(frame)

    def _frame_shown(self, frame: ViewFrame) -> None:
        feed = self.ctx.session.feed
        if feed is None:
            return
        if not feed.live and self.frame.value != frame.index:
            self.frame.value = frame.index
        total = "" if feed.live else f" / {feed.n_frames - 1}"
        state = "playing" if self.ctx.player.playing else "paused"
        note = f" · _{frame.note}_" if frame.note else ""
        self.status.content = (
            f"**{feed.name}**: frame {frame.index}{total} · {frame.time_s:.3f} s · "
            f"{len(frame.points):,} points shown · {state}{note}"
        )
