"""Ground truth of a recording's frames: a person's annotation, else the recording's own pose.

An annotation (:mod:`handviz.pipeline.annotations`, ``NAME.poses.json`` beside the recording)
wins over the recording's ``theta`` for its frame. Each pose comes with its side (an
annotation's own; the recording's from its meta) and its source, so that joint errors are
measured against the right hand and a fit file can say what it measured against.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handviz.model import HandModel
from handviz.pipeline.annotations import Annotation, Annotations, annotations_path

#: where a frame's truth came from
TRUTH_SOURCES = ("annotation", "recording")


@dataclass(frozen=True)
class Truth:
    """One frame's ground-truth pose: the 21 values, the hand, and where it came from."""

    theta: np.ndarray
    side: str
    source: str  # annotation | recording


def recording_side(recording, index: int) -> str:
    """The side of a recording's own ground truth at a frame: its meta says (``side``, or each
    frame's in ``frames``), else right."""
    meta = getattr(recording, "meta", None) or {}
    frames = meta.get("frames")
    if isinstance(frames, list) and index < len(frames) and isinstance(frames[index], dict):
        return str(frames[index].get("side", meta.get("side", "right")))
    return str(meta.get("side", "right"))


class GroundTruth:
    """The ground truth of a recording's frames (see the module's docstring).

    ``annotations``: the annotated frames' poses (by frame); ``file``: where they came from.
    """

    def __init__(
        self,
        recording,
        annotations: Mapping[int, Annotation] | None = None,
        file: Path | None = None,
    ):
        self.recording = recording
        self.annotations = dict(annotations or {})
        self.file = file

    @classmethod
    def of(cls, recording, path: str | Path | None = None) -> GroundTruth:
        """The recording's truth with the annotations beside ``path`` (default: the
        recording's own path), if there are any. A file there that cannot be read raises
        AnnotationError: a fit would otherwise measure against the wrong poses."""
        where = path if path is not None else getattr(recording, "path", None)
        if where is None:
            return cls(recording)
        file = annotations_path(where)
        if not file.is_file():
            return cls(recording)
        return cls(recording, Annotations(file, len(recording)).annotations(), file)

    def at(self, index: int, frame=None) -> Truth | None:
        """Frame ``index``'s truth, or None (``frame``: the frame already read, which may carry
        its own pose)."""
        mark = self.annotations.get(index)
        if mark is not None:
            return Truth(mark.theta, mark.side, "annotation")
        theta = getattr(frame, "theta", None)
        if theta is None:
            poses = getattr(self.recording, "theta", None)
            if poses is not None and len(poses) > index:
                theta = poses[index]
        if theta is None:
            return None
        side = recording_side(self.recording, index)
        return Truth(np.asarray(theta, dtype=float), side, "recording")

    def joint_error(
        self, model: HandModel, index: int, frame, joints: np.ndarray
    ) -> tuple[np.ndarray, str] | None:
        """The (20,) distances (mm) of ``joints`` to the frame's true joints (the true pose
        posed on ``model`` of the truth's side), and the truth's source; None without truth."""
        truth = self.at(index, frame)
        if truth is None:
            return None
        true_joints = model.with_side(truth.side).forward_batch(truth.theta[None])[0]
        return np.linalg.norm(joints - true_joints, axis=1), truth.source
