"""The annotate panel: a recording's frames given ground-truth poses, propagated, exported.

The annotations are :mod:`handviz.pipeline.annotations`' (``NAME.poses.json``: annotations,
fitted poses, the history of every write; read-modify-write under a file lock), propagation is
:func:`handviz.pipeline.propagation.propagate`'s and the export
:func:`handviz.pipeline.export.export_annotated`'s; this is their GUI. Every set is written at
once (autosave); the file is read again when the recording opens.

Where the file lives is :func:`handviz.pipeline.annotations.annotations_place`'s answer (beside
the recording, or the user's folder for a bundled demo or a read-only folder); the panel says
which.

One panel per server, as there is one pose and one player: every tab sees the same strip and
the same propagation. A poller redraws the strip when the file changes (another tab, another
process, ``handviz annotate``), when a propagation's fits arrive, or when the frame moves.
"""

from __future__ import annotations

import html
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from handviz.model.parameters import ParameterError
from handviz.pipeline.annotations import (
    STATES,
    AnnotationError,
    Annotations,
    Place,
    annotations_place,
    frame_ranges,
)
from handviz.pipeline.export import export_annotated
from handviz.pipeline.propagation import Propagation, propagate, propagate_all
from handviz.pipeline.recording import FrameFit
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.feeds import Feed, RecordingFeed, ViewFrame
from handviz.viewer.session import reason
from handviz.viewer.verdict import VERDICT_COLOURS

#: the store's source for a frame's saved pose shown on arrival
SAVED_POSE = "annotation"
#: the strip's colour per frame state
STATE_COLOURS = {
    "annotated": "#1c7ed6",
    "fitted": VERDICT_COLOURS["ok"],
    "doubtful": VERDICT_COLOURS["doubtful"],
    "failed": VERDICT_COLOURS["failed"],
    "empty": "#dee2e6",
}
#: a cell standing for several frames shows the one most in need of a look
_URGENCY = ("failed", "doubtful", "empty", "fitted", "annotated")
#: at most this many cells in the strip (a longer recording has cells of several frames)
MAX_CELLS = 300
#: how often the poller looks for changes (s)
POLL_S = 0.25
DIRECTIONS = {"forwards": False, "backwards": True}
EVERY_STRETCH = "every stretch"
#: export: what frames without an annotation take, in the order to try
FILLS = {
    "nothing (refuse them)": (),
    "their fitted pose (verdict ok)": ("fitted",),
    "fitted, else the recording's": ("fitted", "recording"),
    "the recording's own pose": ("recording",),
}


def strip_cells(states: list[str], max_cells: int = MAX_CELLS) -> list[tuple[range, str]]:
    """The strip's cells: (frames, state), at most ``max_cells``; a cell of several frames has
    the state most in need of a look (failed, doubtful, empty, fitted, annotated)."""
    n = len(states)
    if n <= max_cells:
        return [(range(i, i + 1), s) for i, s in enumerate(states)]
    bounds = np.linspace(0, n, max_cells + 1).round().astype(int)
    cells = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if b > a:
            cells.append((range(a, b), min(states[a:b], key=_URGENCY.index)))
    return cells


def strip_html(states: list[str], current: int | None = None) -> str:
    """Each frame's state as a row of coloured cells (the frame on screen marked below it),
    with a legend that counts them. Cells carry ``data-frames`` and ``data-state``."""
    n = len(states)
    cells, marker, grouped = [], "", strip_cells(states)
    for k, (frames, state) in enumerate(grouped):
        here = current is not None and current in frames
        label = frame_ranges(frames)
        cells.append(
            f'<div class="handviz-frame" data-frames="{label}" data-state="{state}"'
            f'{" data-current" if here else ""} title="frame {label}: {state}" '
            f'style="flex:1 1 0;min-width:1px;height:18px;background:{STATE_COLOURS[state]}">'
            "</div>"
        )
        if here:  # a triangle under the cell of the frame on screen
            left = 100.0 * (k + 0.5) / len(grouped)
            marker = (
                f'<div style="position:absolute;left:{left:.3f}%;top:-4px;'
                'transform:translateX(-50%);color:#212529;font-size:11px;line-height:1">▲</div>'
            )
    counts = {s: states.count(s) for s in STATES}
    legend = " ".join(
        f'<span style="white-space:nowrap"><span style="display:inline-block;width:9px;'
        f'height:9px;background:{STATE_COLOURS[s]};margin-right:3px"></span>{s} {counts[s]}'
        "</span>"
        for s in STATES
    )
    where = "" if current is None else f"frame {current} (▲) · "
    return (
        '<div class="handviz-strip" style="margin:0 0.5em;font-size:0.8em;line-height:1.4">'
        '<div style="display:flex;gap:1px;border:1px solid #adb5bd">' + "".join(cells) + "</div>"
        f'<div style="position:relative;height:9px">{marker}</div>'
        '<div style="display:flex;justify-content:space-between;color:#868e96">'
        f"<span>0</span><span>{where}{n} frames</span><span>{n - 1}</span></div>"
        f"<div>{legend}</div></div>"
    )


