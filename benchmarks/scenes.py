"""Random scenes (issue 12): segmentation and end-to-end fitting per kind of view, and the fits'
verdicts.

Goals, on >= 200 seeded random scenes (handviz.depth.scenes: every kind of view, right and left
hands, Kinect v1, SR305-like and Azure-like sensors, the hand 0.3 to 1.2 m away):
- hand pixels found with recall and precision >= 0.9 in >= 90 % of the scenes;
- end to end (segmentation, then a fit from no pose with both sides tried, as
  ``handviz fit --no-track --side auto`` does) within 15 mm mean joint error in >= 80 %,
  reported per kind of view;
- a wrong fit (mean joint error over 30 mm) called "ok" in <= 3 % of the frames, a good one
  (within 15 mm) called "doubtful" (or "failed") in <= 10 % of the good fits;
- left hands as accurate as right ones;
- segmentation >= 200 frames/s at 640 x 480 on one core (CPU time of the thread).

Run: python benchmarks/scenes.py [--scenes 200] [--seed 12] [--no-fit] [--calibrate]
The quality thresholds (handviz.fitting.quality.QualitySettings) were set on seeds 11, 13 and 14
(``--seed 11 --calibrate`` searches thresholds meeting both verdict goals on one seed); the
default seed, 12, was not looked at while setting them.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handviz import HandModel  # noqa: E402
from handviz.depth.scenes import SCENE_KINDS, random_scenes  # noqa: E402
from handviz.depth.segmentation import SegmentationError, segment_hand  # noqa: E402
from handviz.fitting import FitError, FitSettings, fit_frame  # noqa: E402
from handviz.fitting.quality import QualitySettings, judge  # noqa: E402
from handviz.pipeline import segmented_depth  # noqa: E402


def pixel_scores(scene, mask: np.ndarray) -> tuple[float, float]:
    """Recall and precision of a segmentation against the scene's posed hand."""
    hand = scene.target & (scene.depth > 0)
    hit = float((mask & hand).sum())
    return hit / max(hand.sum(), 1), hit / max(mask.sum(), 1)


def _line(name: str, value: float, goal: str, met: bool, ratio: float) -> str:
    return f"  {name:44s} {value:7.1f} %   goal {goal:8s} ratio {ratio:4.2f}  " + (
        "met" if met else "NOT MET"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--no-fit", action="store_true", help="segmentation only")
    p.add_argument("--calibrate", action="store_true", help="search the verdict's thresholds")
    args = p.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
          f"{args.scenes} random scenes, seed {args.seed}")  # fmt: skip
    rows = []
    seg_cpu, fit_cpu = [], []
    settings = FitSettings()
    model = HandModel()
    for k, scene in enumerate(random_scenes(args.scenes, args.seed)):
        frame = scene.frame(k)
        t0 = time.thread_time()
        try:
            seg = segment_hand(frame)
        except SegmentationError:
            seg = None
        seg_cpu.append(time.thread_time() - t0)
        mask = seg.mask if seg is not None else np.zeros(frame.depth.shape, bool)
        recall, precision = pixel_scores(scene, mask)
        row = {"kind": scene.kind, "side": scene.side, "recall": recall, "precision": precision}
        if not args.no_fit and seg is not None:
            t0 = time.thread_time()
            try:
                fit = fit_frame(
                    seg.points,
                    model,
                    depth=segmented_depth(seg, frame.intrinsics),
                    settings=settings,
                    sides=("right", "left"),
                )
            except FitError:
                fit = None
            fit_cpu.append(time.thread_time() - t0)
            if fit is not None:
                truth = scene.model().forward(scene.theta).joint_array
                row["error"] = float(np.linalg.norm(fit.joints - truth, axis=1).mean())
                row["fitted_side"] = fit.side
                row["quality"] = fit.quality
        rows.append(row)

    print("\nsegmentation: share of scenes with recall and precision >= 0.9")
    for kind in SCENE_KINDS:
        mine = [r for r in rows if r["kind"] == kind]
        got = [r["recall"] >= 0.9 and r["precision"] >= 0.9 for r in mine]
        rec = np.median([r["recall"] for r in mine]) if mine else float("nan")
        prec = np.median([r["precision"] for r in mine]) if mine else float("nan")
        print(f"  {kind:12s} {100 * np.mean(got):5.1f} % of {len(got):3d}   "
              f"median recall {rec:.3f}, precision {prec:.3f}")  # fmt: skip
    share = 100 * np.mean([r["recall"] >= 0.9 and r["precision"] >= 0.9 for r in rows])
    print(_line("all scenes", share, ">= 90 %", share >= 90, share / 90))
    ms = 1000 * np.median(seg_cpu)
    print(f"  segmentation CPU time a frame: median {ms:.2f} ms = {1000 / ms:.0f} frames/s "
          f"(goal >= 200, ratio {1000 / ms / 200:.2f})")  # fmt: skip
    if args.no_fit:
        return 0

    print("\nend to end (segment, fit from no pose with both sides): mean joint error")

    def err(r):  # a frame without a hand found or fitted counts as a miss
        return r.get("error", np.inf)

    for kind in SCENE_KINDS:
        mine = [err(r) for r in rows if r["kind"] == kind]
        good = 100 * np.mean([e <= 15 for e in mine])
        met = "met" if good >= 80 else "NOT MET"
        print(f"  {kind:12s} {good:5.1f} % within 15 mm of {len(mine):3d}   "
              f"median {np.median(mine):6.1f} mm   {met} (>= 80 %)")  # fmt: skip
    good = 100 * np.mean([err(r) <= 15 for r in rows])
    print(_line("all scenes within 15 mm", good, ">= 80 %", good >= 80, good / 80))
    for side in ("right", "left"):
        mine = [err(r) for r in rows if r["side"] == side]
        right_side = np.mean([r.get("fitted_side") == side for r in rows if r["side"] == side])
        print(f"  {side:5s} hands: {100 * np.mean([e <= 15 for e in mine]):5.1f} % within "
              f"15 mm, median {np.median(mine):5.1f} mm, fitted as a {side} hand in "
              f"{100 * right_side:.0f} % ({len(mine)} scenes)")  # fmt: skip
    print(f"  fit CPU time (both sides): median {1000 * np.median(fit_cpu):.0f} ms")
    fitted = [r for r in rows if "quality" in r]
    _verdicts(fitted, QualitySettings(), "the verdicts", len(rows))
    if args.calibrate:
        _calibrate(fitted, len(rows))
    return 0


