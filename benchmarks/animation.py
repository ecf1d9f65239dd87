"""Keyframe animations: sampling speed, the nearest-orientation search, and the 10 s GLB.

Goals (issue 14): the GLB of a 10 s animation under 2 MB. Also printed: how fast a 10 s
animation samples at 30 fps (with random keys, about a fifth of the slerped palm orientations
are outside the ranges and take the nearest-orientation search), the search's cost per
rotation, and the time to write the GLB.
Run: python benchmarks/animation.py
"""

from __future__ import annotations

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


def best_of(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def random_animation(seed: int) -> Animation:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -150.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 150.0)
    return Animation(np.linspace(0, 10, 11), rng.uniform(lo, hi, (11, 21)), fps=30)


def main() -> None:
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


def presets() -> Animation:
    poses = ["open hand", "fist", {"pitch": 90, "roll": 45, "x": 80}, "pointing", "pinch", "OK"]
    return Animation([0, 2, 4, 6, 8, 10], poses, 30.0)


if __name__ == "__main__":
    main()
