"""The animate panel: keyframes on a timeline, played in the viewer, saved, loaded, exported.

The state is the server's one :class:`~handviz.viewer.timeline.Timeline` (every tab sees and
edits the same keys, as it sees the same pose); this is its GUI. A key is the current pose at
the time shown. The files are handviz.animation's: the animation file (JSON), its poses sampled
at its frames (.npz or .json) and the animated GLB, downloaded by the browser.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import viser

from handviz.animation import AnimationError, animation_json, parse_animation
from handviz.animation.gltf import animation_glb
from handviz.animation.samples import samples_bytes
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.scene import sent_together
from handviz.viewer.timeline import PLAYING, Timeline, key_labels

NO_KEYS = "(no keys yet)"
#: the time shown to 0.1 ms: a frame's time k / fps is a repeating decimal at 30 fps, and a
#: scrub back to the shown time finds the same frame
TIME_DECIMALS = 4
#: while playing, the time slider follows 10 times a second (each move is a message to every
#: tab; the hand itself follows every frame)
TIME_EVERY_S = 0.1

#: the downloads: label -> (file name, content of the animation)
EXPORTS: dict[str, tuple[str, Callable]] = {
    "Save animation (JSON)": ("animation.json", lambda anim, model: animation_json(anim).encode()),
    "Poses (NPZ)": ("animation-poses.npz", lambda anim, model: samples_bytes(anim, ".npz")),
    "Poses (JSON)": ("animation-poses.json", lambda anim, model: samples_bytes(anim, ".json")),
    "Animated GLB": ("animation.glb", lambda anim, model: animation_glb(anim, model)),
}


def timeline_text(timeline: Timeline) -> str:
    """The status line: keys, length, frame rate, side, playing or paused."""
    anim = timeline.animation
    if anim is None:
        return "_No keys yet._ Pose the hand, then press *Add key*."
    n = len(anim)
    state = "playing" if timeline.playing else "paused"
    if timeline.last_frame == 0:
        state = "add a key at another time to play"
    return (
        f"**{n} key{'s' if n != 1 else ''}** over {anim.duration:g} s · {anim.fps:g} fps "
        f"({timeline.last_frame + 1} frames) · {anim.side} hand · {state}"
    )


class AnimatePanel(Panel):
    """The timeline's time, play and pause, the keys, the files."""

    title = "Animate"
    help = (
        "Keyframes: poses at times, played with the palm turning by slerp and the rest on a "
        "smooth curve that never leaves a range. **Try:** press *Add key*, move *Time (s)* to "
        "1, choose a preset in the Pose tab, *Add key* again, then *Play animation*."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.timeline = Timeline(self._show)
        timeline = self.timeline
        self._time_shown_at = 0.0  # time.monotonic() of the time slider's last move
        self.time = gui.add_slider(
            "Time (s)",
            min=0.0,
            max=timeline.span,
            step=1.0 / timeline.fps,
            initial_value=0.0,
            hint="The time shown; its pose is the animation's there",
        )
        with gui.add_folder(None):
            self.play = gui.add_button("Play animation", icon=viser.Icon.PLAYER_PLAY)
            self.pause = gui.add_button("Pause animation", icon=viser.Icon.PLAYER_PAUSE)
        self.loop = gui.add_checkbox("Loop animation", timeline.loop)
        self.status = gui.add_markdown(timeline_text(timeline))
        with gui.add_folder("Keys"):
            self.add = gui.add_button(
                "Add key", icon=viser.Icon.PLUS, hint="The current pose as a key at this time"
            )
            self.key = gui.add_dropdown(
                "Key", [NO_KEYS], hint="Choose a key to see it (its time and pose)"
            )
            self.move_to = gui.add_number("Move to (s)", 0.0, min=0.0, step=0.01)
            self.move = gui.add_button("Move key", hint="The chosen key to the time above")
            self.replace = gui.add_button(
                "Replace key", hint="The chosen key takes the current pose"
            )
            self.delete = gui.add_button("Delete key", icon=viser.Icon.TRASH)
        with gui.add_folder("Files"):
            self.fps = gui.add_number(
                "Frames per second", timeline.fps, min=1.0, max=240.0, step=1.0
            )
            self.upload = gui.add_upload_button(
                "Load animation (JSON)",
                icon=viser.Icon.UPLOAD,
                mime_type="application/json",
                hint="An animation file: its keys replace these",
            )
            self.downloads = {}
            for label in EXPORTS:
                button = gui.add_button(label, icon=viser.Icon.DOWNLOAD)
                button.on_click(lambda event, label=label: self._download(event, label))
                self.downloads[label] = button

        self.time.on_update(self._on_time)
        self.play.on_click(lambda event: self._play(event.client))
        self.pause.on_click(lambda event: timeline.pause())
        self.loop.on_update(lambda event: timeline.set_loop(bool(event.target.value)))
        self.add.on_click(lambda event: self._edit(event.client, self._add))
        self.key.on_update(self._on_key)
        self.move.on_click(lambda event: self._edit(event.client, self._move))
        self.replace.on_click(lambda event: self._edit(event.client, self._replace))
        self.delete.on_click(lambda event: self._edit(event.client, self._delete))
        self.fps.on_update(self._on_fps)
        self.upload.on_upload(self._on_upload)
        timeline.subscribe(self._timeline_changed)
        ctx.server.on_client_disconnect(self._tab_closed)

    def close(self) -> None:
        self.timeline.close()

    # -- the pose of the time shown -------------------------------------------------------
    def _show(self, theta: np.ndarray, t: float, source: str) -> None:
        """The pose and the time together: one update for every tab."""
        server = self.ctx.server
        playing = source == PLAYING and self.timeline.playing
        # a playing animation's frames come at its rate: no flush to hurry them
        with sent_together(server, flush=not playing):
            # playing and scrubbing are not edits: no undo step
            self.ctx.store.set(theta, source, step=source != PLAYING)
            # while playing, the time follows TIME_EVERY_S apart, but at once when it goes back
            # (a play from the end restarts at 0, a loop wraps): never ahead of the pose
            due = time.monotonic() - self._time_shown_at >= TIME_EVERY_S
            if not playing or due or t < self.time.value:
                self._show_time(t)

    def _show_time(self, t: float) -> None:
        self.time.value = round(float(t), TIME_DECIMALS)
        self._time_shown_at = time.monotonic()

    def _on_time(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # the timeline moved it
        self.timeline.seek(float(event.target.value))

    def _play(self, client: viser.ClientHandle | None) -> None:
        if not self.timeline.play():
            self.ctx.notify(client, "Nothing to play", "Add keys at two different times first.")

    def _tab_closed(self, client: viser.ClientHandle) -> None:
        if not self.ctx.player.watched:  # nobody watches: an idle server plays nothing
            self.timeline.pause()

    # -- the keys ---------------------------------------------------------------------------
    def _chosen(self) -> int:
        if self.key.value == NO_KEYS:
            raise AnimationError("there are no keys yet: add one first")
        return self.key.options.index(self.key.value)

    def _edit(self, client: viser.ClientHandle | None, edit: Callable[[], int | None]) -> None:
        """Run an edit of the keys; a bad one is a notice in that tab, and changes nothing."""
        try:
            index = edit()
        except AnimationError as exc:
            self.ctx.notify(client, "Key not changed", str(exc))
            return
        if index is not None:
            self.key.value = self.key.options[index]
            self.move_to.value = float(self.timeline.animation.times[index])

    def _add(self) -> int:
        return self.timeline.add_key(self.ctx.store.theta)

    def _move(self) -> int:
        return self.timeline.move_key(self._chosen(), float(self.move_to.value))

    def _replace(self) -> int:
        index = self._chosen()
        self.timeline.replace_key(index, self.ctx.store.theta)
        return index

    def _delete(self) -> None:
        self.timeline.delete_key(self._chosen())

    def _on_key(self, event: viser.GuiEvent) -> None:
        if event.client is None or event.target.value == NO_KEYS:
            return
        index = self.key.options.index(event.target.value)
        self.move_to.value = self.timeline.show_key(index)

    def _on_fps(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        try:
            self.timeline.set_fps(float(event.target.value))
        except AnimationError as exc:
            self.ctx.notify(event.client, "Frame rate not changed", str(exc))

    def _timeline_changed(self, what: str) -> None:
        timeline = self.timeline
        if what == "keys":
            anim = timeline.animation
            options = [NO_KEYS] if anim is None else key_labels(anim.times)
            chosen = self.key.value
            self.key.options = options  # keeps the chosen label if it is still there
            if chosen not in options:
                self.key.value = options[0]
            self.fps.value = timeline.fps
            self.time.step = 1.0 / timeline.fps
            self.time.max = timeline.span
            if self.time.value > timeline.span:  # keys removed from the end
                self.time.value = timeline.time
        if what == "state" and not timeline.playing:  # paused or ended: the exact time
            self._show_time(timeline.time)
        self.status.content = timeline_text(timeline)

    # -- files ------------------------------------------------------------------------------
    def _on_upload(self, event: viser.GuiEvent) -> None:
        upload = event.target.value
        try:
            animation = parse_animation(upload.content, repr(upload.name))
        except AnimationError as exc:  # nothing changes; the notice names the key and why
            self.ctx.notify(event.client, f"Animation {upload.name!r} not loaded", str(exc))
            return
        self.timeline.load(animation)

    def _download(self, event: viser.GuiEvent, label: str) -> None:
        if event.client is None:
            return
        anim = self.timeline.animation
        if anim is None:
            self.ctx.notify(event.client, "No animation yet", "Add a key first.")
            return
        name, content = EXPORTS[label]
        try:
            data = content(anim, self.ctx.model)
        except Exception as exc:  # an export that fails says so; the viewer stays up
            self.ctx.notify(event.client, f"{label} failed", str(exc))
            return
        event.client.send_file_download(name, data, save_immediately=True)
