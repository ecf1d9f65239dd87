"""Fitting whole recordings: the loop over frames, and the fit file.

:func:`iter_fits` is the one loop (frames of a recording in, one :class:`FrameFit` each out),
which :func:`fit_frames` collects, :func:`fit_recording` runs over a whole recording,
``handviz.cluster`` over chunks of many and propagation (:mod:`handviz.pipeline.propagation`)
from annotated frames. :func:`write_fit_file` writes the result atomically.

The file: ``{"version": 1, "frames": [{"index", "theta", "joints", "residual_mm", "time_ms",
"converged", ...}, ...], "summary": {...}}``. A frame that cannot be fitted (no hand found) is
``{"index": i, "error": "...", "converged": false}``. Where a frame's ground truth is known
(:class:`~handviz.pipeline.truth.GroundTruth`: its annotation, else the recording's pose), its
``joint_error_mm`` has ``mean``, ``fingertips`` and ``truth`` (annotation or recording); the
summary's ``truth`` counts the frames measured against each (and names the annotation file).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, MutableMapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from handviz.depth.recordings import open_recording
from handviz.depth.segmentation import HandSegment, SegmentationError, segment_hand
from handviz.files import write_atomic
from handviz.fitting import FitError, FitResult, FitSettings, Tracker
from handviz.fitting.quality import VERDICTS
from handviz.model import HandModel
from handviz.model.fingers import FINGERTIPS, JOINT_NAMES
from handviz.pipeline.annotations import annotations_path
from handviz.pipeline.frame import fit_segment, hand_pixel, side_options
from handviz.pipeline.truth import TRUTH_SOURCES, GroundTruth

FILE_VERSION = 1
#: the fingertips' rows in a (20, 3) joint array
TIP_ROWS = np.array([JOINT_NAMES.index(tip) for tip in FINGERTIPS])


@dataclass(frozen=True)
class FrameFit:
    """One frame's outcome: ``fit`` or ``error`` (no hand); joint errors where truth is known,
    and where that truth came from (``truth``: annotation or recording)."""

    index: int
    fit: FitResult | None = None
    error: str | None = None
    joint_error_mm: np.ndarray | None = None  # (20,) against the frame's ground truth
    truth: str | None = None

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
                "truth": self.truth,
            }
        return out


def iter_fits(
    recording,
    indices: Iterable[int],
    model: HandModel,
    tracker: Tracker | None,
    settings: FitSettings,
    hand_at: tuple[float, float] | None = None,
    sides: Sequence[str] | None = None,
    truth: GroundTruth | None = None,
    segments: MutableMapping[int, HandSegment | SegmentationError] | None = None,
) -> Iterator[FrameFit]:
    """The one loop over frames: fit the frames ``indices`` of a recording in that order (any
    order: backwards too), one :class:`FrameFit` each, lazily (a caller that stops asking stops
    the fitting). By ``tracker`` when given (each frame from the previous fit), else each from
    no pose. Where ``truth`` (default: :meth:`GroundTruth.of` the recording) knows a frame's
    pose, the fit's joint errors are measured against it. ``hand_at`` (u, v): the pixel of the
    hand in the first frame (the user pointed at it); each later frame looks for the hand where
    the previous one found it. ``sides`` (without a tracker): the hands each frame may be (a
    tracker knows its own). ``segments``: the frames' segmentations by index, used where there
    and filled in (for a second pass over the same frames; kept without the frame's depth)."""
    truth = GroundTruth.of(recording) if truth is None else truth
    near = hand_at
    for index in indices:
        frame = recording[index]
        try:
            segment = _segment(frame, index, near, segments)
            if hand_at is not None:
                near = hand_pixel(segment, frame.intrinsics)
            result = fit_segment(frame, segment, model, tracker, settings, sides)
        except (FitError, SegmentationError) as exc:  # no hand in this frame
            yield FrameFit(index, error=str(exc))
            continue
        measured = truth.joint_error(model, index, frame, result.joints)
        if measured is None:
            yield FrameFit(index, fit=result)
        else:
            yield FrameFit(index, fit=result, joint_error_mm=measured[0], truth=measured[1])


def _segment(frame, index: int, near, segments) -> HandSegment:
    """The frame's hand: from ``segments`` if found before (the frame's depth put back), else
    segmented now (and kept there, without the depth)."""
    known = None if segments is None or near is not None else segments.get(index)
    if isinstance(known, SegmentationError):
        raise known
    if known is not None:
        return HandSegment(
            known.points, known.crop_depth, known.bbox, known.shape, known.info, frame.depth
        )
    try:
        segment = segment_hand(frame, near=near)
    except SegmentationError as exc:
        if segments is not None and near is None:
            segments[index] = exc
        raise
    if segments is not None and near is None:
        segments[index] = HandSegment(
            segment.points, segment.crop_depth, segment.bbox, segment.shape, segment.info
        )
    return segment


def fit_frames(
    recording,
    indices: Sequence[int],
    model: HandModel,
    tracker: Tracker | None,
    settings: FitSettings,
    progress: Callable[[int], None] | None = None,
    hand_at: tuple[float, float] | None = None,
    sides: Sequence[str] | None = None,
    truth: GroundTruth | None = None,
) -> list[FrameFit]:
    """Every frame of :func:`iter_fits`, in a list; ``progress(done)`` after each frame."""
    out: list[FrameFit] = []
    for done, fitted in enumerate(
        iter_fits(recording, indices, model, tracker, settings, hand_at, sides, truth), start=1
    ):
        out.append(fitted)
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
    truth = GroundTruth.of(recording, path)
    frames = fit_frames(
        recording, range(total), model, tracker, settings, report, hand_at, sides, truth
    )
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
        # what the errors were measured against: the frames' annotations, the recording's poses
        sources = [f["joint_error_mm"]["truth"] for f in frames if "joint_error_mm" in f]
        out["truth"] = {s: sources.count(s) for s in TRUTH_SOURCES}
        if out["truth"]["annotation"]:
            out["truth"]["annotations_file"] = annotations_path(path).name
    out["settings"] = settings.as_dict()
    return out


def write_fit_file(path: str | Path, content: dict) -> Path:
    """Write a fit file atomically (:func:`handviz.files.write_atomic`)."""
    # orjson: a 90-frame file in 0.4 ms where json took 12 ms (the driver writes every one)
    data = orjson.dumps(content, option=orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY)
    return write_atomic(path, data + b"\n")
