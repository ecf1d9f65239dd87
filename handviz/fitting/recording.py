"""Fitting whole recordings: the task function behind `handviz fit`, and the fit file.

:func:`fit_recording` is the one unit of work (one recording in, the file's content out), so a
process pool here, or a cluster engine later, only has to map it over recordings.
:func:`write_fit_file` writes the result atomically.

The file: ``{"frames": [{"index", "theta", "joints", "residual_mm", "time_ms", "converged",
...}, ...], "summary": {...}}``. A frame that cannot be fitted (no hand found) is
``{"index": i, "error": "...", "converged": false}``.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from handviz.fitting.frame import fit_frame
from handviz.fitting.results import FitError, FitResult
from handviz.fitting.settings import FitSettings
from handviz.fitting.tracker import Tracker
from handviz.model import HandModel
from handviz.model.geometry import JOINT_NAMES

FILE_VERSION = 1
FINGERTIPS = np.array([JOINT_NAMES.index(f"{f}_tip") for f in "TIMRL"])

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class SegmentedDepth:
    """The segmented depth image the model-to-data term reads: depth, hand mask, intrinsics;
    optionally the forearm's direction the segmentation found (``arm_axis``, world, towards
    the fingers), which a fit from no pose starts from, and the whole frame's depth
    (``scene``), which tells free space from a surface the segmentation left out."""

    depth: np.ndarray
    mask: np.ndarray
    intrinsics: object
    arm_axis: np.ndarray | None = None
    scene: np.ndarray | None = None

    @classmethod
    def of(cls, segment, intrinsics: object) -> SegmentedDepth:
        """From a handviz.depth HandSegment; the arm axis only where the segmentation cut at a
        wrist (it saw a forearm)."""
        axis = segment.info.get("axis") if segment.info.get("wrist") is not None else None
        return cls(
            segment.depth,
            segment.mask,
            intrinsics,
            None if axis is None else np.asarray(axis, dtype=float),
            getattr(segment, "scene", None),
        )


def fit_depth_frame(
    frame, model: HandModel, tracker: Tracker | None, settings: FitSettings | None = None
) -> FitResult:
    """Segment one depth frame and fit it: by the tracker when tracking, else from no pose.

    Raises FitError or SegmentationError when the frame holds no hand to fit.
    """
    from handviz.depth.segmentation import segment_hand

    segment = segment_hand(frame)
    depth = SegmentedDepth.of(segment, frame.intrinsics)
    if tracker is not None:
        return tracker.update(segment.points, depth)
    return fit_frame(segment.points, model, depth=depth, settings=settings)


def ground_truth(recording, frame, index: int) -> np.ndarray | None:
    """The recording's ground-truth pose of a frame, or None."""
    theta = getattr(frame, "theta", None)
    if theta is None:
        all_theta = getattr(recording, "theta", None)
        if all_theta is not None and len(all_theta) > index:
            theta = all_theta[index]
    return None if theta is None else np.asarray(theta, dtype=float)


def fit_recording(
    path: str | Path,
    *,
    track: bool = True,
    settings: FitSettings | None = None,
    progress: Progress | None = None,
    calibrate: bool = False,
    model: HandModel | None = None,
    max_frames: int | None = None,
    sensor: str | None = None,
) -> dict:
    """Fit every frame of a recording; returns the content of its fit file.

    ``track``: each frame starts from the previous fit (with failure detection and recovery);
    otherwise every frame is searched on its own, from no initial pose. ``calibrate``: calibrate
    the hand's scale on the first frame. ``progress(done, total)`` is called after each frame.
    ``sensor`` names the camera of an image folder without ``intrinsics.json`` (e.g. "sr305").
    """
    from handviz.depth.recordings import open_recording
    from handviz.depth.segmentation import SegmentationError

    settings = settings or FitSettings()
    model = model or HandModel()
    recording = open_recording(path, sensor=sensor)
    total = len(recording) if max_frames is None else min(len(recording), max_frames)
    tracker = Tracker(model, settings, calibrate=calibrate) if track else None
    started = time.perf_counter()
    frames: list[dict] = []
    results: list[FitResult] = []
    errors: list[np.ndarray] = []
    for index in range(total):
        frame = recording[index]
        try:
            result = fit_depth_frame(frame, model, tracker, settings)
        except (FitError, SegmentationError) as exc:  # no hand in this frame
            frames.append({"index": index, "error": str(exc), "converged": False})
        else:
            entry = result.to_json(index)
            truth = ground_truth(recording, frame, index)
            if truth is not None:
                err = np.linalg.norm(result.joints - model.forward_batch(truth[None])[0], axis=1)
                entry["joint_error_mm"] = {
                    "mean": round(float(err.mean()), 3),
                    "fingertips": round(float(err[FINGERTIPS].mean()), 3),
                }
                errors.append(err)
            frames.append(entry)
            results.append(result)
        if progress is not None:
            progress(index + 1, total)
    summary = summarize(path, frames, results, errors, track, calibrate, settings, started)
    return {"version": FILE_VERSION, "frames": frames, "summary": summary}


def summarize(path, frames, results, errors, track, calibrate, settings, started) -> dict:
    fitted = len(results)
    out: dict = {
        "recording": str(path),
        "mode": "track" if track else "per-frame",
        "calibrated": bool(calibrate),
        "frames": len(frames),
        "fitted": fitted,
        "failed": len(frames) - fitted,
        "converged": sum(r.converged for r in results),
        "recovered": sum(r.recovered for r in results),
        "wall_time_s": round(time.perf_counter() - started, 3),
    }
    if fitted:
        times = np.array([r.time_ms for r in results])
        out.update(
            scale=round(float(results[-1].scale), 4),
            residual_mm={
                "mean": round(float(np.mean([r.residual_mean_mm for r in results])), 3),
                "median": round(float(np.median([r.residual_median_mm for r in results])), 3),
            },
            time_ms={
                "mean": round(float(times.mean()), 2),
                "median": round(float(np.median(times)), 2),
            },
        )
    if errors:
        err = np.array(errors)
        out["joint_error_mm"] = {
            "mean": round(float(err.mean()), 3),
            "fingertips": round(float(err[:, FINGERTIPS].mean()), 3),
        }
    out["settings"] = settings.as_dict()
    return out


def write_fit_file(path: str | Path, content: dict) -> Path:
    """Write a fit file atomically: a temporary file in the same folder, then a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # orjson: a 90-frame file in 0.4 ms where json took 12 ms (the driver writes every one)
        data = orjson.dumps(content, option=orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.write(b"\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