def next_frame(states: list[str], after: int, wanted: Callable[[str], bool]) -> int | None:
    """The first frame after ``after`` (wrapping round to the start) whose state is wanted."""
    n = len(states)
    for k in range(1, n + 1):
        i = (after + k) % n
        if wanted(states[i]):
            return i
    return None


@dataclass(frozen=True)
class Opened:
    """The recording being annotated: its feed, its annotations, where they are kept."""

    feed: RecordingFeed
    annotations: Annotations
    place: Place


class AnnotatePanel(Panel):
    """Ground truth per frame, the strip of frame states, propagation, the export."""

    title = "Annotate"
    help = (
        "Ground-truth poses for a recording's frames, saved as you set them, then tracked to "
        "the frames between. **Try:** pose the hand on frame 0, press *Set as ground truth*, "
        "then *Propagate* and watch the strip fill in."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.opened: Opened | None = None
        self._lock = threading.RLock()  # the opened recording, the live fits, the strip
        self._live: dict[int, str] = {}  # states of fits arrived, not saved yet
        self._live_version = 0
        self._drawn: tuple | None = None
        self._loaded: tuple | None = None  # (feed, frame, revision) whose pose was shown
        self._job: threading.Thread | None = None
        self._stop_job = threading.Event()
        self._last_progress = 0.0
        #: what the last propagation did (None while one runs, or if it failed)
        self.result: list[Propagation] | None = None

        self.where = gui.add_markdown("_Open a recording to annotate it._")
        self.frame = gui.add_slider(
            "Go to frame", min=0, max=1, step=1, initial_value=0, disabled=True,
            hint="Pauses on that frame",
        )  # fmt: skip
        self.strip = gui.add_html("")
        self.set_truth = gui.add_button(
            "Set as ground truth", icon=viser.Icon.CHECK, disabled=True,
            hint="The current pose becomes this frame's ground truth (saved at once)",
        )  # fmt: skip
        self.remove = gui.add_button(
            "Remove ground truth", icon=viser.Icon.TRASH, disabled=True,
            hint="This frame's annotation goes (the file's history keeps it)",
        )  # fmt: skip
        with gui.add_folder(None):
            self.next_empty = gui.add_button("Next unannotated", disabled=True)
            self.next_doubtful = gui.add_button("Next doubtful", disabled=True)
        self.show_saved = gui.add_checkbox(
            "Show saved poses", True,
            hint="Paused on a frame with an annotation (or a fitted pose), the pose shows it",
        )  # fmt: skip
        self.status = gui.add_markdown("")
        with gui.add_folder("Propagate"):
            self.direction = gui.add_dropdown(
                "Direction", [*DIRECTIONS, EVERY_STRETCH], initial_value="forwards",
                hint="From this annotated frame to the next annotated one, or every stretch",
            )  # fmt: skip
            with gui.add_folder(None):
                self.propagate = gui.add_button(
                    "Propagate", icon=viser.Icon.PLAYER_TRACK_NEXT, disabled=True
                )
                self.stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.progress_text = gui.add_markdown("")
        with gui.add_folder("Export", expand_by_default=False):
            self.export_to = gui.add_text("Export to", "", hint="A .npz file on the server")
            self.fill = gui.add_dropdown(
                "Frames without annotation", list(FILLS), initial_value=next(iter(FILLS))
            )
            self.export = gui.add_button("Export", icon=viser.Icon.DOWNLOAD, disabled=True)

        self.frame.on_update(self._on_go_to)
        self.set_truth.on_click(lambda e: self._act(e.client, self.set_ground_truth))
        self.remove.on_click(lambda e: self._act(e.client, self.remove_ground_truth))
        self.next_empty.on_click(lambda e: self._act(e.client, self.go_to_unannotated))
        self.next_doubtful.on_click(lambda e: self._act(e.client, self.go_to_doubtful))
        self.propagate.on_click(lambda e: self._act(e.client, self.start_propagation))
        self.stop.on_click(lambda e: self.stop_propagation())
        self.export.on_click(lambda e: self._act(e.client, self.export_recording))
        ctx.session.on_feed(self._feed_changed)
        ctx.session.on_frame(self._frame_shown)
        self._closed = threading.Event()
        self._poller = threading.Thread(target=self._poll, name="handviz-annotate", daemon=True)
        self._poller.start()

    def close(self) -> None:
        self._stop_job.set()
        self._closed.set()
        job = self._job
        if job is not None:
            job.join(timeout=10)
        self._poller.join(timeout=2)

    # -- the recording ----------------------------------------------------------------------
    def _feed_changed(self, feed: Feed | None, message: str) -> None:
        self.stop_propagation()
        opened, note = None, "_Open a recording to annotate it._"
        if isinstance(feed, RecordingFeed) and feed.path is not None:
            place = annotations_place(feed.path, self.ctx.session.demo_dir)
            try:
                opened = Opened(feed, Annotations(place.path, feed.n_frames, feed.name), place)
            except AnnotationError as exc:  # a broken file: shown, never overwritten
                self.ctx.notices.keep(f"Annotations of {feed.name} not loaded", reason(exc))
                note = f"**Annotations not loaded:** {html.escape(reason(exc))}"
        elif feed is not None:
            note = f"_**{feed.name}** is live: only a recording's frames can be annotated._"
        with self._lock:
            self.opened, self._live, self._drawn, self._loaded = opened, {}, None, None
        if opened is not None:
            note = f"Annotations of **{feed.name}** in `{opened.place.path}` ({opened.place.why})"
            self.frame.max = max(feed.n_frames - 1, 1)
            self.export_to.value = str(
                opened.place.path.with_name(f"{Path(feed.name).stem}.annotated.npz")
            )
        self.where.content = note
        for handle in (self.frame, self.set_truth, self.remove, self.next_empty,
                       self.next_doubtful, self.propagate, self.export):  # fmt: skip
            handle.disabled = opened is None
        self.stop.disabled = True
        self.status.content = ""
        self.progress.value = 0.0
        self.progress_text.content = ""
        self.refresh()

    def _need(self) -> Opened:
        opened = self.opened
        if opened is None:
            raise AnnotationError("open a recording first: only a recording's frames are annotated")
        return opened

    def _current_index(self, opened: Opened) -> int:
        frame = self.ctx.session.current
        if frame is None or self.ctx.session.feed is not opened.feed:
            raise AnnotationError("no frame of the recording is on screen yet")
        return frame.index

    # -- actions ----------------------------------------------------------------------------
    def _act(self, client: viser.ClientHandle | None, action: Callable[[], str]) -> None:
        """Run an action; its line goes to the status, a refusal to a notice in that tab."""
        try:
            self.status.content = action()
        except (AnnotationError, ParameterError) as exc:
            self.ctx.notify(client, "Not done", reason(exc))
            self.status.content = f"_Not done: {html.escape(reason(exc))}_"
        self.refresh()

    def set_ground_truth(self) -> str:
        """The current pose as the ground truth of the frame on screen (written at once); a
        recording that plays pauses on that frame."""
        opened = self._need()
        index = self._current_index(opened)
        if self.ctx.player.playing:
            self.ctx.player.pause_at(index)
        side = getattr(self.ctx.model, "side", "right")
        opened.annotations.set(index, self.ctx.store.theta, side=side, detail="viewer")
        with self._lock:
            self._loaded = (opened.feed, index, opened.annotations.revision)
        return f"Frame **{index}** set as ground truth · saved to `{opened.place.path.name}`"

    def remove_ground_truth(self) -> str:
        opened = self._need()
        index = self._current_index(opened)
        gone = opened.annotations.remove(index)
        if not gone:
            return f"Frame {index} has no ground truth to remove."
        return f"Frame **{index}**: ground truth removed (the file's history keeps it)"

    def _jump(self, wanted: Callable[[str], bool], what: str) -> str:
        self._need()
        states = self.states()
        frame = self.ctx.session.current
        after = frame.index if frame is not None else -1
        index = next_frame(states, after, wanted)
        if index is None:
            return f"No {what} frame."
        self.ctx.player.pause_at(index)  # the frame shown moves the slider
        return f"Frame **{index}**: {states[index]}"

    def go_to_unannotated(self) -> str:
        """Pause on the next frame without an annotation (after the one on screen, wrapping)."""
        return self._jump(lambda s: s != "annotated", "unannotated")

    def go_to_doubtful(self) -> str:
        """Pause on the next frame whose fit is doubtful or failed."""
        return self._jump(lambda s: s in ("doubtful", "failed"), "doubtful or failed")

    def _on_go_to(self, event: viser.GuiEvent) -> None:
        if event.client is None or self.opened is None:
            return  # the player moved it
        self.ctx.player.pause_at(int(event.target.value))

    def export_recording(self) -> str:
        """A copy of the recording with the annotations as its theta, at *Export to*."""
        opened = self._need()
        out = self.export_to.value.strip()
        if not out:
            raise AnnotationError("say where to export to (a .npz file)")
        try:
            done = export_annotated(
                opened.feed.recording, opened.annotations, out, fill=FILLS[self.fill.value]
            )
        except AnnotationError:
            raise
        except Exception as exc:  # e.g. not .npz, a folder that cannot be written
            raise AnnotationError(f"{out}: not exported: {reason(exc)}") from exc
        return done.message()

    # -- propagation ------------------------------------------------------------------------
    @property
    def propagating(self) -> bool:
        job = self._job
        return job is not None and job.is_alive()

    def start_propagation(self) -> str:
        """Propagate from the frame on screen (its annotation) in the direction chosen, or
        every stretch, in a thread; the strip colours frames as their fits arrive."""
        opened = self._need()
        if self.propagating:
            raise AnnotationError("a propagation is running: wait for it, or press Stop")
        choice = self.direction.value
        at = self.ctx.session.hand_at
        kw = dict(
            model=self.ctx.model,
            progress=self._progress,
            stop=self._stop_job,
            hand_at=None if at is None else at.pixel,
            on_fit=self._fit_arrived,
        )
        if choice == EVERY_STRETCH:
            if not opened.annotations.annotations():
                raise AnnotationError("no annotated frames to propagate from: set one first")
            run, what = (lambda: propagate_all(opened.annotations, opened.feed.recording, **kw),
                         "every stretch")  # fmt: skip
        else:
            start = self._current_index(opened)
            if opened.annotations.annotation(start) is None:
                raise AnnotationError(
                    f"frame {start} has no ground truth to propagate from: set it first, or go "
                    "to an annotated frame"
                )
            backwards = DIRECTIONS[choice]
            run = lambda: propagate(  # noqa: E731
                opened.annotations, opened.feed.recording, start, backwards=backwards, **kw
            )
            what = f"frame {start} {choice}"
        self._stop_job.clear()
        with self._lock:
            self._live = {}
        self.progress.value = 0.0
        self.progress_text.content = f"Propagating from {what}…"
        self.propagate.disabled, self.stop.disabled = True, False
        self._job = threading.Thread(
            target=self._run_job, args=(opened, run, what), name="handviz-propagate",
            daemon=True,
        )  # fmt: skip
        self._job.start()
        return f"Propagating from {what}…"

    def stop_propagation(self) -> None:
        """Stop after the frame being fitted (what was fitted is kept)."""
        if self.propagating:
            self._stop_job.set()
            self.progress_text.content = "Stopping after this frame…"

    def wait_propagation(self, timeout: float = 60.0) -> bool:
        """Wait for a running propagation to end; True if none runs (tests, benchmarks)."""
        job = self._job
        if job is not None:
            job.join(timeout)
        return not self.propagating

    def _run_job(self, opened: Opened, run: Callable, what: str) -> None:
        self.result = None
        try:
            result = run()
            self.result = result if isinstance(result, list) else [result]
            text = propagation_text(self.result)
        except Exception as exc:  # a failing propagation says so; the viewer stays up
            traceback.print_exc()
            text = f"**Propagation failed:** {html.escape(reason(exc))}"
            self.ctx.notify(None, "Propagation failed", reason(exc))
        with self._lock:
            self._live = {}
            self._live_version += 1
        if self.opened is opened:
            self.progress_text.content = text
            self.propagate.disabled, self.stop.disabled = False, True
        self.refresh()

    def _progress(self, done: int, total: int) -> None:
        now = time.monotonic()
        if done < total and now - self._last_progress < 0.1:
            return  # every tab gets each update: a few a second are enough
        self._last_progress = now
        self.progress.value = 100.0 * done / max(total, 1)
        self.progress_text.content = f"Propagating: {done} / {total} fits"

    def _fit_arrived(self, frame: FrameFit) -> None:
        verdict = "failed" if frame.fit is None else frame.fit.verdict
        with self._lock:
            self._live[frame.index] = "fitted" if verdict == "ok" else verdict
            self._live_version += 1

    # -- the strip, and the frame's pose ----------------------------------------------------
    def states(self) -> list[str]:
        """Every frame's state as the strip shows it: the file's, with the fits of a running
        propagation over it (annotations win)."""
        opened = self.opened
        if opened is None:
            return []
        states = opened.annotations.states()
        with self._lock:
            for i, s in self._live.items():
                if states[i] != "annotated":
                    states[i] = s
        return states

    def refresh(self) -> None:
        """Redraw the strip if anything it shows changed (the file, live fits, the frame)."""
        with self._lock:
            opened = self.opened
            if opened is None:
                if self._drawn is not None:
                    self.strip.content, self._drawn = "", None
                return
            frame = self.ctx.session.current
            current = frame.index if frame is not None else None
            try:
                key = (opened, opened.annotations.revision, self._live_version, current)
            except AnnotationError as exc:  # another writer broke the file
                self.where.content = f"**Annotations unreadable:** {html.escape(reason(exc))}"
                return
            if key == self._drawn:
                return
            self.strip.content = strip_html(self.states(), current)
            self._drawn = key

    def _poll(self) -> None:
        while not self._closed.wait(POLL_S):
            try:
                self.refresh()
            except Exception:  # the poller must outlive one bad redraw
                traceback.print_exc()

    def _frame_shown(self, frame: ViewFrame) -> None:
        opened = self.opened
        if opened is None or self.ctx.session.feed is not opened.feed:
            return
        if self.frame.value != frame.index:
            self.frame.value = frame.index
        if self.ctx.player.playing or not self.show_saved.value:
            return
        try:
            revision = opened.annotations.revision
            key = (opened.feed, frame.index, revision)
            if key == self._loaded:
                return  # shown already: a frame shown again keeps the edits made since
            saved = opened.annotations.annotation(frame.index)
            if saved is None:
                saved = opened.annotations.fitted().get(frame.index)
        except AnnotationError:
            return
        self._loaded = key
        if saved is not None and saved.theta is not None:  # its pose and side, one change
            self.ctx.store.set(saved.theta, SAVED_POSE, side=saved.side)


def propagation_text(results: list[Propagation]) -> str:
    """What one or more propagations did, in a line (one propagation says it all)."""
    if len(results) == 1:
        return html.escape(results[0].message())
    kept = [f for r in results for f in r.kept.values()]
    verdicts = [f.fit.verdict if f.fit is not None else "failed" for f in kept]
    counts = ", ".join(f"{verdicts.count(v)} {v}" for v in ("ok", "doubtful", "failed"))
    stopped = " · **stopped**" if any(r.stopped for r in results) else ""
    seconds = sum(r.wall_seconds for r in results)
    return (
        f"{len(results)} stretches: {len(kept)} frames fitted ({counts}) in "
        f"{sum(r.fits for r in results)} fits, {seconds:.1f} s{stopped}"
    )