def _rates(rows, verdicts, n_frames: int) -> tuple[float, float]:
    """The share of all frames whose fit is wrong (> 30 mm) and called ok, and the share of the
    good fits (<= 15 mm) called doubtful or failed."""
    wrong = [v for r, v in zip(rows, verdicts, strict=True) if r["error"] > 30]
    good = [v for r, v in zip(rows, verdicts, strict=True) if r["error"] <= 15]
    wrong_ok = 100 * sum(v == "ok" for v in wrong) / max(n_frames, 1)
    good_not = 100 * np.mean([v != "ok" for v in good]) if good else 0.0
    return wrong_ok, good_not


def _verdicts(rows, settings: QualitySettings, title: str, n_frames: int) -> None:
    verdicts = [_judge(r["quality"], settings) for r in rows]
    wrong_ok, good_not = _rates(rows, verdicts, n_frames)
    n_wrong = sum(r["error"] > 30 for r in rows)
    n_good = sum(r["error"] <= 15 for r in rows)
    n_wrong_ok = sum(r["error"] > 30 and v == "ok" for r, v in zip(rows, verdicts, strict=True))
    print(f"\n{title} ({n_good} fits within 15 mm, {n_wrong} over 30 mm, of which "
          f"{n_wrong_ok} called ok; {n_frames} frames):")  # fmt: skip
    print(_line("frames with a wrong fit (> 30 mm) called ok", wrong_ok, "<= 3 %",
                wrong_ok <= 3, wrong_ok / 3))  # fmt: skip
    print(_line("good fits (<= 15 mm) called doubtful/failed", good_not, "<= 10 %",
                good_not <= 10, good_not / 10))  # fmt: skip
    counts = {v: sum(x == v for x in verdicts) for v in ("ok", "doubtful", "failed")}
    print(f"  verdicts: {counts}")


def _judge(q, s: QualitySettings) -> str:
    return judge(q, s)[0]


def _calibrate(rows, n_frames: int) -> None:
    """The thresholds meeting both verdict goals that call the fewest good fits doubtful."""
    base = QualitySettings()
    grid = {
        "min_model_on_data": [0.7, 0.75, 0.8, 0.85, 0.9],
        "min_data_on_model": [0.6, 0.7, 0.8, 0.85, 0.9],
        "max_free_space": [0.1, 0.15, 0.2, 0.3],
        "max_past_tips": [0.3, 0.5, 0.7],
        "min_explained": [0.7, 0.8, 0.9],
        "side_margin": [0.7, 0.75, 0.8],
    }
    names = list(grid)
    best = None
    for values in itertools.product(*(grid[n] for n in names)):
        s = replace(base, **dict(zip(names, values, strict=True)))
        wrong_ok, good_not = _rates(rows, [_judge(r["quality"], s) for r in rows], n_frames)
        key = (wrong_ok > 3, good_not + wrong_ok)
        if best is None or key < best[0]:
            best = (key, s, wrong_ok, good_not)
    _, s, wrong_ok, good_not = best
    chosen = {f.name: getattr(s, f.name) for f in fields(s) if f.name in grid}
    print(f"\ncalibrated thresholds: {chosen}: wrong called ok {wrong_ok:.1f} %, "
          f"good called doubtful {good_not:.1f} %")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
