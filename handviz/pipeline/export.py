"""Export: a copy of a recording with its annotations written in as its ground truth.

The copy is a native recording (:func:`handviz.depth.recordings.save_recording`: depth in whole
mm, intrinsics, timestamps, labels where the recording has them, its meta) whose ``theta`` is
the annotations. Every frame needs a pose: a frame without an annotation is refused, and the
export names those frames and what they are (fitted, doubtful, failed, empty), unless ``fill``
says where else to take their poses, in that order: ``fitted`` (the fitted pose, where its
verdict is ok) or ``recording`` (the recording's own ``theta``). No pose is ever made up.

The meta says where each pose came from: ``theta_source`` (the annotation file, when, and how
many frames each source gave) and per frame in ``frames`` (``side`` and ``theta_source``); its
``side`` is the hand's when every frame has the same.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handviz.depth.recordings import save_recording
from handviz.pipeline.annotations import AnnotationError, Annotations, frame_ranges, now
from handviz.pipeline.truth import recording_side

#: where a frame without an annotation may take its pose from, when asked
FILL_SOURCES = ("fitted", "recording")


@dataclass(frozen=True)
class Export:
    """The recording written, and which frames took their pose from where (by source:
    annotation, fitted, recording)."""

    path: Path
    sources: dict[str, list[int]]

    def message(self) -> str:
        parts = [f"{len(v)} {k}" for k, v in self.sources.items() if v]
        return f"wrote {self.path}: theta of {', '.join(parts)} frames"


def export_annotated(
    recording, annotations: Annotations, out: str | Path, *, fill: Sequence[str] = ()
) -> Export:
    """Write ``recording`` (open) to ``out`` (``.npz``) with the annotations as its theta; see
    the module's docstring. Raises AnnotationError naming the frames without a pose (nothing
    written), or for ``out`` being the recording itself."""
    out = Path(out)
    for source in fill:
        if source not in FILL_SOURCES:
            raise AnnotationError(
                f"fill takes {' and '.join(FILL_SOURCES)}, in the order to try, got {source!r}"
            )
    n = len(recording)
    if annotations.frames != n:
        raise AnnotationError(
            f"{annotations.path} holds annotations of {annotations.frames} frames; the recording "
            f"has {n}"
        )
    src = getattr(recording, "path", None)
    if src is not None and out.exists() and out.resolve() == Path(src).resolve():
        raise AnnotationError(f"{out}: is the recording itself; export to another file")
    marks, fitted = annotations.annotations(), annotations.fitted()
    states = annotations.states()
    own = getattr(recording, "theta", None)
    theta = np.zeros((n, 21))
    sides, chosen = [], []
    missing = []
    for i in range(n):
        got = None
        if i in marks:
            got = (marks[i].theta, marks[i].side, "annotation")
        for source in () if got else fill:
            fit = fitted.get(i)
            if source == "fitted" and fit is not None and fit.verdict == "ok":
                got = (fit.theta, fit.side, "fitted")
            elif source == "recording" and own is not None:
                got = (own[i], recording_side(recording, i), "recording")
            if got:
                break
        if got is None:
            missing.append(i)
            continue
        theta[i], side, source = got
        sides.append(side)
        chosen.append(source)
    if missing:
        raise AnnotationError(_refusal(out, missing, states, n, fill, own is not None))
    sources = {
        s: [i for i, c in enumerate(chosen) if c == s] for s in ("annotation", *FILL_SOURCES)
    }
    meta = _meta(recording.meta, annotations, sides, chosen, sources)
    labels = getattr(recording, "labels", None)
    path = save_recording(
        out,
        recording.depth_array(),
        recording.intrinsics,
        recording.timestamps,
        theta,
        meta=meta,
        labels=labels,
    )
    return Export(path, sources)


def _refusal(out, missing, states, n, fill, has_theta) -> str:
    groups: dict[str, list[int]] = {}
    for i in missing:
        groups.setdefault(states[i], []).append(i)
    listed = "; ".join(f"{frame_ranges(fr)} ({state})" for state, fr in groups.items())
    hints = []
    if "fitted" not in fill:
        hints.append("take the fitted poses whose verdict is ok (--fill fitted)")
    if "recording" not in fill and has_theta:
        hints.append("take the recording's own poses (--fill recording)")
    hint = f"; annotate them{', or ' + ', or '.join(hints) if hints else ''}"
    return (
        f"{out}: not written: {len(missing)} of {n} frames have no annotation"
        f"{' nor a pose to fill in' if fill else ''}: {listed}{hint}"
    )


def _meta(original: dict, annotations: Annotations, sides, chosen, sources) -> dict:
    meta = dict(original or {})
    per_frame = meta.get("frames") if isinstance(meta.get("frames"), list) else []
    frames = []
    for i, (side, source) in enumerate(zip(sides, chosen, strict=True)):
        old = per_frame[i] if i < len(per_frame) and isinstance(per_frame[i], dict) else {}
        frames.append({**old, "side": side, "theta_source": source})
    meta["frames"] = frames
    if len(set(sides)) == 1:
        meta["side"] = sides[0]
    else:
        meta.pop("side", None)  # each frame's own says it
    meta["theta_source"] = {
        "annotations": annotations.path.name,
        "exported": now(),
        **{k: len(v) for k, v in sources.items()},
    }
    return meta
