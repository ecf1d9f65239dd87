"""Depth input speed: back-projection plus hand segmentation, and synthetic rendering (640 x 480).

Goals (issue 4): segmentation with back-projection at 300+ frames per second, synthetic
rendering at 30+ frames per second, so that neither limits a 30 fps stream.
Also the first segment_hand of a fresh process, with an empty numba cache (a fresh install: the
kernels compile) and with it filled (warm start).
Run: python benchmarks/depth.py   (the real SR305 frames are used when ../shared is found)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core


from handviz import HandModel  # noqa: E402
from handviz.depth.camera import KINECT_V1, backproject  # noqa: E402
from handviz.depth.frames import DepthFrame  # noqa: E402
from handviz.depth.recordings import open_recording  # noqa: E402
from handviz.depth.segmentation import segment_hand  # noqa: E402
from handviz.depth.synthetic import SyntheticScene, render_depth  # noqa: E402

SR305_DATA = Path("shared") / "data" / "realsense-sr305-hand"


def find_sr305() -> list[Path]:
    for parent in Path(__file__).resolve().parents:
        if (parent / SR305_DATA).is_dir():
            return sorted(p for p in (parent / SR305_DATA).iterdir() if p.is_dir())
    return []


def per_frame(fn, items, repeats: int) -> float:
    """Mean over ``items`` of the best of ``repeats`` runs of ``fn(item)``, in seconds.

    The best of several runs is the cost of the work itself; on a shared machine the other runs
    mostly measure the neighbours (the load average is printed with the figures).
    """
    fn(items[0])
    best = []
    for item in items:
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn(item)
            times.append(time.perf_counter() - t)
        best.append(min(times))
    return sum(best) / len(best)


def line(label: str, seconds: float, goal_fps: float | None = None) -> None:
    fps = 1.0 / seconds
    text = f"{label:40s} {seconds * 1e3:7.2f} ms  {fps:7.1f} fps"
    if goal_fps:
        text += f"   goal >= {goal_fps:g} fps   ratio {fps / goal_fps:.2f}"
    print(text)


# the first segment_hand of a fresh process, timed in it (imports not counted)
_FIRST_SEGMENT = """
import time
from handviz.depth.scenes import random_scenes
from handviz.depth.segmentation import segment_hand
frame = next(iter(random_scenes(1, 11))).frame(0)
t = time.perf_counter()
segment_hand(frame)
print(time.perf_counter() - t)
"""


def first_segment_seconds(numba_cache: str) -> float:
    """Seconds of the first segment_hand in a new Python process whose numba cache is
    ``numba_cache``: empty, it is a fresh install's first call (the kernels compiled)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=numba_cache)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH", "")]
    )
    run = subprocess.run([sys.executable, "-c", _FIRST_SEGMENT], env=env, check=True,
                         capture_output=True, text=True)  # fmt: skip
    return float(run.stdout.split()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--start-only", action="store_true", help="only the cold and warm start")
    args = p.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"load average {load:.2f} on {os.cpu_count()} cores; best of repeated runs per frame; "
        "segment_hand includes back-projecting the hand's points"
    )
    with tempfile.TemporaryDirectory() as cache:
        cold = first_segment_seconds(cache)
        warm = first_segment_seconds(cache)  # the kernels cached by the first
    print(f"{'cold start: first segment_hand, empty numba cache':40s} {cold:7.2f} s")
    print(f"{'warm start: first segment_hand, kernels cached':40s} {warm:7.2f} s")
    if args.start_only:
        return
    model = HandModel()
    scene = SyntheticScene("random_walk", n_frames=30, seed=0)
    synthetic = [DepthFrame(scene.depth(k), KINECT_V1, k / 30, k) for k in range(len(scene))]
    real = [f for folder in find_sr305() for f in open_recording(folder, sensor="sr305")]

    full = synthetic[0]
    line("back-projection, all 640x480 pixels", per_frame(
        lambda f: backproject(f.depth, f.intrinsics), [full], 50))  # fmt: skip
    if real:
        line(f"segment_hand, {len(real)} real SR305 frames",
             per_frame(segment_hand, real, 15), 300)  # fmt: skip
    line(f"segment_hand, {len(synthetic)} synthetic frames",
         per_frame(segment_hand, synthetic, 15), 300)  # fmt: skip

    thetas = list(scene.thetas)
    line("render_depth, the model alone",
         per_frame(lambda th: render_depth(model, th, KINECT_V1), thetas, 5), 30)  # fmt: skip
    line("synthetic frame, scene + Kinect effects",
         per_frame(scene.depth, list(range(len(scene))), 5), 30)  # fmt: skip


if __name__ == "__main__":
    main()
