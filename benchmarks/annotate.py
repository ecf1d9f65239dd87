"""Propagating annotations through the demo recordings, against plain tracking of the same frames.

Goal (issue 14): propagation runs at tracking speed, >= 60 frames of fitting per second on one
core. The three demo recordings (demo_data/*.npz: 90 + 120 + 90 = 300 frames) are copied to a
temporary folder (their annotation files are written beside them). In each, frame 0 is
annotated with the recording's own pose and propagated forwards; where a frame is left
doubtful, the first such is annotated with its true pose (as a person would) and propagation
goes on from there. Then the same with the first and last frames annotated: every frame fitted
from both ends (two fits a frame; the second pass reuses the first's segmentations).

Times are CPU seconds of this thread (one core), split by timing the pipeline's two steps
where the loop calls them: segmentation (``segment_hand``) and fitting (``fit_segment``, the
tracker's update); the rest is the loop's own (reading frames, joint errors, the annotation
file's write). Fitting speed is given as in benchmarks/fit.py (1 / the median fit's CPU time)
and as throughput (fits / all fitting CPU time, the slow frames included), for propagation
and for plain tracking (``fit_frames`` with a tracker started from frame 0's true pose) of the
same frames. Joint errors are against the recordings' own poses.
The viewer's responsiveness while it propagates (``--viewer``): the Annotate tab of a viewer
propagates the demo random_walk.npz (first and last frames annotated) over and over in its
thread while a protocol-level client in its own process moves a pose slider 20 times a second
(benchmarks/viewer.py's slider client); the round trip (client send -> client receipt of the
hand's update), idle and while propagating, and the propagation's fits per second meanwhile.
``--screenshot PATH``: the Annotate tab in headless Chromium, open_to_fist partly annotated and
propagated (docs/images/annotate.png).
Run: python benchmarks/annotate.py [--frames N] | --viewer | --screenshot PATH
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the goal says

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import handviz.pipeline.recording as recording_module  # noqa: E402
from handviz.depth.recordings import open_recording, save_recording  # noqa: E402
from handviz.fitting import FitSettings, Tracker  # noqa: E402
from handviz.model import HandModel  # noqa: E402
from handviz.pipeline import fit_frames  # noqa: E402
from handviz.pipeline.annotations import Annotations  # noqa: E402
from handviz.pipeline.propagation import propagate  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEMOS = ("open_to_fist", "wrist_rotation", "random_walk")


class Clock:
    """CPU time of this thread and wall time, summed over what is timed."""

    def __init__(self):
        self.cpu = self.wall = 0.0

    def __enter__(self):
        self._cpu, self._wall = time.thread_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.cpu += time.thread_time() - self._cpu
        self.wall += time.perf_counter() - self._wall


class Timed:
    """The CPU time of each call of ``module.name`` while installed (the loop looks it up in
    its module at every call)."""

    def __init__(self, module, name: str):
        self.module, self.name, self.calls = module, name, []

    def __enter__(self):
        original = self.original = getattr(self.module, self.name)

        def timed(*args, **kwargs):
            started = time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.calls.append(time.thread_time() - started)

        setattr(self.module, self.name, timed)
        return self

    def __exit__(self, *exc):
        setattr(self.module, self.name, self.original)


def line(name: str, value: float, unit: str, goal: str = "", ratio: float | None = None) -> None:
    r = "" if ratio is None else f"ratio {ratio:.2f}"
    print(f"{name:52s} {value:9.2f} {unit:6s} {('goal ' + goal) if goal else '':13s} {r}")


def propagate_through(path: Path, both_ends: bool, settings: FitSettings) -> dict:
    """Annotate frame 0 (and the last, ``both_ends``) with the true pose, propagate; where a
    frame is left doubtful (or unreached), annotate the first such with its true pose and
    propagate on from it."""
    rec = open_recording(path)
    n = len(rec)
    store = Annotations.beside(path, n)
    store.set(0, rec.theta[0], source="recording")
    if both_ends:
        store.set(n - 1, rec.theta[n - 1], source="recording")
    clock, fits, fixes, final = Clock(), 0, [], {}
    start = 0
    while True:
        with clock:
            result = propagate(store, rec, start, settings=settings)
        fits += result.fits
        final.update(result.kept)
        bad = [
            i
            for i in result.stretch
            if i not in result.kept or result.kept[i].fit is None
            or result.kept[i].fit.verdict != "ok"
        ]  # fmt: skip
        if not bad:
            break
        start = bad[0]
        store.set(start, rec.theta[start], source="recording")  # a person fixes that frame
        fixes.append(start)
    kept = [f for i, f in final.items() if i not in store.annotations()]
    return {
        "frames": n,
        "fits": fits,
        "cpu": clock.cpu,
        "wall": clock.wall,
        "fixes": fixes,
        "errors": [f.joint_error_mm.mean() for f in kept if f.fit is not None],
        "verdicts": [f.fit.verdict if f.fit else "failed" for f in kept],
    }


def track_through(rec, settings: FitSettings) -> tuple[int, float, float]:
    """Plain tracking of frames 1.. from the true pose of frame 0: (fits, CPU s, wall s)."""
    model = HandModel()
    tracker = Tracker(model, settings, initial_theta=rec.theta[0])
    clock = Clock()
    with clock:
        out = fit_frames(rec, range(1, len(rec)), model, tracker, settings)
    return len(out), clock.cpu, clock.wall


def report(what: str, fits: int, cpu: float, wall: float, seg: Timed, fit: Timed) -> float:
    """Print a run's figures; returns its fitting speed (1 / median fit)."""
    per_fit = np.array(fit.calls)
    fps = 1.0 / np.median(per_fit)
    line(f"{what}: fitting, frames/s, one core (median fit)", fps, "fps", ">= 60", fps / 60)
    line(f"{what}: fitting throughput (all fits)", len(per_fit) / per_fit.sum(), "fps")
    line(f"{what}: fits/s of everything", fits / cpu, "fps")
    rest = cpu - per_fit.sum() - sum(seg.calls)
    print(
        f"  {fits} fits, {len(seg.calls)} segmentations: {cpu:.1f} s CPU ({wall:.1f} s wall) = "
        f"fitting {per_fit.sum():.1f} s (median {np.median(per_fit) * 1e3:.1f} ms, 90th "
        f"percentile {np.percentile(per_fit, 90) * 1e3:.1f} ms) + segmentation "
        f"{sum(seg.calls):.1f} s ({np.median(seg.calls) * 1e3:.1f} ms each) + the loop "
        f"{rest:.2f} s ({rest / fits * 1e3:.2f} ms a fit)"
    )
    return fps


