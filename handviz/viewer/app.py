"""The viewer application: one viser server, one shared pose, the panels, the player, the fitter.

Data flow: sliders, presets, files and fits write the :class:`PoseStore`; its listeners move
the hand (first, so a slider reaches the scene fastest), then the widgets, then the slower views
(distance colours, teaching overlay) in latest-wins background runners. The player thread
pushes each frame's points to the scene and, when tracking, hands the frame to the fit worker.
"""

from __future__ import annotations

import threading
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import viser

from handviz.depth.sources import LIVE_SOURCE_NAMES
from handviz.model import HandModel
from handviz.model.geometry import JOINT_NAMES
from handviz.model.parameters import N_PARAMETERS
from handviz.model.sdf import signed_distance
from handviz.resources import resource_dir
from handviz.viewer.backends import Backends, discover
from handviz.viewer.export import ExportPanel
from handviz.viewer.fitting import (
    FitJob,
    FittingPanel,
    FitWorker,
    ProcessFitRunner,
    ThreadFitRunner,
    result_theta,
    status_text,
)
from handviz.viewer.playback import (
    DEFAULT_MAX_POINTS,
    LiveFeed,
    PlaybackPanel,
    Player,
    RecordingFeed,
    ViewFrame,
    prepare_frame,
)
from handviz.viewer.pose import PosePanel
from handviz.viewer.scene import SceneDrawing, distance_colours
from handviz.viewer.state import LatestWorker, PoseStore
from handviz.viewer.teaching import TeachingPanel

DEMO_DIR = resource_dir("demo_data")  # the checkout's, or a wheel's copy
_TIPS = [i for i, n in enumerate(JOINT_NAMES) if n.endswith("_tip")]


def demo_recordings(folder: Path = DEMO_DIR) -> list[Path]:
    """The bundled demo recordings (``demo_data/*.npz``), sorted by name."""
    return sorted(folder.glob("*.npz")) if folder.is_dir() else []


def intrinsics_size(intr: Any) -> tuple[int, int, float] | None:
    """(width, height, fy) of an intrinsics object, whatever it names them; None if unknown."""
    if intr is None:
        return None
    if isinstance(intr, np.ndarray | list | tuple) and len(intr) >= 4:
        fx, fy, cx, cy = (float(v) for v in intr[:4])
        return int(round(2 * cx)), int(round(2 * cy)), fy
    fy = getattr(intr, "fy", None)
    if fy is None:
        return None
    w = getattr(intr, "width", None)
    h = getattr(intr, "height", None)
    size = getattr(intr, "size", None)
    if (w is None or h is None) and size is not None and len(size) == 2:
        w, h = size
    if w is None or h is None:
        w, h = 2 * float(intr.cx), 2 * float(intr.cy)
    return int(w), int(h), float(fy)


