"""Viewer figures: slider change to updated scene; streaming 20k points a frame at 30 fps.

Goals (issue 6):
- a slider change reaches the scene update on the server in under 10 ms;
- a 30 fps recording with 20k points a frame streams from the server at 30 frames per second.

How it measures (no timed assertions; figures beside the goals):
- slider: a protocol-level client in its own process (tests.support.probe: the websocket
  messages of a tab) sends slider updates at the browser's rate (20 a second). "server" is
  from the moment the update message is taken off the websocket to the moment the hand's new
  placements are flushed to the clients; "round trip" is from the client's send to its receipt
  of the hand update.
  Measured idle and again while the recording streams.
- streaming: an in-memory recording of 20k-point frames at 30 fps plays for a few seconds with
  a client (in its own process) connected: frames the player pushed per second, point-cloud
  updates the client received per second, the server's CPU share. Then the same with headless
  Chromium as the client (software WebGL; skipped with --no-browser), counting the clouds the
  page renders.

Run: python benchmarks/viewer.py [--seconds 8] [--no-browser]
The README's pictures: python benchmarks/viewer.py --screenshot web_assets/img/viewer-fitted.png
(needs the demo recordings) and --teaching-screenshot web_assets/img/viewer-teaching.png
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from viser import _messages  # noqa: E402

from handviz import HandModel  # noqa: E402
from handviz.viewer.app import ViewerApp  # noqa: E402
from handviz.viewer.backends import Backends  # noqa: E402
from handviz.viewer.playback import RecordingFeed  # noqa: E402
from tests.support.browser import CHROMIUM, chromium  # noqa: E402
from tests.support.probe import Probe  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


def stream_client(url: str, seconds: float) -> dict:
    """In its own process: point-cloud updates received per second."""
    probe = Probe(url)
    probe.wait(lambda p: p.value("pip_I") is not None)
    time.sleep(1.0)
    t0 = time.perf_counter()
    time.sleep(seconds)
    t1 = time.perf_counter()
    got = [u for u in probe.updates_of("/cloud") if t0 <= u.time < t1 and "points" in u.props]
    probe.close()
    return {"received_per_s": len(got) / (t1 - t0)}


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


def stream(app: ViewerApp, model: HandModel, seconds: float, browser: bool) -> dict:
    rec = CloudRecording(model)
    app.max_points.value = 20_000
    app.fitting.colour.value = False  # the figure is the stream itself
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
    app.load_feed(RecordingFeed(rec, "20k points at 30 fps"))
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
    """The bundled demo recording as the viewer plays it: segmentation, distance colours, and
    tracking beside it (the real backends; None where they are not installed)."""
    from handviz.viewer.app import demo_recordings
    from handviz.viewer.backends import discover

    backends = discover()
    demos = demo_recordings()
    if not (backends.segment_hand and demos):
        return None
    app = ViewerApp(backends=backends, port=free_port())
    client = run_client("stream", app.url, str(seconds))
    try:
        app.player.loop = True
        app.open_recording(demos[0])
        time.sleep(1.5)
        shown0, t0 = app.player.frames_shown, time.perf_counter()
        time.sleep(seconds)
        out = {"shown_per_s": (app.player.frames_shown - shown0) / (time.perf_counter() - t0)}
        out.update(client_result(client))
        if backends.has_fitting:
            app.fitting.colour.value = False
            app.fitting.track.value = True
            time.sleep(6.0)  # the fitting process starts; the first frame is a global search
            done0, drop0, t0 = app.fit_worker.completed, app.fit_worker.dropped, time.perf_counter()
            time.sleep(seconds)
            wall = time.perf_counter() - t0
            out["tracked_per_s"] = (app.fit_worker.completed - done0) / wall
            out["dropped_per_s"] = (app.fit_worker.dropped - drop0) / wall
        return out
    finally:
        app.stop()


def screenshot(path: Path, frame: int) -> None:
    """The README's picture: the demo recording's frame ``frame`` fitted, in headless Chromium."""
    from playwright.sync_api import sync_playwright

    from handviz.viewer.app import demo_recordings
    from handviz.viewer.backends import discover
    from handviz.viewer.scene import camera_view_of

    backends = discover()
    demos = demo_recordings()
    if not (backends.has_fitting and backends.segment_hand and demos):
        raise SystemExit(f"the screenshot needs depth, fitting and demo_data/: {backends.missing}")
    app = ViewerApp(backends=backends, port=free_port())
    try:
        app.open_recording(demos[0])
        app.player.pause()
        app.player.seek(frame)
        while app.current is None or app.current.index != frame:
            time.sleep(0.05)
        app.fit_current()
        time.sleep(0.5)
        app.fit_worker.idle(120)
        print(app.fitting.status.content.replace("**", ""))
        print(app.fitting.truth_text.content.replace("**", ""))
        app.cloud_apart.value = True
        joints = app.model.forward(app.store.theta).joint_array
        seen = np.concatenate([joints, joints + app.scene.CLOUD_APART_OFFSET])
        position, look_at = camera_view_of(seen, margin=0.85)
        # the panel covers the right third: aim a little right of the middle of what is seen
        app.server.initial_camera.position = position + np.array([110.0, 0.0, 0.0])
        app.server.initial_camera.look_at = look_at + np.array([110.0, 0.0, 0.0])
        with sync_playwright() as pw, chromium(pw, {"width": 1280, "height": 760}) as ctx:
            page = ctx.new_page()
            page.goto(app.url)
            page.wait_for_function(
                "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/cloud']"
            )
            page.wait_for_timeout(1500)
            page.evaluate(
                """() => document.querySelectorAll('.mantine-Notification-root button')
                .forEach(b => b.click())"""
            )
            page.get_by_role("tab", name="Fit").click()
            page.wait_for_timeout(4000)  # software WebGL: let it draw a few frames
            page.screenshot(path=str(path))
        print(f"wrote {path}")
    finally:
        app.stop()


def teaching_screenshot(path: Path) -> None:
    """The teaching view: the index middle phalanx's chain, two factors applied (P1, P2)."""
    from playwright.sync_api import sync_playwright

    from handviz.viewer.scene import camera_view_of

    app = ViewerApp(backends=Backends(), port=free_port())
    try:
        app.store.set_values({"x": 90.0, "z": -60.0, "pitch": 25.0, "mcp_x_I": 35.0, "pip_I": 70.0})
        app.teaching.show.value = True
        app.teaching.step.value = 2
        position, look_at = camera_view_of(app.teaching.view_points(), margin=0.75)
        app.server.initial_camera.position = position + np.array([70.0, 0.0, 0.0])
        app.server.initial_camera.look_at = look_at + np.array([70.0, 0.0, 0.0])
        with sync_playwright() as pw, chromium(pw, {"width": 1280, "height": 860}) as ctx:
            page = ctx.new_page()
            page.goto(app.url)
            page.wait_for_function(
                "() => window.__viserMutable && "
                "window.__viserMutable.nodeRefFromName['/teaching/segment']"
            )
            page.wait_for_timeout(1500)
            page.evaluate(
                """() => document.querySelectorAll('.mantine-Notification-root button')
                .forEach(b => b.click())"""
            )
            page.get_by_role("tab", name="Teach").click()
            page.wait_for_timeout(4000)
            page.screenshot(path=str(path))
        print(f"wrote {path}")
    finally:
        app.stop()


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--client":
        kind, url, arg = sys.argv[2:5]
        fn = slider_client if kind == "slider" else stream_client
        print(json.dumps(fn(url, int(arg) if kind == "slider" else float(arg))))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--no-browser", action="store_true", help="skip the Chromium run")
    parser.add_argument(
        "--screenshot", type=Path, metavar="PNG", help="only write the README's picture"
    )
    parser.add_argument("--frame", type=int, default=20, help="the frame fitted in the picture")
    parser.add_argument(
        "--teaching-screenshot", type=Path, metavar="PNG", help="only write the teaching picture"
    )
    args = parser.parse_args()
    if args.screenshot:
        screenshot(args.screenshot, args.frame)
        return
    if args.teaching_screenshot:
        teaching_screenshot(args.teaching_screenshot)
        return
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    model = HandModel()
    app = ViewerApp(model=model, backends=Backends(), port=free_port())
    try:
        server_ms, round_ms = measure_slider(app)
        print(f"load average {os.getloadavg()[0]:.2f} (2 cores shared)")
        print("slider change -> hand update, idle viewer, one client:")
        print(
            f"  server        {percentiles(server_ms)}   goal < 10 ms   ratio p95/goal "
            f"{np.percentile(server_ms, 95) / 10:.2f}"
        )
        print(f"  round trip    {percentiles(round_ms)}   (client send -> client receipt)")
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
                f"received {d['received_per_s']:.1f}/s by the client"
            )
            if "tracked_per_s" in d:
                print(
                    f"  tracking      {d['tracked_per_s']:6.1f} fits/s while playing (colours "
                    f"off), {d['dropped_per_s']:.1f} frames/s skipped"
                )
        if not args.no_browser and Path(CHROMIUM).exists():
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
