"""Keyframe animations: sampling speed, the nearest-orientation search, and the 10 s GLB.

Goals (issue 14): the GLB of a 10 s animation under 2 MB; an animation of 10 keys plays at
30 fps in the viewer with the server under 10 % of a core (one client, a protocol-level one in
a process of its own, receiving the hand's updates). Also printed: how fast a 10 s animation
samples at 30 fps (with random keys, about a fifth of the slerped palm orientations are outside
the ranges and take the nearest-orientation search), the search's cost per rotation, and the
time to write the GLB.
Run: python benchmarks/animation.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scipy.spatial.transform import Rotation  # noqa: E402

from handviz.animation import Animation  # noqa: E402
from handviz.animation.gltf import sample_times, save_glb  # noqa: E402
from handviz.model.orientation import palm_angles_batch  # noqa: E402
from handviz.model.parameters import LOWER, UPPER  # noqa: E402
from tests.support.probe import updates_per_s  # noqa: E402
from tests.support.serve import free_port  # noqa: E402


def best_of(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def random_animation(seed: int, keys: int = 11) -> Animation:
    """``keys`` random poses over 10 s."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -150.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 150.0)
    return Animation(np.linspace(0, 10, keys), rng.uniform(lo, hi, (keys, 21)), fps=30)


def hand_client(url: str, seconds: float) -> None:
    """In its own process, like a browser tab: the hand's updates received per second."""
    # the cylinders' positions: one update a pose shown
    received = updates_per_s(url, "/hand/cylinders", "batched_positions", seconds)
    print(json.dumps({"received_per_s": received}))


def played_in_viewer(seconds: float) -> None:
    """A 10-key animation played in a viewer without depth data, one client watching."""
    from handviz.viewer.animate import AnimatePanel
    from handviz.viewer.app import ViewerApp

    with tempfile.TemporaryDirectory() as empty:
        app = ViewerApp(port=free_port(), demo_dir=Path(empty))
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
        client = subprocess.Popen(
            [sys.executable, __file__, "--client", app.url, str(seconds)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        try:
            timeline = app.panel(AnimatePanel).timeline
            timeline.load(random_animation(2, keys=10))
            timeline.set_loop(True)
            timeline.play()
            time.sleep(2.0)  # the client connects; the first blocks are sampled
            shown0, cpu0, t0 = timeline.frames_shown, time.process_time(), time.perf_counter()
            time.sleep(seconds)
            wall = time.perf_counter() - t0
            shown = (timeline.frames_shown - shown0) / wall
            cpu = (time.process_time() - cpu0) / wall
            out, _ = client.communicate(timeout=60 + seconds)
            received = json.loads(out.strip().splitlines()[-1])["received_per_s"]
        finally:
            if client.poll() is None:
                client.kill()
            app.stop()
    print(
        f"played in the viewer (10 keys, 30 fps, one client): {shown:.1f} frames/s shown, "
        f"{received:.1f} hand updates/s received; server {cpu * 100:.1f} % of a core "
        f"(goal < 10 %: ratio {cpu / 0.10:.2f}) at load {os.getloadavg()[0]:.1f}"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    anim = random_animation(0)
    times = anim.frame_times()
    gaps = palm_angles_batch(anim._slerp(times))[1]
    t = best_of(lambda: anim.sample(times))
    print(
        f"sample a 10 s animation (11 random keys) at 30 fps: {len(times)} poses in "
        f"{t * 1e3:.1f} ms ({len(times) / t:,.0f} poses/s); {np.count_nonzero(gaps)} of them "
        "with the palm outside the ranges"
    )
    anim.sample(0.0)
    t = best_of(lambda: anim.sample(4.321), 20)
    print(f"one pose (a timeline's scrub): {t * 1e3:.2f} ms")

    far = Rotation.random(2000, random_state=1)
    far = far[palm_angles_batch(far)[1] > 0]
    t = best_of(lambda: palm_angles_batch(far))
    print(
        f"nearest reachable orientation: {len(far)} rotations in {t:.2f} s "
        f"({t / len(far) * 1e3:.2f} ms each)"
    )

    with tempfile.TemporaryDirectory() as tmp:
        for name, anim in (("random keys", random_animation(1)), ("presets", presets())):
            path = Path(tmp) / "ten.glb"
            t = best_of(lambda anim=anim, path=path: save_glb(anim, path), 2)
            size = path.stat().st_size
            print(
                f"GLB of 10 s ({name}): {size / 1e6:.3f} MB ({len(sample_times(anim))} samples, "
                f"goal < 2 MB: {2e6 / size:.1f}x under) written in {t:.2f} s"
            )
    played_in_viewer(args.seconds)


def presets() -> Animation:
    poses = ["open hand", "fist", {"pitch": 90, "roll": 45, "x": 80}, "pointing", "pinch", "OK"]
    return Animation([0, 2, 4, 6, 8, 10], poses, 30.0)


if __name__ == "__main__":
    if len(sys.argv) > 3 and sys.argv[1] == "--client":
        hand_client(sys.argv[2], float(sys.argv[3]))
    else:
        main()
