"""Viewer figures: an idle server's cost; slider change to updated scene; streaming; tracking.

Goals:
- with no tab open, `handviz serve` on the demo uses under 1 % of a core; with one tab playing
  the demo, under 30 % (issue 16);
- a slider change reaches the scene update on the server in under 10 ms (issue 6);
- a handle's drag message reaches the hand's new placements on the server in under 10 ms
  (p95; issue 13);
- a 30 fps recording with 20k points a frame streams from the server at 30 frames per second.

How it measures (no timed assertions; figures beside the goals):
- served: `handviz serve` as `make serve` runs it, in its own process (tests.support.serve):
  the CPU of it and its fitting process over 10 s with no tab open (after 5 s of start-up),
  then with one tab (headless Chromium, whose own CPU is not counted) paused and playing.
- slider: a protocol-level client in its own process (tests.support.probe: the websocket
  messages of a tab) sends slider updates at the browser's rate (20 a second). "server" is
  from the moment the update message is taken off the websocket to the moment the hand's new
  placements are flushed to the clients; "round trip" is from the client's send to its receipt
  of the hand update.
  Measured idle and again while the recording streams.
- drag: the same client drags the index fingertip's handle (a start, updates at 20 a second
  along a path the finger can follow, an end). From the update message taken off the websocket
  to the hand's new placements flushed, the inverse kinematics included; an update the drag
  thread skipped for a newer one is counted, not timed.
- streaming: an in-memory recording of 20k-point frames at 30 fps plays for a few seconds with
  a client (in its own process) connected: frames the player pushed per second, point-cloud
  updates the client received per second, the server's CPU share. Then the same with headless
  Chromium as the client (software WebGL; skipped with --no-browser), counting the clouds the
  page renders.

- tracking: the demo tracked while it plays to one client: fits per second, frames skipped,
  and how many frames behind the playback each tracked fit came back.

Run: python benchmarks/viewer.py [--seconds 8] [--no-browser]; the drag alone: --drag
The README's pictures: python benchmarks/viewer.py --first-screen
web_assets/img/viewer-first-screen.png, --screenshot web_assets/img/viewer-fitted.png (the
demo's frame 20 fitted), --teaching-screenshot web_assets/img/viewer-teaching.png and
--drag-screenshot docs/images/drag.png (a fingertip dragged with the mouse, every handle shown)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from viser import _messages  # noqa: E402

from handviz import HandModel  # noqa: E402
from handviz.viewer.app import ViewerApp  # noqa: E402
from handviz.viewer.feeds import RecordingFeed, demo_recordings  # noqa: E402
from handviz.viewer.fitting import FitPanel  # noqa: E402
from handviz.viewer.pose import PosePanel  # noqa: E402
from handviz.viewer.scene import frame_client  # noqa: E402
from handviz.viewer.teaching import TeachPanel  # noqa: E402
from handviz.viewer.view import ViewPanel  # noqa: E402
from tests.support.browser import CHROMIUM, chromium, drag_handle  # noqa: E402
from tests.support.probe import Probe, updates_per_s  # noqa: E402
from tests.support.serve import cpu_share, free_port, serve_process  # noqa: E402


class CloudRecording:
    """``n`` frames of ``points`` points each: a hand-sized blob that drifts and breathes."""

    def __init__(self, model: HandModel, n: int = 90, points: int = 20_000, fps: float = 30.0):
        rng = np.random.default_rng(0)
        base, _ = __import__("trimesh").sample.sample_surface(model.mesh({}), points, seed=1)
        base = np.asarray(base) + rng.normal(0, 1.5, (points, 3))
        t = np.arange(n) / fps
        self.fps = fps
        self.theta = None
        self.intrinsics = None
        offset = np.stack([40 * np.sin(t), 20 * np.cos(t), -500 + 30 * np.sin(0.5 * t)], 1)
        scale = 1 + 0.03 * np.sin(3 * t)
        self._frames = [base * k + o for k, o in zip(scale, offset, strict=True)]

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, i: int) -> np.ndarray:
        return self._frames[i]


def percentiles(ms: list[float]) -> str:
    a = np.asarray(ms)
    return (
        f"p50 {np.median(a):6.2f} ms   p95 {np.percentile(a, 95):6.2f} ms   max {a.max():6.2f} ms"
    )


def slider_client(url: str, n: int) -> dict:
    """In its own process, like a browser tab: ``n`` slider updates at 20 a second."""
    probe = Probe(url)
    probe.wait(lambda p: p.value("pip_I") is not None)
    round_ms = []
    for k in range(n):
        value = 10.0 + (k % 200) * 0.5
        before = len(probe.updates_of("/hand/cylinders"))
        sent = probe.set_value("pip_I", value)
        if probe.wait(lambda p, b=before: len(p.updates_of("/hand/cylinders")) > b, 2.0):
            round_ms.append((probe.updates_of("/hand/cylinders")[-1].time - sent) * 1e3)
        time.sleep(0.05)
    probe.close()
    return {"round_ms": round_ms}


def drag_client(url: str, path_json: str) -> dict:
    """In its own process, like a browser tab: one drag of the index fingertip's handle along
    ``path_json`` (a JSON list of positions, mm), 20 updates a second."""
    probe = Probe(url)
    probe.wait(lambda p: p.value("pip_I") is not None)
    probe.drag("/handles/I_tip", json.loads(path_json), interval=0.05)
    time.sleep(0.5)
    probe.close()
    return {}


def stream_client(url: str, seconds: float) -> dict:
    """In its own process: point-cloud updates received per second."""
    return {"received_per_s": updates_per_s(url, "/cloud", "points", seconds)}


def run_client(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, __file__, "--client", *args], stdout=subprocess.PIPE, text=True
    )


def client_result(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate(timeout=120)
    return json.loads(out.strip().splitlines()[-1])


def measure_slider(app: ViewerApp, n: int = 120) -> tuple[list[float], list[float]]:
    """(server ms, round-trip ms) of ``n`` slider updates sent at 20 a second."""
    arrivals: dict[float, float] = {}
    pushed: list[tuple[float, float]] = []  # (pip_I value, perf_counter after flush)

    async def stamp(client_id, message: _messages.GuiUpdateMessage) -> None:
        value = message.updates.get("value")
        if isinstance(value, float | int):
            arrivals.setdefault(float(value), time.perf_counter())

    # viser runs the handlers of a message type in order: this one, first, only stamps arrival
    handlers = app.server._websock_server._incoming_handlers
    handlers.setdefault(_messages.GuiUpdateMessage, []).insert(0, stamp)
    show_pose = app.scene.show_pose

    def timed_show_pose(theta):
        show_pose(theta)
        pushed.append((float(theta[11]), time.perf_counter()))

    app.scene.show_pose = timed_show_pose
    try:
        result = client_result(run_client("slider", app.url, str(n)))
        server_ms = []
        for value, arrived in arrivals.items():
            done = [t for v, t in pushed if v == value and t >= arrived]
            if done:
                server_ms.append((done[0] - arrived) * 1e3)
    finally:
        app.scene.show_pose = show_pose
        handlers[_messages.GuiUpdateMessage].remove(stamp)
    return server_ms, result["round_ms"]


def measure_drag(app: ViewerApp, model: HandModel, n: int = 200) -> tuple[list[float], int]:
    """(server ms of each solved update, updates skipped) of one drag of ``n`` updates."""
    arrivals: dict[tuple, float] = {}
    timed: list[float] = []
    handles = app.panel(PosePanel).handles

    async def stamp(client_id, message: _messages.TransformControlsUpdateMessage) -> None:
        arrivals.setdefault(tuple(message.position), time.perf_counter())

    handlers = app.server._websock_server._incoming_handlers
    handlers.setdefault(_messages.TransformControlsUpdateMessage, []).insert(0, stamp)
    show_pose, drag_to = app.scene.show_pose, handles.drag_to
    flushed: list[float] = []

    def timed_show_pose(theta):
        show_pose(theta)  # the store's first listener: the hand, placed and flushed
        flushed.append(time.perf_counter())

    def timed_drag_to(name, position, wxyz, drag=None):
        flushed.clear()
        changed = drag_to(name, position, wxyz, drag)
        arrived = arrivals.get(tuple(float(v) for v in position))
        if changed and flushed and arrived is not None:
            timed.append((flushed[0] - arrived) * 1e3)
        return changed

    app.scene.show_pose, handles.drag_to = timed_show_pose, timed_drag_to
    try:
        theta = app.store.theta
        tip = model.forward(theta).joints["I_tip"]
        # back and forth, bending and straightening the finger; every position a new one
        phase = np.abs(np.sin(np.arange(1, n + 1) * np.pi / 40.0))
        path = [tip + [1e-4 * k, -30.0 * a, 35.0 * a] for k, a in enumerate(phase)]
        client_result(run_client("drag", app.url, json.dumps(np.round(path, 6).tolist())))
        handles.idle(10.0)
    finally:
        app.scene.show_pose, handles.drag_to = show_pose, drag_to
        handlers[_messages.TransformControlsUpdateMessage].remove(stamp)
    app.store.set(theta, "benchmark")
    return timed, len(arrivals) - len(timed)


def stream(app: ViewerApp, model: HandModel, seconds: float, browser: bool) -> dict:
    rec = CloudRecording(model)
    view = app.panel(ViewPanel)
    view.max_points.value = 20_000
    view.colour.value = False  # the figure is the stream itself
    out: dict = {}
    page = None
    browser_stack = contextlib.ExitStack()  # Chromium, then Playwright, closed at the end
    if browser:
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        browser_stack.callback(pw.stop)
        ctx = browser_stack.enter_context(chromium(pw, {"width": 800, "height": 600}))
        page = ctx.new_page()
        page.goto(app.url)
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/cloud']"
        )
        # count the cloud's geometry changes the page renders (one check per animation frame)
        page.evaluate(
            """() => { window.__cloudUpdates = 0; window.__ticks = 0; let last = null;
              const tick = () => { window.__ticks += 1;
                const n = window.__viserMutable.nodeRefFromName['/cloud'];
                let g = null; n && n.traverse(c => { if (c.geometry && !g) g = c.geometry; });
                const p = g && g.attributes.position;
                const key = p ? p.array.buffer : null;
                if (key && key !== last) { window.__cloudUpdates += 1; last = key; }
                requestAnimationFrame(tick); };
              requestAnimationFrame(tick); }"""
        )
    app.player.loop = True
    app.session.load_feed(RecordingFeed(rec, "20k points at 30 fps"))
    time.sleep(1.0)  # warm up
    client = None if browser else run_client("stream", app.url, str(seconds))
    time.sleep(1.5)  # the client connects and settles
    shown0 = app.player.frames_shown
    cpu0, t0 = time.process_time(), time.perf_counter()
    seen0 = page.evaluate("() => [window.__cloudUpdates, window.__ticks]") if page else 0
    time.sleep(seconds)
    wall = time.perf_counter() - t0
    out["pushed_per_s"] = (app.player.frames_shown - shown0) / wall
    out["cpu_share"] = (time.process_time() - cpu0) / wall
    if client is not None:
        out.update(client_result(client))
        out["slider_while_streaming"] = measure_slider(app, n=int(seconds * 10))
    if page:
        seen1 = page.evaluate("() => [window.__cloudUpdates, window.__ticks]")
        out["rendered_per_s"] = (seen1[0] - seen0[0]) / wall
        out["page_fps"] = (seen1[1] - seen0[1]) / wall
    browser_stack.close()
    app.player.unload()
    return out


def demo_figures(seconds: float) -> dict | None:
    """The bundled demo recording as the viewer plays it to one client (segmentation, distance
    colours), then tracked while it plays: fits per second, frames skipped, and how many frames
    behind the playback each tracked fit came back."""
    demos = demo_recordings()
    if not demos:
        return None
    app = ViewerApp(port=free_port())
    client = run_client("stream", app.url, str(2 * seconds + 12))
    try:
        fit = app.panel(FitPanel)
        app.player.loop = True
        app.session.open_recording(demos[0])
        time.sleep(1.5)
        shown0, t0 = app.player.frames_shown, time.perf_counter()
        cpu0 = time.process_time()
        time.sleep(seconds)
        wall = time.perf_counter() - t0
        out = {
            "shown_per_s": (app.player.frames_shown - shown0) / wall,
            "cpu_share": (time.process_time() - cpu0) / wall,
        }
        app.panel(ViewPanel).colour.value = False
        fit.runner.wait_ready()
        fit.track.value = True
        time.sleep(3.0)  # the first frame is a global search
        worker = fit.worker
        done0, drop0, t0 = worker.completed, worker.dropped, time.perf_counter()
        behind = []
        while time.perf_counter() - t0 < seconds:
            done = worker.completed
            time.sleep(0.01)
            if worker.completed != done and fit.behind is not None:
                behind.append(fit.behind)
        wall = time.perf_counter() - t0
        out["tracked_per_s"] = (worker.completed - done0) / wall
        out["dropped_per_s"] = (worker.dropped - drop0) / wall
        out["behind"] = behind
        out.update(client_result(client))
        return out
    finally:
        app.stop()


def served_figures(seconds: float, browser: bool) -> dict:
    """``handviz serve`` as ``make serve`` starts it, in its own process: its CPU (with its
    fitting process) with no tab open, then with one tab (headless Chromium; a protocol-level
    client with --no-browser) playing the demo."""
    out = {}
    with serve_process(free_port(), free_port()) as served:
        time.sleep(5.0)  # start-up settles
        out["idle"] = cpu_share(served.process.pid, 10.0)
        stack = contextlib.ExitStack()
        if browser:
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            stack.callback(pw.stop)
            ctx = stack.enter_context(chromium(pw, {"width": 1200, "height": 800}))
            page = ctx.new_page()
            page.goto(served.url)
            page.wait_for_function(
                "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/cloud']"
            )
            page.get_by_role("tab", name="Playback").click()
            time.sleep(10.0)  # the fitting process starts and warms up when a tab opens
            out["one_tab_paused"] = cpu_share(served.process.pid, seconds)
            page.get_by_role("button", name="Play").click()
        else:
            probe = Probe(served.url)
            stack.callback(probe.close)
            time.sleep(10.0)
            out["one_tab_paused"] = cpu_share(served.process.pid, seconds)
            probe.click("Play")
        time.sleep(4.0)  # a loop of the demo: its frames are prepared once
        out["one_tab_playing"] = cpu_share(served.process.pid, seconds)
        out["client"] = "headless Chromium" if browser else "protocol-level client"
        stack.close()
    return out


def _open_page(app_url: str, viewport: dict, ctx, tab: str, ready_node: str = "/hand/cylinders"):
    page = ctx.new_page()
    page.set_default_timeout(180_000)  # software WebGL on a busy machine
    page.goto(app_url)
    page.wait_for_function(
        f"() => window.__viserMutable && window.__viserMutable.nodeRefFromName['{ready_node}']"
    )
    page.wait_for_timeout(1500)
    page.evaluate(
        """() => document.querySelectorAll('.mantine-Notification-root button')
        .forEach(b => b.click())"""
    )
    page.get_by_role("tab", name=tab).click()
    return page


def first_screen(path: Path) -> None:
    """What a newcomer sees after ``make serve``: the demo paused on its first frame."""
    from playwright.sync_api import sync_playwright

    from handviz.cli import build_parser
    from handviz.viewer.commands import start

    args = build_parser("serve").parse_args(["serve", "--port", str(free_port()), "--no-api"])
    app, _, messages = start(args)
    try:
        viewport = {"width": 1200, "height": 800}
        with sync_playwright() as pw, chromium(pw, viewport) as ctx:
            page = _open_page(app.url, viewport, ctx, "Pose", "/cloud")
            page.wait_for_timeout(4000)  # software WebGL: let it draw a few frames
            page.screenshot(path=str(path))
        print(f"wrote {path}", *messages)
    finally:
        app.stop()


def screenshot(path: Path, frame: int) -> None:
    """The README's picture: the demo recording's frame ``frame`` fitted, in headless Chromium."""
    from playwright.sync_api import sync_playwright

    demos = demo_recordings()
    if not demos:
        raise SystemExit("the screenshot needs the demo recordings in demo_data/")
    app = ViewerApp(port=free_port())
    try:
        session, fit = app.session, app.panel(FitPanel)
        session.open_recording(demos[0], play=False)
        app.player.seek(frame)
        while session.current is None or session.current.index != frame:
            time.sleep(0.05)
        fit.fit_current()
        time.sleep(0.5)
        fit.worker.idle(120)
        print(fit.status.content.replace("**", ""))
        print(fit.truth_text.content.replace("**", ""))
        with sync_playwright() as pw, chromium(pw, {"width": 1280, "height": 760}) as ctx:
            page = _open_page(app.url, {}, ctx, "Fit", "/cloud")
            page.wait_for_timeout(4000)
            page.screenshot(path=str(path))
        print(f"wrote {path}")
    finally:
        app.stop()


def teaching_screenshot(path: Path) -> None:
    """The teaching view: the index middle phalanx's chain, two factors applied (P1, P2), after
    "Look at the whole path"."""
    from playwright.sync_api import sync_playwright

    app = ViewerApp(port=free_port())
    try:
        teach = app.panel(TeachPanel)
        app.store.set_values(
            {"x": 20.0, "y": -60.0, "z": -520.0, "pitch": 25.0, "mcp_x_I": 35.0, "pip_I": 70.0}
        )
        teach.show.value = True
        teach.step.value = 2
        with sync_playwright() as pw, chromium(pw, {"width": 1280, "height": 860}) as ctx:
            page = _open_page(app.url, {}, ctx, "Teach", "/teaching/segment")
            page.get_by_role("button", name="Look at the whole path").click()
            page.wait_for_timeout(4000)
            page.screenshot(path=str(path))
        print(f"wrote {path}")
    finally:
        app.stop()


def print_drag(server_ms: list[float], skipped: int) -> None:
    print("handle drag -> hand update (inverse kinematics of the finger), one client:")
    print(
        f"  server        {percentiles(server_ms)}   goal p95 < 10 ms   ratio p95/goal "
        f"{np.percentile(server_ms, 95) / 10:.2f}   ({len(server_ms)} updates timed, "
        f"{skipped} skipped for a newer one)"
    )


def drag_figure() -> None:
    """The drag latency alone, on an idle viewer (no recording)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores shared)")
    model = HandModel()
    app = ViewerApp(model=model, port=free_port(), demo_dir=Path("/nonexistent"))
    try:
        app.store.set_values({"z": -500.0, "y": -60.0})
        app.panel(PosePanel).handles.idle(30.0)
        print_drag(*measure_drag(app, model))
    finally:
        app.stop()