def annotating_viewer(path: Path):
    """A viewer (the real backends) with the recording at ``path`` open, paused, and its
    Annotate panel."""
    from benchmarks.viewer import free_port
    from handviz.viewer.annotate import AnnotatePanel
    from handviz.viewer.app import ViewerApp

    app = ViewerApp(port=free_port(), demo_dir=Path(path).parent / "no-demo")
    app.session.open_recording(path, play=False)
    while app.session.current is None:
        time.sleep(0.05)
    return app, app.panel(AnnotatePanel)


def go_to(app, index: int) -> None:
    app.player.pause_at(index)
    while app.session.current.index != index:
        time.sleep(0.02)


def annotate_frame(app, panel, index: int) -> None:
    """As a person does: go to the frame, pose the hand (its true pose), set it."""
    go_to(app, index)
    app.store.set(app.session.feed.truth(index), "slider")
    panel.set_ground_truth()


def viewer_figures() -> None:
    """The GUI round trip while the Annotate tab propagates (see the module's docstring)."""
    from benchmarks.viewer import client_result, percentiles, run_client

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(shutil.copy(REPO / "demo_data" / "random_walk.npz", tmp))
        app, panel = annotating_viewer(path)
        try:
            n = len(app.session.feed.recording)
            annotate_frame(app, panel, n - 1)
            annotate_frame(app, panel, 0)
            idle = client_result(run_client("slider", app.url, "100"))["round_ms"]
            panel.direction.value = "forwards"
            done = threading.Event()
            fits, runs, started = [0], [0], time.perf_counter()

            def again() -> None:  # propagate over and over until the client is done
                while not done.is_set():
                    panel.start_propagation()
                    panel.wait_propagation(600)
                    fits[0] += sum(r.fits for r in panel.result or ())
                    runs[0] += 1

            worker = threading.Thread(target=again)
            worker.start()
            time.sleep(1.0)
            busy = client_result(run_client("slider", app.url, "100"))["round_ms"]
            done.set()
            panel.stop_propagation()
            worker.join()
            seconds = time.perf_counter() - started
            print(f"== the viewer propagating {path.name} ({n} frames, both ends annotated)")
            print(f"  slider round trip, idle          {percentiles(idle)}")
            print(f"  slider round trip, propagating   {percentiles(busy)}")
            line(
                "  p95 propagating / p95 idle",
                np.percentile(busy, 95) / np.percentile(idle, 95),
                "x",
            )
            print(
                f"  propagation meanwhile: {runs[0]} runs (the last stopped), "
                f"{fits[0]} fits, {fits[0] / seconds:.0f} fits/s in the viewer's thread"
            )
        finally:
            app.stop()


