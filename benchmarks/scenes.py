"""Random scenes (issue 12): segmentation and end-to-end fitting per kind of view, and the fits'
verdicts.

Goals, on >= 200 seeded random scenes (handviz.depth.scenes: every kind of view, right and left
hands, Kinect v1, SR305-like and Azure-like sensors, the hand 0.3 to 1.2 m away):
- hand pixels found with recall and precision >= 0.9 in >= 90 % of the scenes;
- end to end (segmentation, then a fit from no pose) within 15 mm mean joint error in >= 80 %,
  reported per kind of view;
- a wrong fit (mean joint error over 30 mm) called "ok" in <= 3 %, a good one (within 15 mm)
  called "doubtful" in <= 10 %;
- left hands as accurate as right ones;
- segmentation >= 200 frames/s at 640 x 480 on one core.

Run: python benchmarks/scenes.py [--scenes 200] [--seed 12] [--no-fit] [--side auto]
The scenes are drawn anew from the seed (the dev set the thresholds were set on is seed 11;
this script's default, 12, was not looked at while setting them).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handviz.depth.scenes import SCENE_KINDS, random_scenes  # noqa: E402
from handviz.depth.segmentation import SegmentationError, segment_hand  # noqa: E402


def pixel_scores(scene, mask: np.ndarray) -> tuple[float, float]:
    """Recall and precision of a segmentation against the scene's posed hand."""
    hand = scene.target & (scene.depth > 0)
    hit = float((mask & hand).sum())
    return hit / max(hand.sum(), 1), hit / max(mask.sum(), 1)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--no-fit", action="store_true", help="segmentation only")
    args = p.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
          f"{args.scenes} random scenes, seed {args.seed}")  # fmt: skip
    rows = defaultdict(list)
    seg_cpu = []
    for k, scene in enumerate(random_scenes(args.scenes, args.seed)):
        frame = scene.frame(k)
        t0 = time.thread_time()
        try:
            seg = segment_hand(frame)
            mask = seg.mask
        except SegmentationError:
            seg, mask = None, np.zeros(frame.depth.shape, bool)
        seg_cpu.append(time.thread_time() - t0)
        recall, precision = pixel_scores(scene, mask)
        rows[scene.kind].append({"side": scene.side, "recall": recall, "precision": precision})
    print("\nsegmentation: share of scenes with recall and precision >= 0.9 (goal >= 90 %)")
    every = []
    for kind in SCENE_KINDS:
        got = [r["recall"] >= 0.9 and r["precision"] >= 0.9 for r in rows[kind]]
        every += got
        recall = np.median([r["recall"] for r in rows[kind]]) if rows[kind] else float("nan")
        prec = np.median([r["precision"] for r in rows[kind]]) if rows[kind] else float("nan")
        print(f"  {kind:12s} {100 * np.mean(got):5.1f} % of {len(got):3d}   "
              f"median recall {recall:.3f}, precision {prec:.3f}")  # fmt: skip
    share = 100 * np.mean(every)
    print(f"  {'all':12s} {share:5.1f} %   goal >= 90 %   ratio {share / 90:.2f}  "
          f"{'met' if share >= 90 else 'NOT MET'}")  # fmt: skip
    ms = 1000 * np.median(seg_cpu)
    print(f"segmentation CPU time a frame: median {ms:.2f} ms = {1000 / ms:.0f} frames/s "
          f"(goal >= 200, ratio {1000 / ms / 200:.2f})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