def drag_screenshot(path: Path) -> None:
    """A fingertip's handle dragged with the mouse in headless Chromium: the index bent, every
    joint's handle shown."""
    from playwright.sync_api import sync_playwright

    model = HandModel()
    app = ViewerApp(model=model, port=free_port(), demo_dir=Path("/nonexistent"))
    try:
        pose = app.panel(PosePanel)
        app.store.set_values(
            {"z": -500.0, "pitch": 20.0, "yaw": -15.0, "pip_I": 20.0, "pip_M": 30.0}
        )
        pose.handle_choice.value = "every joint"
        pose.handles.show("every joint")
        with sync_playwright() as pw, chromium(pw, {"width": 1280, "height": 800}) as ctx:
            page = _open_page(app.url, {}, ctx, "Pose", "/handles/I_tip")
            for client in app.server.get_clients().values():
                frame_client(client, app.scene.hand_extent(with_points=False), fill=0.6)
            page.wait_for_timeout(3000)
            # the index's sliders in sight, to see them follow
            page.get_by_text("Pose tools", exact=True).click()
            page.get_by_text("Index (I)", exact=True).click()
            page.wait_for_timeout(1000)
            # down the y arrow, towards the wrist: the finger curls to follow
            drag_handle(page, "I_tip", axis=1, pixels=-90.0, steps=14)
            pose.handles.idle(10.0)
            page.wait_for_timeout(3000)
            page.screenshot(path=str(path))
        print(f"wrote {path}: {app.store.theta.round(1).tolist()}")
    finally:
        app.stop()


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--client":
        kind, url, arg = sys.argv[2:5]
        if kind == "drag":
            print(json.dumps(drag_client(url, arg)))
            return
        fn = slider_client if kind == "slider" else stream_client
        print(json.dumps(fn(url, int(arg) if kind == "slider" else float(arg))))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--no-browser", action="store_true", help="skip the Chromium runs")
    parser.add_argument(
        "--first-screen", type=Path, metavar="PNG", help="only write the first screen's picture"
    )
    parser.add_argument(
        "--screenshot", type=Path, metavar="PNG", help="only write the fitted frame's picture"
    )
    parser.add_argument("--frame", type=int, default=20, help="the frame fitted in the picture")
    parser.add_argument(
        "--teaching-screenshot", type=Path, metavar="PNG", help="only write the teaching picture"
    )
    parser.add_argument("--drag", action="store_true", help="only the drag latency figure")
    parser.add_argument(
        "--drag-screenshot", type=Path, metavar="PNG", help="only write the drag picture"
    )
    args = parser.parse_args()
    if args.drag:
        drag_figure()
        return
    if args.drag_screenshot:
        drag_screenshot(args.drag_screenshot)
        return
    if args.first_screen:
        first_screen(args.first_screen)
        return
    if args.screenshot:
        screenshot(args.screenshot, args.frame)
        return
    if args.teaching_screenshot:
        teaching_screenshot(args.teaching_screenshot)
        return
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    browser = not args.no_browser and Path(CHROMIUM).exists()
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores shared)")
    v = served_figures(args.seconds, browser)
    print("handviz serve on the demo recording (its process and its fitting process):")
    print(
        f"  no tab open   CPU {100 * v['idle']:5.1f}% of a core over 10 s   goal < 1%   ratio "
        f"{100 * v['idle']:.2f}"
    )
    print(f"  one tab       CPU {100 * v['one_tab_paused']:5.1f}% paused ({v['client']})")
    print(
        f"  one tab       CPU {100 * v['one_tab_playing']:5.1f}% playing the demo   goal < 30%   "
        f"ratio {v['one_tab_playing'] / 0.30:.2f}"
    )
    model = HandModel()
    app = ViewerApp(model=model, port=free_port())
    try:
        server_ms, round_ms = measure_slider(app)
        print("slider change -> hand update, idle viewer, one client:")
        print(
            f"  server        {percentiles(server_ms)}   goal < 10 ms   ratio p95/goal "
            f"{np.percentile(server_ms, 95) / 10:.2f}"
        )
        print(f"  round trip    {percentiles(round_ms)}   (client send -> client receipt)")
        print_drag(*measure_drag(app, model))
        s = stream(app, model, args.seconds, browser=False)
        print("streaming 20k points a frame, 30 fps recording, protocol-level client:")
        print(
            f"  pushed        {s['pushed_per_s']:6.1f} frames/s   goal 30   ratio "
            f"{s['pushed_per_s'] / 30:.2f}"
        )
        print(
            f"  received      {s['received_per_s']:6.1f} frames/s by the client   server "
            f"CPU {100 * s['cpu_share']:.0f}% of a core"
        )
        sv, rt = s["slider_while_streaming"]
        if sv:
            print(f"  slider while streaming: server {percentiles(sv)}")
            print(f"                          round trip {percentiles(rt)}")
        d = demo_figures(args.seconds)
        if d is not None:
            print("the demo recording (hand segmentation, points coloured by distance):")
            print(
                f"  shown         {d['shown_per_s']:6.1f} frames/s   (a 30 fps recording)   "
                f"received {d['received_per_s']:.1f}/s by the client, viewer CPU "
                f"{100 * d['cpu_share']:.0f}%"
            )
            print(
                f"  tracking      {d['tracked_per_s']:6.1f} fits/s while playing (colours "
                f"off), {d['dropped_per_s']:.1f} frames/s skipped"
            )
            if d["behind"]:
                b = np.asarray(d["behind"])
                print(
                    f"  tracking lag  median {np.median(b):.0f} frames, p90 "
                    f"{np.percentile(b, 90):.0f}, max {b.max()} behind the playback "
                    f"({len(b)} fits)"
                )
        if browser:
            b = stream(app, model, args.seconds, browser=True)
            print("streaming into headless Chromium (software WebGL on the same 2 cores):")
            print(
                f"  pushed        {b['pushed_per_s']:6.1f} frames/s   goal 30   ratio "
                f"{b['pushed_per_s'] / 30:.2f}"
            )
            print(
                f"  rendered      {b['rendered_per_s']:6.1f} new clouds/s in the page, which "
                f"draws {b['page_fps']:.1f} frames/s; server CPU {100 * b['cpu_share']:.0f}%"
            )
    finally:
        app.stop()


if __name__ == "__main__":
    main()