def screenshot(out: Path) -> None:
    """The Annotate tab: open_to_fist with frames 0, 45 and 70 annotated, 0 -> 45 propagated
    (both ends) and 70 forwards, paused on frame 30."""
    from playwright.sync_api import sync_playwright

    from tests.support.browser import chromium

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(shutil.copy(REPO / "demo_data" / "open_to_fist.npz", tmp))
        app, panel = annotating_viewer(path)
        try:
            for index in (70, 45, 0):
                annotate_frame(app, panel, index)
            panel.start_propagation()
            panel.wait_propagation(600)
            go_to(app, 70)
            panel.start_propagation()
            panel.wait_propagation(600)
            go_to(app, 30)
            viewport = {"width": 1280, "height": 820}
            with sync_playwright() as pw, chromium(pw, viewport) as ctx:
                page = ctx.new_page()
                page.set_default_timeout(180_000)
                page.goto(app.url)
                page.wait_for_function(
                    "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/cloud']"
                )
                page.wait_for_timeout(1500)
                page.evaluate(
                    """() => document.querySelectorAll('.mantine-Notification-root button')
                    .forEach(b => b.click())"""
                )
                page.get_by_role("tab", name="Annotate").click()
                page.wait_for_timeout(4000)
                page.screenshot(path=str(out))
            print(panel.where.content)
            print(panel.progress_text.content)
            print(f"wrote {out}")
        finally:
            app.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=None, help="only the first N of each demo")
    ap.add_argument("--viewer", action="store_true", help="the viewer's round trip meanwhile")
    ap.add_argument("--screenshot", type=Path, metavar="PATH", help="the Annotate tab's picture")
    args = ap.parse_args()
    if args.viewer:
        return viewer_figures()
    if args.screenshot:
        return screenshot(args.screenshot)
    settings = FitSettings()
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for name in DEMOS:
            src = REPO / "demo_data" / f"{name}.npz"
            if args.frames:
                rec = open_recording(src)
                k = min(args.frames, len(rec))
                dst = save_recording(
                    Path(tmp) / src.name,
                    rec.depth_array()[:k],
                    rec.intrinsics,
                    rec.timestamps[:k],
                    rec.theta[:k],
                )
            else:
                dst = Path(shutil.copy(src, Path(tmp) / src.name))
            paths.append(dst)
        total = sum(len(open_recording(p)) for p in paths)
        print(f"== {len(paths)} demo recordings, {total} frames (Kinect v1 noise, 640x480)")
        warm = open_recording(paths[0])  # compiled kernels and caches warm before timing
        fit_frames(warm, range(3), HandModel(), Tracker(HandModel(), settings), settings)
        print("== plain tracking (fit_frames, a tracker from frame 0's true pose)")
        fits = cpu = wall = 0.0
        with (
            Timed(recording_module, "segment_hand") as seg,
            Timed(recording_module, "fit_segment") as fit,
        ):
            for p in paths:
                f, c, w = track_through(open_recording(p), settings)
                fits, cpu, wall = fits + f, cpu + c, wall + w
        track_fps = report("tracking", int(fits), cpu, wall, seg, fit)
        for both in (False, True):
            what = "first and last frames annotated" if both else "frame 0 annotated"
            print(f"== propagation, {what}; a doubtful frame is annotated and passed")
            with (
                Timed(recording_module, "segment_hand") as seg,
                Timed(recording_module, "fit_segment") as fit,
            ):
                runs = [propagate_through(p, both, settings) for p in paths]
            for p, r in zip(paths, runs, strict=True):
                err = np.array(r["errors"])
                counts = {v: r["verdicts"].count(v) for v in ("ok", "doubtful", "failed")}
                print(
                    f"  {p.stem:15s} {r['frames']:4d} frames, {r['fits']:4d} fits, "
                    f"{len(r['fixes'])} doubtful frames annotated {r['fixes'] or ''}, "
                    f"kept {counts}, joint error of the fits {err.mean():.2f} mm "
                    f"(worst frame {err.max():.1f})"
                )
            fits = sum(r["fits"] for r in runs)
            cpu = sum(r["cpu"] for r in runs)
            wall = sum(r["wall"] for r in runs)
            fps = report("propagation", fits, cpu, wall, seg, fit)
            line("  against plain tracking's fitting (median fit)", fps / track_fps, "x")


if __name__ == "__main__":
    main()