class ViewerApp:
    """The viewer: ``ViewerApp(...)`` starts serving at once; ``stop()`` ends it."""

    def __init__(
        self,
        model: HandModel | None = None,
        backends: Backends | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        verbose: bool = False,
        demo_dir: Path = DEMO_DIR,
    ):
        self.model = model if model is not None else HandModel()
        self.backends = backends if backends is not None else discover()
        self.demo_dir = demo_dir
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.host = host
        self.server.gui.configure_theme(
            control_width="large", show_share_button=False, brand_color=(214, 120, 60)
        )
        self.server.gui.set_panel_label("handviz")
        self._notices: list[tuple[str, str]] = []
        self._frame_lock = threading.Lock()
        self.current: ViewFrame | None = None
        self.feed: RecordingFeed | LiveFeed | None = None
        self._track_id = 0  # a new track starts with tracking switched on or a new source
        self.home = np.zeros(N_PARAMETERS)

        self.store = PoseStore()
        self.scene = SceneDrawing(self.server, self.model)
        self.scene.show_pose(self.store.theta)
        self.store.subscribe(self._pose_changed)

        gui = self.server.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Pose", viser.Icon.HAND_STOP):
            self.pose_panel = PosePanel(gui, self.store, self.home, self.notify)
        with tabs.add_tab("Playback", viser.Icon.PLAYER_PLAY):
            self.playback = PlaybackPanel(
                gui,
                self.open,
                self.source_choices(),
                None if self.backends.has_depth else self.backends.why_missing("depth"),
            )
            with gui.add_folder("View"):
                self.hand_only = gui.add_checkbox(
                    "Hand points only",
                    True,
                    disabled=self.backends.segment_hand is None,
                    hint="Cut the hand out of the frame (segmentation); off: every point",
                )
                self.max_points = gui.add_slider(
                    "Max points", min=1000, max=100_000, step=1000, initial_value=DEFAULT_MAX_POINTS
                )
                self.cloud_apart = gui.add_checkbox(
                    "Points beside the model", False, hint="Off: points overlaid on the model"
                )
                self.point_size = gui.add_slider(
                    "Point size (mm)", min=0.5, max=8.0, step=0.5, initial_value=2.5
                )
                self.joint_frames = gui.add_checkbox("Joint frames (axes)", False)
                self.joint_labels = gui.add_checkbox("Joint labels", False)
        with tabs.add_tab("Fit", viser.Icon.TARGET):
            self.fitting = FittingPanel(
                gui,
                self.backends.has_fitting,
                None if self.backends.has_fitting else self.backends.why_missing("fitting"),
            )
        with tabs.add_tab("Teach", viser.Icon.SCHOOL):
            self.teaching = TeachingPanel(self.server, gui, self.model, self.store)
        with tabs.add_tab("Export", viser.Icon.DOWNLOAD):
            self.export = ExportPanel(gui, self.model, lambda: self.store.theta, self.notify)

        self.hand_only.on_update(lambda e: self.player.refresh())
        self.max_points.on_update(lambda e: self.player.refresh())
        self.cloud_apart.on_update(lambda e: self.scene.set_cloud_apart(e.target.value))
        self.point_size.on_update(lambda e: self.scene.set_point_size(e.target.value))
        self.joint_frames.on_update(lambda e: self.scene.set_joint_frames_visible(e.target.value))
        self.joint_labels.on_update(lambda e: self.scene.set_labels_visible(e.target.value))
        self.fitting.fit.on_click(self._on_fit_click)
        self.fitting.track.on_update(self._on_track_toggle)
        self.fitting.colour.on_update(lambda e: self._colour_runner.submit())
        self.fitting.scale.on_update(lambda e: self._colour_runner.submit())
        self.fitting.truth.on_update(lambda e: self._show_truth())

        self._colour_runner = LatestWorker(self._recolour, "handviz-colours")
        self._teach_runner = LatestWorker(lambda _: self.teaching.refresh(), "handviz-teaching")
        self.player = Player(
            on_frame=self._frame_arrived,
            on_error=self._source_failed,
            prepare=self._prepare_points,
            on_state=self._player_state,
        )
        self.playback.attach(self.player)
        if self.backends.fit_in_process:
            self.fit_runner = ProcessFitRunner(self.model)
            if self.backends.has_fitting:
                threading.Thread(target=self._start_fitting, daemon=True).start()
        else:
            self.fit_runner = ThreadFitRunner(
                self.backends.fit_frame, self.backends.tracker_factory, self.model
            )
        self.fit_worker = FitWorker(self.fit_runner, self._fit_done, self._fit_failed)
        self.server.on_client_connect(self._on_connect)

    def _start_fitting(self) -> None:
        try:
            self.fit_runner.start()  # now, so the first fit does not wait for its imports
        except RuntimeError:
            pass  # stopped before it started

    # -- addresses and lifetime -----------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def stop(self) -> None:
        self.player.stop()
        self.fit_worker.stop()
        self.fit_runner.close()
        self._colour_runner.stop()
        self._teach_runner.stop()
        self.server.stop()

    # -- notices --------------------------------------------------------------------------
    def notify(self, client: viser.ClientHandle | None, title: str, body: str) -> None:
        """An error notice in one tab (``client``) or in every tab (None)."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, color="red", with_close_button=True)
            except Exception:  # the tab may have closed meanwhile
                pass

    @property
    def notices(self) -> list[tuple[str, str]]:
        """(title, body) of the notices every tab gets, oldest first."""
        return list(self._notices)

    def add_notice(self, title: str, body: str) -> None:
        """A notice every tab sees, including tabs opened later (e.g. a recording not loaded)."""
        self._notices.append((title, body))
        self.notify(None, title, body)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        for title, body in self._notices:
            self.notify(client, title, body)

    # -- sources --------------------------------------------------------------------------
    def source_choices(self) -> list[str]:
        names = [p.name for p in demo_recordings(self.demo_dir)]
        return names + (list(LIVE_SOURCE_NAMES) if self.backends.open_source else [])

    def open(self, choice: str) -> bool:
        """Open a demo recording (by file name), a live source by name, or a recording path."""
        if choice in LIVE_SOURCE_NAMES:
            return self.open_source(choice)
        path = Path(choice)
        if not path.exists() and (self.demo_dir / choice).exists():
            path = self.demo_dir / choice
        return self.open_recording(path)

    def open_recording(self, path: str | Path) -> bool:
        if not self.backends.has_depth:
            self.add_notice("Recordings not available", self.backends.why_missing("depth"))
            return False
        try:
            recording = self.backends.open_recording(str(path))
        except Exception as exc:
            self.add_notice(f"Recording not loaded: {path}", _reason(exc))
            return False
        self.load_feed(RecordingFeed(recording, Path(path).name))
        return True

    def open_source(self, name: str) -> bool:
        if self.backends.open_source is None:
            self.add_notice("Live sources not available", self.backends.why_missing("depth"))
            return False
        try:
            source = self.backends.open_source(name)
        except Exception as exc:
            self.add_notice(f"Source {name!r} not opened", _reason(exc))
            return False
        self.load_feed(LiveFeed(source, name))
        return True

    def load_feed(self, feed: RecordingFeed | LiveFeed, play: bool = True) -> None:
        """Show a feed (recording or live); recordings start at frame 0."""
        self.feed = feed
        self._track_id += 1
        size = intrinsics_size(feed.intrinsics)
        if size is not None:
            self.scene.show_sensor(*size)
        self.playback.feed_loaded(feed)
        self._home_from(feed)
        self.player.load(feed, play=play)

    def _home_from(self, feed) -> None:
        """Put the hand (and the camera of new tabs) where the feed's hand is."""
        if feed.live:
            return
        try:
            truth = feed.truth(0)
            if truth is not None:
                wrist = np.asarray(truth[:3], dtype=float)
            else:
                pts = self._prepare_points(feed.frame(0)).fit_points
                if len(pts) == 0:
                    return
                wrist = np.median(pts, axis=0) - np.array([0.0, 90.0, 0.0])
        except Exception:
            traceback.print_exc()
            return
        self.home = np.zeros(N_PARAMETERS)
        self.home[:3] = wrist
        self.pose_panel.home = self.home
        if not self.store.theta[3:].any():  # nobody has posed the hand yet
            self.store.set(self.home, "home")
        self.scene.set_camera_home(wrist)

    def _prepare_points(self, raw: Any):
        return prepare_frame(
            raw,
            self.backends.segment_hand,
            bool(self.hand_only.value),
            int(self.max_points.value),
        )

    # -- frames ---------------------------------------------------------------------------
    def _frame_arrived(self, frame: ViewFrame) -> None:
        with self._frame_lock:
            self.current = frame
        colours = self._distance_colours(frame.points, self.store.theta)
        self.scene.show_points(frame.points, colours)
        self._show_truth()
        feed = self.feed
        if feed is not None:
            self.playback.frame_shown(feed, frame, self.player.playing)
        if self.fitting.track.value and self.backends.has_fitting:
            self.fit_worker.submit(self._job("track", frame, None))

    def _source_failed(self, name: str, exc: BaseException) -> None:
        self.notify(None, f"Source {name!r} stopped", _reason(exc) + " The viewer keeps serving.")
        self.playback.feed_closed(f"**{name}** stopped: {_reason(exc)}")
        self.feed = None

    def _player_state(self) -> None:
        feed, frame = self.feed, self.current
        if feed is not None and frame is not None:
            self.playback.frame_shown(feed, frame, self.player.playing)

    # -- pose changes ---------------------------------------------------------------------
    def _pose_changed(self, theta: np.ndarray, source: str) -> None:
        self.scene.show_pose(theta)
        if self.current is not None:
            self._colour_runner.submit()
            self._truth_text()
        self._teach_runner.submit()

    def _distance_colours(self, points: np.ndarray, theta: np.ndarray) -> np.ndarray | None:
        if not self.fitting.colour.value or len(points) == 0:
            return None
        frames = self.model.forward(theta, clamp=True).frame_array
        d = signed_distance(points, self.model.primitives(), frames)
        self.fitting.distance_text.content = (
            f"median |distance| **{np.median(np.abs(d)):.1f} mm** over {len(d):,} points"
        )
        return distance_colours(d, float(self.fitting.scale.value))

    def _recolour(self, _=None) -> None:
        frame = self.current
        if frame is None:
            return
        colours = self._distance_colours(frame.points, self.store.theta)
        if colours is None:
            self.scene.show_points(frame.points)  # back to depth colours
        else:
            self.scene.recolour_points(colours)

    def _show_truth(self) -> None:
        frame = self.current
        truth = None if frame is None else frame.theta_truth
        self.scene.show_ghost(truth if (truth is not None and self.fitting.truth.value) else None)
        self._truth_text()

    def _truth_text(self) -> None:
        frame = self.current
        if frame is None or frame.theta_truth is None:
            self.fitting.truth_text.content = "_This source has no ground truth._"
            return
        truth = self.model.forward(frame.theta_truth, clamp=True).joint_array
        now = self.model.forward(self.store.theta).joint_array
        err = np.linalg.norm(truth - now, axis=1)
        self.fitting.truth_text.content = (
            f"Pose vs ground truth of frame {frame.index}: mean joint error "
            f"**{err.mean():.1f} mm**, fingertips {err[_TIPS].mean():.1f} mm"
        )

    # -- fitting --------------------------------------------------------------------------
    def _on_fit_click(self, event: viser.GuiEvent) -> None:
        self.fit_current(event.client)

    def fit_current(self, client: viser.ClientHandle | None = None) -> str:
        """Fit the frame on screen in the worker: "started", "busy" or "no frame"."""
        frame = self.current
        if frame is None:
            self.notify(client, "Nothing to fit", "Open a recording or a source first.")
            return "no frame"
        if frame.fit_points is not None and len(frame.fit_points) == 0:
            self.fitting.status.content = f"Frame {frame.index}: {frame.note or 'no points'}."
            return "no points"
        init = self.store.theta if self.fitting.from_current.value else None
        job = self._job("fit", frame, init)
        outcome = self.fit_worker.submit(job)
        if outcome == "busy":
            self.fitting.status.content = "A fit is already running; wait for it to finish."
        else:
            n = len(job.points)
            self.fitting.status.content = f"Fitting frame {frame.index} ({n:,} points)…"
        return outcome

    def _job(self, kind: str, frame: ViewFrame, init: np.ndarray | None) -> FitJob:
        points = frame.points if frame.fit_points is None else frame.fit_points
        return FitJob(kind, frame.index, points, frame.fit_depth, init, self._track_id)

    def _on_track_toggle(self, event: viser.GuiEvent) -> None:
        self._track_id += 1
        if event.target.value and self.current is not None and not self.player.playing:
            self.fit_worker.submit(self._job("track", self.current, None))

    def _fit_done(self, job: FitJob, result: Any, wall_ms: float) -> None:
        self.store.set(result_theta(result), "fit")
        self.fitting.status.content = status_text(job, result, wall_ms)

    def _fit_failed(self, job: FitJob, exc: BaseException) -> None:
        self.fitting.status.content = f"Fit of frame {job.frame_index} failed: {_reason(exc)}"
        if job.kind == "fit":
            self.notify(None, "Fit failed", _reason(exc))


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text if text.endswith(".") else text + "."
