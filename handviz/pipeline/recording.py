"""Fitting whole recordings: the loop over frames, and the fit file.

:func:`fit_frames` is the one loop (frames of a recording in, one :class:`FrameFit` each out),
which :func:`fit_recording` runs over a whole recording and ``handviz.cluster`` over chunks of
many. :func:`write_fit_file` writes the result atomically.

The file: ``{"version": 1, "frames": [{"index", "theta", "joints", "residual_mm", "time_ms",
"converged", ...}, ...], "summary": {...}}``. A frame that cannot be fitted (no hand found) is
``{"index": i, "error": "...", "converged": false}``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from handviz.depth.recordings import open_recording
from handviz.depth.segmentation import SegmentationError, segment_hand
from handviz.files import write_atomic
from handviz.fitting import FitError, FitResult, FitSettings, Tracker
from handviz.fitting.quality import VERDICTS
from handviz.model import HandModel
from handviz.model.fingers import FINGERTIPS, JOINT_NAMES
from handviz.pipeline.frame import fit_segment, hand_pixel, side_options

FILE_VERSION = 1
#: the fingertips' rows in a (20, 3) joint array
TIP_ROWS = np.array([JOINT_NAMES.index(tip) for tip in FINGERTIPS])


@dataclass(frozen=True)
class FrameFit:
    """One frame's outcome: ``fit`` or ``error`` (no hand); joint errors where truth is known."""

    index: int
    fit: FitResult | None = None
    error: str | None = None
    joint_error_mm: np.ndarray | None = None  # (20,) against the recording's ground truth

    def entry(self) -> dict:
        """The frame's object in the fit file."""
        if self.fit is None:
            return {"index": self.index, "error": self.error, "converged": False}
        out = self.fit.to_json(self.index)
        if self.joint_error_mm is not None:
            err = self.joint_error_mm
            out["joint_error_mm"] = {
                "mean": round(float(err.mean()), 3),
                "fingertips": round(float(err[TIP_ROWS].mean()), 3),
            }
        return out


def ground_truth(recording, frame, index: int) -> np.ndarray | None:
    """The recording's ground-truth pose of a frame, or None."""
    theta = getattr(frame, "theta", None)
    if theta is None:
        all_theta = getattr(recording, "theta", None)
        if all_theta is not None and len(all_theta) > index:
            theta = all_theta[index]
    return None if theta is None else np.asarray(theta, dtype=float)


def truth_side(recording, index: int) -> str:
    """The side of a recording's ground truth at a frame: its meta says (``side``, or each
    frame's in ``frames``), else right."""
    meta = getattr(recording, "meta", None) or {}
    frames = meta.get("frames")
    if isinstance(frames, list) and index < len(frames) and isinstance(frames[index], dict):
        return str(frames[index].get("side", meta.get("side", "right")))
    return str(meta.get("side", "right"))


def fit_frames(
    recording,
    indices: Sequence[int],
    model: HandModel,
    tracker: Tracker | None,
    settings: FitSettings,
    progress: Callable[[int], None] | None = None,
    hand_at: tuple[float, float] | None = None,
    sides: Sequence[str] | None = None,
) -> list[FrameFit]:
    """Fit the frames ``indices`` of a recording in order: by ``tracker`` when given (each
    frame from the previous fit), else each from no pose. ``progress(done)`` after each frame.
    Where the recording has ground truth, each fit's joint errors are measured against it.
    ``hand_at`` (u, v): the pixel of the hand in the first frame (the user pointed at it);
    each later frame looks for the hand where the previous one found it. ``sides`` (without a
    tracker): the hands each frame may be (a tracker knows its own)."""
    out: list[FrameFit] = []
    near = hand_at
    for done, index in enumerate(indices, start=1):
        frame = recording[index]
        try:
            segment = segment_hand(frame, near=near)
            if hand_at is not None:
                near = hand_pixel(segment, frame.intrinsics)
            result = fit_segment(frame, segment, model, tracker, settings, sides)
        except (FitError, SegmentationError) as exc:  # no hand in this frame
            out.append(FrameFit(index, error=str(exc)))
        else:
            truth = ground_truth(recording, frame, index)
            err = None
            if truth is not None:
                hand = model.with_side(truth_side(recording, index))
                err = np.linalg.norm(result.joints - hand.forward_batch(truth[None])[0], axis=1)
            out.append(FrameFit(index, fit=result, joint_error_mm=err))
        if progress is not None:
            progress(done)
    return out


def fit_recording(
    path: str | Path,
    *,
    track: bool = True,
    settings: FitSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
    calibrate: bool = False,
    model: HandModel | None = None,
    max_frames: int | None = None,
    sensor: str | None = None,
    hand_at: tuple[float, float] | None = None,
    side: str = "auto",
) -> dict:
    """Fit every frame of a recording; returns the content of its fit file.

    ``track``: each frame starts from the previous fit (with failure detection and recovery);
    otherwise every frame is searched on its own, from no initial pose. ``calibrate``: calibrate
    the hand's scale on the first frame. ``progress(done, total)`` is called after each frame.
    ``sensor`` names the camera of an image folder without ``intrinsics.json`` (e.g. "sr305").
    ``hand_at`` (u, v): where the hand is in the first frame (see :func:`fit_frames`). ``side``:
    right, left, or auto (both tried where a fit starts from no pose, the more trusted kept).
    """
    settings = settings or FitSettings()
    model, sides = side_options(model or HandModel(), side)
    recording = open_recording(path, sensor=sensor)
    total = len(recording) if max_frames is None else min(len(recording), max_frames)
    tracker = Tracker(model, settings, calibrate=calibrate, sides=sides) if track else None
    started = time.perf_counter()
    report = None if progress is None else (lambda done: progress(done, total))
    frames = fit_frames(recording, range(total), model, tracker, settings, report, hand_at, sides)
    return file_content(path, frames, track, calibrate, settings, started)


def file_content(
    path: str | Path,
    frames: list[FrameFit],
    track: bool,
    calibrate: bool,
    settings: FitSettings,
    started: float,
) -> dict:
    """The fit file's content of a recording's frames (``started``: its perf_counter start)."""
    entries = [f.entry() for f in frames]
    fits = [f.fit for f in frames if f.fit is not None]
    errors = [f.joint_error_mm for f in frames if f.joint_error_mm is not None]
    summary = summarize(path, entries, fits, errors, track, calibrate, settings, started)
    return {"version": FILE_VERSION, "frames": entries, "summary": summary}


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
        # how far to trust the fits: each frame's quality verdict (handviz.fitting.quality)
        "verdicts": {v: sum(r.verdict == v for r in results) for v in VERDICTS},
        "sides": {s: sum(r.side == s for r in results) for s in ("right", "left")},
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
            "fingertips": round(float(err[:, TIP_ROWS].mean()), 3),
        }
    out["settings"] = settings.as_dict()
    return out


def write_fit_file(path: str | Path, content: dict) -> Path:
    """Write a fit file atomically (:func:`handviz.files.write_atomic`)."""
    # orjson: a 90-frame file in 0.4 ms where json took 12 ms (the driver writes every one)
    data = orjson.dumps(content, option=orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY)
    return write_atomic(path, data + b"\n")
