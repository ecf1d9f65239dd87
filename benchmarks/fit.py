"""Fitting accuracy and speed on synthetic Kinect recordings and on the real SR305 frames.

Goals (issue 5), each printed beside its figure with the ratio:
- tracking a synthetic recording: mean joint error <= 5 mm, fingertips <= 8 mm;
- tracking >= 60 frames per second on one core with 1,000 to 2,000 points a frame;
- one frame from no initial pose: within 15 mm mean joint error on >= 80 % of random poses
  inside the ranges, in under 1 s each;
- real frames: median data-to-model residual < 4 mm after calibration of the scale.

Synthetic recordings are what `handviz synth` makes (handviz.depth.synthetic.synthesize: Kinect
v1 noise, forearm, torso and wall), seeded; every frame is segmented by handviz.depth, as
`handviz fit` does. Times are CPU seconds of this process (one thread), which on a shared
machine measure one core's work better than wall time; wall time is printed beside them.
Run: python benchmarks/fit.py [--quick] [--pictures DIR]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the goals say

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402
from scipy import ndimage  # noqa: E402

from handviz import HandModel  # noqa: E402
from handviz.depth.camera import KINECT_V1  # noqa: E402
from handviz.depth.frames import DepthFrame  # noqa: E402
from handviz.depth.recordings import open_recording  # noqa: E402
from handviz.depth.segmentation import SegmentationError, segment_hand  # noqa: E402
from handviz.depth.synthetic import (  # noqa: E402
    HAND,
    KinectNoise,
    SceneRenderer,
    render_depth,
    synthesize,
)
from handviz.fitting import (  # noqa: E402
    FitError,
    FitSettings,
    SegmentedDepth,  # noqa: E402
    Tracker,
    fit_frame,
)
from handviz.model.parameters import LOWER, UPPER  # noqa: E402
from handviz.pipeline import segmented_depth  # noqa: E402
from handviz.pipeline.recording import TIP_ROWS as FINGERTIPS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SR305_DIR = REPO.parent / "shared" / "data" / "realsense-sr305-hand"
if not SR305_DIR.is_dir():  # a worktree sits one level deeper than the main checkout
    SR305_DIR = REPO.parents[1] / "shared" / "data" / "realsense-sr305-hand"


def line(name: str, value: float, unit: str, goal: str, ratio: float | None) -> None:
    r = "" if ratio is None else f"ratio {ratio:.2f}"
    print(f"{name:44s} {value:9.2f} {unit:6s} goal {goal:12s} {r}")


def timed(fn, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, (time.process_time() - cpu) * 1e3, (time.perf_counter() - wall) * 1e3


# -- tracking synthetic recordings ------------------------------------------------------------


def track_synthetic(model: HandModel, motions: list[str], n_frames: int, seed: int) -> None:
    print(f"== tracking synthetic recordings ({n_frames} frames each, Kinect noise, seed {seed})")
    settings = FitSettings()
    all_err, cpu_times, wall_times, n_points, recoveries, lost = [], [], [], [], 0, 0
    verdicts: dict[str, int] = {}
    for motion in motions:
        rec = synthesize(motion, n_frames=n_frames, seed=seed, noise=True, model=model)
        tracker = Tracker(model, settings)
        errs = []
        for k in range(n_frames):
            frame = DepthFrame(rec["depth"][k], rec["intrinsics"], index=k)
            try:
                seg = segment_hand(frame)
                depth = SegmentedDepth(seg.depth, seg.mask, frame.intrinsics)
                result, cpu, wall = timed(tracker.update, seg.points, depth)
            except (FitError, SegmentationError):
                lost += 1
                continue
            truth = model.forward_batch(rec["theta"][k][None])[0]
            errs.append(np.linalg.norm(result.joints - truth, axis=1))
            if k:  # the first frame is a global search, not tracking
                cpu_times.append(cpu)
                wall_times.append(wall)
                n_points.append(min(len(seg.points), settings.observation.frame_points))
            recoveries += result.recovered
            if k:
                verdicts[result.verdict] = verdicts.get(result.verdict, 0) + 1
        err = np.array(errs)
        all_err.append(err)
        print(
            f"  {motion:14s} mean joint error {err.mean():6.2f} mm, fingertips "
            f"{err[:, FINGERTIPS].mean():6.2f} mm, worst frame {err.mean(axis=1).max():6.1f} mm"
        )
    err = np.concatenate(all_err)
    line("tracking: mean joint error", err.mean(), "mm", "<= 5 mm", err.mean() / 5.0)
    tips = err[:, FINGERTIPS].mean()
    line("tracking: fingertip error", tips, "mm", "<= 8 mm", tips / 8.0)
    fps = 1e3 / np.median(cpu_times)
    line(
        f"tracking: frames/s, one core ({int(np.median(n_points))} points)",
        fps,
        "fps",
        ">= 60",
        fps / 60.0,
    )
    print(
        f"  (median {np.median(cpu_times):.1f} ms CPU, {np.median(wall_times):.1f} ms wall a "
        f"frame; 90th percentile {np.percentile(cpu_times, 90):.1f} ms CPU; {recoveries} "
        f"recoveries; {lost} frames without a hand; tracking verdicts {verdicts})"
    )


# -- single frames from no initial pose -------------------------------------------------------


def random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, 0.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 0.0)
    thetas = rng.uniform(lo, hi, size=(n, 21))
    thetas[:, :3] = rng.uniform([-80, -120, -750], [80, 20, -550], size=(n, 3))
    return thetas


def single_frames(model: HandModel, n: int, seed: int) -> None:
    print(f"== one frame from no initial pose ({n} random poses inside the ranges, seed {seed})")
    noise = KinectNoise(torso=False)
    renderer = SceneRenderer(model, KINECT_V1, noise)
    rng = np.random.default_rng([seed, 2])
    errors = {"segmented": [], "exact mask": []}
    cpu_times, wall_times, seg_times, no_hand = [], [], [], 0
    for k, theta in enumerate(random_poses(n, seed)):
        depth_mm, labels = renderer.render(theta, None, rng, labels=True)
        frame = DepthFrame(depth_mm, KINECT_V1, index=k)
        truth = model.forward_batch(theta[None])[0]
        # end to end: handviz.depth's segmentation, then the fit
        try:
            seg = segment_hand(frame)
            depth = segmented_depth(seg, KINECT_V1)  # as `handviz fit` passes it
            result, cpu, wall = timed(fit_frame, seg.points, model, depth=depth)
            errors["segmented"].append(np.linalg.norm(result.joints - truth, axis=1).mean())
            seg_times.append(cpu)
        except (FitError, SegmentationError):
            no_hand += 1
            errors["segmented"].append(np.inf)
        # the fit alone: the renderer's own hand pixels as the mask
        mask = (labels == HAND) & (depth_mm > 0)
        points = frame.points(mask)
        try:
            result, cpu, wall = timed(
                fit_frame, points, model, depth=SegmentedDepth(depth_mm, mask, KINECT_V1)
            )
        except FitError:  # the hand wholly hidden (e.g. behind the forearm)
            errors["exact mask"].append(np.inf)
            continue
        errors["exact mask"].append(np.linalg.norm(result.joints - truth, axis=1).mean())
        cpu_times.append(cpu)
        wall_times.append(wall)
    for name, errs in errors.items():
        share = float(np.mean(np.array(errs) <= 15.0))
        line(f"one frame ({name}): share within 15 mm", 100 * share, "%", ">= 80 %", share / 0.8)
    med = float(np.median(cpu_times))
    line("one frame (exact mask): median time", med, "ms", "< 1000 ms", med / 1e3)
    seg_med = float(np.median(seg_times))
    line("one frame (segmented): median time", seg_med, "ms", "< 1000 ms", seg_med / 1e3)
    times = np.array(cpu_times + seg_times)
    print(
        f"  ({100 * (times < 1000.0).mean():.0f} % of all {len(times)} fits under 1 s CPU,"
        f" slowest {times.max():.0f} ms;"
        f" median wall {np.median(wall_times):.0f} ms; median error (exact mask)"
        f" {np.median(errors['exact mask']):.1f} mm; segmentation found no hand in {no_hand}"
        " frames, counted as misses)"
    )


# -- the real SR305 frames --------------------------------------------------------------------


def overlay(depth: np.ndarray, mask: np.ndarray, model: HandModel, theta, intr, path: Path):
    """Grey depth; data not explained (blue), model on data (green), model off data (red)."""
    model_mask = render_depth(model, theta, intr) > 0
    valid = depth > 0
    grey = np.zeros(depth.shape, np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        grey = np.where(valid, 255 - np.clip((depth - lo) / max(hi - lo, 1) * 200, 0, 200), 0)
    img = np.repeat(grey.astype(np.uint8)[..., None], 3, axis=2)
    img[mask] = (70, 90, 230)
    img[model_mask & mask] = (70, 200, 90)
    img[model_mask & ~mask] = (230, 60, 60)
    img[model_mask ^ ndimage.binary_erosion(model_mask)] = (255, 240, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path)


def real_frames(model: HandModel, pictures: Path | None) -> None:
    if not SR305_DIR.is_dir():
        print(f"== real SR305 frames: not found at {SR305_DIR}, skipped")
        return
    print("== real SR305 frames (scale calibrated on each sequence's first frame, then tracked)")
    medians, means, scales, lost = [], [], [], 0
    for seq in sorted(p for p in SR305_DIR.iterdir() if p.is_dir()):
        rec = open_recording(seq, sensor="sr305")
        tracker = Tracker(model, calibrate=True)
        for k in range(len(rec)):
            frame = rec[k]
            try:
                seg = segment_hand(frame)
                result = tracker.update(
                    seg.points, SegmentedDepth(seg.depth, seg.mask, frame.intrinsics)
                )
            except (FitError, SegmentationError) as exc:
                lost += 1
                print(f"  {seq.name} frame {k}: {exc}")
                continue
            medians.append(result.residual_median_mm)
            means.append(result.residual_mean_mm)
            if pictures is not None and k in (0, len(rec) // 2):
                out = pictures / f"fit-sr305-{seq.name}-{k}.png"
                overlay(frame.depth, seg.mask, tracker.model, result.theta, frame.intrinsics, out)
        scales.append(tracker.model.geometry.scale)
        print(
            f"  {seq.name}: {len(rec)} frames, scale {tracker.model.geometry.scale:.3f}, "
            f"{tracker.recoveries} recoveries"
        )
    med = float(np.median(medians))
    line("real: median data-to-model residual", med, "mm", "< 4 mm", med / 4.0)
    print(
        f"  (per-frame medians {np.min(medians):.2f} to {np.max(medians):.2f} mm; mean residual"
        f" {np.mean(means):.2f} mm; {lost} frames not fitted"
        + (f"; overlays in {pictures}" if pictures else "")
        + ")"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames and poses")
    parser.add_argument("--only-real", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--pictures", type=Path, default=Path("/tmp/handviz-fit"))
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    model = HandModel()
    motions = ["open_to_fist", "pointing", "wrist_rotation"]
    n_frames, n_poses = (30, 10) if args.quick else (90, 50)
    if args.only_real:
        real_frames(model, args.pictures)
        return
    track_synthetic(model, motions[:1] if args.quick else motions, n_frames, seed=0)
    single_frames(model, n_poses, seed=0)
    real_frames(model, args.pictures)


if __name__ == "__main__":
    main()
