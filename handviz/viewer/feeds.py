"""What the viewer plays: recordings and live sources as feeds, and their frames prepared.

Two kinds of feed: a recording (seekable: len, [i], fps, optional ground-truth theta) and a
live source (frames as they come). A frame is prepared for the scene by cutting the hand out
(segmentation) and thinning the points to draw; what a fit needs of it (every hand point and
the segmented depth image) is made from the same cut when a fit asks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handviz.depth.segmentation import HandSegment
from handviz.fitting.observation import SegmentedDepth
from handviz.pipeline import segmented_depth
from handviz.pipeline.truth import recording_side
from handviz.resources import resource_dir

DEFAULT_MAX_POINTS = 20_000
DEMO_DIR = resource_dir("demo_data")  # the checkout's, or a wheel's copy


def demo_recordings(folder: Path = DEMO_DIR) -> list[Path]:
    """The bundled demo recordings (``demo_data/*.npz``), sorted by name."""
    return sorted(folder.glob("*.npz")) if folder.is_dir() else []


@dataclass(frozen=True)
class Prepared:
    """A frame's points ready to draw, and the hand cut out of it.

    ``hand`` is None when the whole frame is shown (no segmentation asked, or none found:
    ``note`` says why). Its ``scene`` is left out, so a prepared frame can be kept for the
    next loop of a recording without keeping the frame's depth image.
    """

    points: np.ndarray  # (N, 3) world mm, drawn
    hand: HandSegment | None = None
    note: str = ""  # e.g. why no hand was found

    @property
    def nbytes(self) -> int:
        if self.hand is None:
            return self.points.nbytes
        return self.points.nbytes + self.hand.points.nbytes + self.hand.crop_depth.nbytes


@dataclass(frozen=True)
class ViewFrame:
    """One frame as the viewer shows it."""

    index: int
    time_s: float
    points: np.ndarray  # (N, 3) world mm: what is drawn
    raw: Any  # the source's frame object (a DepthFrame, or an (N, 3) array)
    theta_truth: np.ndarray | None  # ground truth of this frame, if the feed has it
    hand: HandSegment | None = None  # the hand cut out of it (None: the whole frame is shown)
    note: str = ""
    truth_side: str = "right"  # the side of the hand the ground truth is of

    @property
    def no_hand(self) -> bool:
        """Segmentation was asked for and found no hand: nothing to fit."""
        return self.hand is None and bool(self.note)

    def fit_input(self) -> tuple[np.ndarray, SegmentedDepth | None]:
        """What a fit gets, as ``handviz fit`` gives it: every point of the hand and the
        segmented depth image (the whole frame's points when it is shown whole)."""
        if self.hand is None:
            return (np.zeros((0, 3)) if self.no_hand else all_points(self.raw)), None
        hand = self.hand
        scene = getattr(self.raw, "depth", None)
        whole = HandSegment(hand.points, hand.crop_depth, hand.bbox, hand.shape, hand.info, scene)
        return hand.points, segmented_depth(whole, self.raw.intrinsics)


class RecordingFeed:
    """A seekable recording: ``len(rec)``, ``rec[i]``, ``rec.fps``, optional ``rec.theta``."""

    live = False

    def __init__(self, recording: Any, name: str, path: Path | None = None):
        self.recording = recording
        self.name = name
        self.path = path  # where it was opened from (its annotations are kept by it)
        self.n_frames = len(recording)
        self.fps = float(getattr(recording, "fps", 30.0) or 30.0)
        theta = getattr(recording, "theta", None)
        self.theta = None if theta is None else np.asarray(theta, dtype=float)
        self.intrinsics = getattr(recording, "intrinsics", None)

    def frame(self, i: int) -> Any:
        return self.recording[i]

    def truth(self, i: int) -> np.ndarray | None:
        return None if self.theta is None else self.theta[i]

    def truth_side(self, i: int) -> str:
        """The side of frame ``i``'s hand, as the recording's meta says (right if it does not:
        its ``side``, or each frame's in ``frames``)."""
        return recording_side(self.recording, i)

    def close(self) -> None:
        close = getattr(self.recording, "close", None)
        if callable(close):
            close()


def _reader(source: Any) -> Callable[[], Any]:
    """The call that returns a live source's next frame (blocking)."""
    for name in ("read", "next_frame", "get_frame"):
        fn = getattr(source, name, None)
        if callable(fn):
            return fn
    iterator = iter(source)
    return lambda: next(iterator)


class LiveFeed:
    """A live source: frames as they come; ends on StopIteration, fails on any other error."""

    live = True

    def __init__(self, source: Any, name: str):
        self.source = source
        self.name = name
        self.n_frames = 0
        self.fps = float(getattr(source, "fps", 30.0) or 30.0)
        self.intrinsics = getattr(source, "intrinsics", None)
        self._read = _reader(source)
        self._count = 0
        self._t0: float | None = None

    def truth_side(self, i: int) -> str:
        """A live source's hands are not known to be left: right."""
        return "right"

    def read(self) -> tuple[int, float, Any]:
        try:
            raw = self._read()
        except StopIteration:
            # handviz.depth's sources end a failed stream with StopIteration and keep the reason
            error = getattr(self.source, "error", None)
            if error is not None:
                raise error from None
            raise
        if raw is None:
            raise StopIteration
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        index = int(getattr(raw, "index", self._count))
        self._count += 1
        return index, float(getattr(raw, "timestamp", now - self._t0)), raw

    def close(self) -> None:
        for name in ("close", "stop"):
            fn = getattr(self.source, name, None)
            if callable(fn):
                fn()
                return


Feed = RecordingFeed | LiveFeed


def intrinsics_size(intr: Any) -> tuple[int, int, float] | None:
    """(width, height, fy) of an intrinsics object, whatever it names them; None if unknown."""
    if intr is None:
        return None
    if isinstance(intr, np.ndarray | list | tuple) and len(intr) >= 4:
        fx, fy, cx, cy = (float(v) for v in intr[:4])
        return int(round(2 * cx)), int(round(2 * cy)), fy
    fy = getattr(intr, "fy", None)
    if fy is None:
        return None
    w = getattr(intr, "width", None)
    h = getattr(intr, "height", None)
    size = getattr(intr, "size", None)
    if (w is None or h is None) and size is not None and len(size) == 2:
        w, h = size
    if w is None or h is None:
        w, h = 2 * float(intr.cx), 2 * float(intr.cy)
    return int(w), int(h), float(fy)


def thin(points: np.ndarray, max_points: int) -> np.ndarray:
    """Every k-th point, at most ``max_points`` (0: all): a still scene does not flicker."""
    if max_points > 0 and len(points) > max_points:
        points = points[:: int(np.ceil(len(points) / max_points))]
    return points


def all_points(raw: Any) -> np.ndarray:
    """Every world point (mm) of a frame: a DepthFrame's back-projection, or an array."""
    if isinstance(raw, np.ndarray):
        return raw.reshape(-1, 3)
    pts = raw.points
    return np.asarray(pts() if callable(pts) else pts).reshape(-1, 3)


def prepare_frame(
    raw: Any,
    segment_hand: Callable[..., HandSegment],
    hand_only: bool,
    max_points: int,
    near: tuple[float, float] | None = None,
) -> Prepared:
    """Cut the hand out where asked (a depth frame), and thin the points for drawing.

    ``near`` (u, v): the pixel where the user said the hand is; the hand there is cut out
    (``segment_hand(raw, near=near)``), whatever ``hand_only`` says.
    """
    if (hand_only or near is not None) and hasattr(raw, "depth"):
        try:
            seg = segment_hand(raw) if near is None else segment_hand(raw, near=near)
        except Exception as exc:  # no hand in this frame: show it whole, say why
            where = "found" if near is None else f"at the point ({near[0]:.0f}, {near[1]:.0f})"
            return Prepared(thin(all_points(raw), max_points), None, f"no hand {where}: {exc}")
        hand = HandSegment(seg.points, seg.crop_depth, seg.bbox, seg.shape, seg.info)
        return Prepared(thin(hand.points, max_points), hand)
    return Prepared(thin(all_points(raw), max_points))


def frame_points(raw, segment_hand, hand_only: bool, max_points: int) -> np.ndarray:
    """The drawn points of a frame (see :func:`prepare_frame`)."""
    return prepare_frame(raw, segment_hand, hand_only, max_points).points
