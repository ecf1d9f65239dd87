"""Propagation: from a frame a person annotated, fit the frames around it by tracking.

A *stretch* is the frames between an annotated frame and the next annotated one in a direction
(or the recording's end). :func:`propagate` tracks from the annotation into its stretch, frame
after frame (the tracker starts from the annotated pose and side), and stops at the stretch's
end, or at the first frame whose fit is not to be trusted (its verdict is not ok, or no hand
was found there): that frame is kept with its verdict, so that it shows where a person should
look next, and the reason is said. Where both ends of a stretch are annotated, the frames are
fitted from both: forwards from one end, backwards from the other (each pass stopping as
above), and each frame keeps the fit more to be trusted (:func:`handviz.fitting.results.trust`);
the second pass reuses the first pass's segmentations. :func:`propagate_all` fills every
stretch of a recording.

The fits go into the annotation file's fitted poses, never into its annotations. A stretch
propagated to its end replaces the fitted poses it had; one stopped from outside (``stop``, a
``threading.Event`` another thread may set) keeps what it had and adds what it fitted.
``progress(done, total)`` counts fits as they are made (``total`` shrinks when a pass stops
early, so that the last call has ``done == total``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from handviz.fitting import FitSettings, Tracker
from handviz.fitting.results import trust
from handviz.model import HandModel
from handviz.pipeline.annotations import (
    Annotation,
    AnnotationError,
    Annotations,
    FittedPose,
    check_frame,
    frame_ranges,
)
from handviz.pipeline.recording import FrameFit, iter_fits
from handviz.pipeline.truth import GroundTruth

#: why a pass ended
ENDS = ("annotation", "end", "doubtful", "no hand", "stopped")


@dataclass(frozen=True)
class Pass:
    """One tracking pass: from the annotated frame ``seed`` in ``direction``, the frames it
    fitted in order, and why it ended (one of :data:`ENDS`; ``message`` says it in words)."""

    seed: int
    direction: str
    frames: tuple[FrameFit, ...]
    end: str
    message: str


@dataclass(frozen=True)
class Propagation:
    """What :func:`propagate` did: the stretch (frames between the annotated ends, in frame
    order), the annotated frame at its other end (None: the recording ends there), the passes,
    and the fit kept for each frame fitted (by frame)."""

    start: int
    direction: str
    stretch: range
    other_end: int | None
    passes: tuple[Pass, ...]
    kept: dict[int, FrameFit] = field(default_factory=dict)
    stopped: bool = False
    wall_seconds: float = 0.0
    cpu_seconds: float = 0.0  # of the thread that ran it

    @property
    def fits(self) -> int:
        """How many fits were made (a frame fitted by both passes counts twice)."""
        return sum(len(p.frames) for p in self.passes)

    @property
    def unfitted(self) -> list[int]:
        """Frames of the stretch that no pass reached."""
        return [i for i in self.stretch if i not in self.kept]

    def message(self) -> str:
        """One line: what was fitted, how well, and why each pass ended."""
        if not self.stretch:
            why = (
                f"it is the {'first' if self.direction == 'backwards' else 'last'} frame"
                if self.other_end is None
                else f"frame {self.other_end} next to it is annotated"
            )
            return f"frame {self.start}: no frames to fit {self.direction} ({why})"
        verdicts = [f.fit.verdict if f.fit is not None else "failed" for f in self.kept.values()]
        counts = ", ".join(f"{verdicts.count(v)} {v}" for v in ("ok", "doubtful", "failed"))
        out = (
            f"frames {frame_ranges(self.stretch)} from frame {self.start} {self.direction}: "
            f"{len(self.kept)} fitted ({counts}) in {self.fits} fits"
        )
        if self.unfitted:
            out += f"; not reached: {frame_ranges(self.unfitted)}"
        return out + "; " + "; ".join(p.message for p in self.passes)


def stretch_of(marks, start: int, backwards: bool, n_frames: int) -> tuple[range, int | None]:
    """The frames between ``start`` and the next annotated frame of ``marks`` that way (or the
    recording's end), in frame order, and that annotated frame (or None)."""
    if backwards:
        before = [i for i in marks if i < start]
        end = max(before) if before else None
        return range(0 if end is None else end + 1, start), end
    after = [i for i in marks if i > start]
    end = min(after) if after else None
    return range(start + 1, n_frames if end is None else end), end


def better(a: FrameFit, b: FrameFit) -> FrameFit:
    """The fit of one frame more to be trusted (a fit beats a frame without one; ``a`` on
    ties)."""
    if a.fit is None or b.fit is None:
        return a if b.fit is None else b
    return b if trust(b.fit) < trust(a.fit) else a


def fitted_pose(frame: FrameFit, seed: int, direction: str, side: str) -> FittedPose:
    """The annotation file's record of a propagated frame."""
    if frame.fit is None:
        return FittedPose(frame.index, None, side, "failed", "no hand", seed, direction,
                          error=frame.error)  # fmt: skip
    fit = frame.fit
    reason = fit.quality.reason if fit.quality is not None else "no quality measured"
    return FittedPose(
        frame.index, fit.theta, fit.side, fit.verdict, reason, seed, direction,
        residual_mm=float(fit.residual_mean_mm),
    )  # fmt: skip


class _Counter:
    """Progress over passes whose length is known only as an upper bound."""

    def __init__(self, total: int, report: Callable[[int, int], None] | None):
        self.done, self.total, self.report = 0, total, report

    def step(self) -> None:
        self.done += 1
        if self.report is not None:
            self.report(self.done, self.total)

    def drop(self, frames: int) -> None:
        """A pass ended ``frames`` early."""
        self.total -= frames
        if frames and self.report is not None:
            self.report(self.done, self.total)


@dataclass
class _Propagator:
    """What every stretch of one call shares: where, with what, reporting to whom."""

    annotations: Annotations
    recording: object
    model: HandModel
    settings: FitSettings
    counter: _Counter
    stop: threading.Event | None
    hand_at: tuple[float, float] | None
    save: bool
    on_fit: Callable[[FrameFit], None] | None = None

    def plan(self, start: int, backwards: bool) -> tuple[dict[int, Annotation], range, int | None]:
        """The annotations now, the stretch from ``start`` that way, and its other end."""
        n = len(self.recording)
        if self.annotations.frames != n:
            raise AnnotationError(
                f"{self.annotations.path} holds annotations of {self.annotations.frames} "
                f"frames; the recording has {n}"
            )
        start = check_frame(start, n, recording=self.annotations.recording)
        marks = self.annotations.annotations()
        if start not in marks:
            raise AnnotationError(
                f"frame {start} has no annotation to propagate from (annotated frames: "
                f"{frame_ranges(marks) or 'none'})"
            )
        return (marks, *stretch_of(marks, start, backwards, n))

    def run(self, marks, start: int, backwards: bool, stretch: range, other) -> Propagation:
        wall, cpu = time.perf_counter(), time.thread_time()
        direction = "backwards" if backwards else "forwards"
        if not stretch:
            return Propagation(start, direction, stretch, other, ())
        truth = GroundTruth(self.recording, marks)
        order = list(reversed(stretch)) if backwards else list(stretch)
        # (from, frames in order, direction, the annotated frame at the far end)
        ends = [(start, order, direction, other)]
        if other is not None:  # both ends annotated: from the other one the other way too
            ends.append((other, order[::-1], "forwards" if backwards else "backwards", start))
        segments = {} if len(ends) > 1 and self.hand_at is None else None
        passes: list[Pass] = []
        for seed, frames, way, far in ends:
            passes.append(self.track(marks[seed], frames, way, far, truth, segments))
            if passes[-1].end == "stopped":
                break
        kept: dict[int, FrameFit] = {}
        origin: dict[int, Pass] = {}
        for p in passes:
            for f in p.frames:
                if f.index not in kept or better(kept[f.index], f) is f:
                    kept[f.index], origin[f.index] = f, p
        kept = dict(sorted(kept.items()))
        stopped = any(p.end == "stopped" for p in passes)
        result = Propagation(
            start, direction, stretch, other, tuple(passes), kept, stopped,
            time.perf_counter() - wall, time.thread_time() - cpu,
        )  # fmt: skip
        if self.save:
            poses = [
                fitted_pose(f, origin[i].seed, origin[i].direction, marks[origin[i].seed].side)
                for i, f in kept.items()
            ]
            # a stretch fitted to its ends is all new: fits left there from before are stale
            clear = () if stopped else stretch
            self.annotations.set_fitted(poses, clear=clear, note=result.message())
        return result

    def track(self, mark: Annotation, order: list[int], direction: str, far: int | None,
              truth: GroundTruth, segments: dict | None) -> Pass:  # fmt: skip
        """One pass from the annotation ``mark`` over the frames ``order`` (towards the
        annotated frame ``far``, or the recording's end)."""
        hand = self.model.with_side(mark.side)
        tracker = Tracker(hand, self.settings, initial_theta=mark.theta, sides=(mark.side,))
        frames: list[FrameFit] = []
        edge = "first" if direction == "backwards" else "last"
        end, message = "end", f"reached the {edge} frame"
        if far is not None:
            end, message = "annotation", f"reached the annotated frame {far}"
        stop = self.stop
        if stop is not None and stop.is_set():
            end, message = "stopped", "stopped before it began"
        else:
            fits = iter_fits(
                self.recording, order, hand, tracker, self.settings,
                hand_at=self.hand_at, truth=truth, segments=segments,
            )  # fmt: skip
            for frame in fits:
                frames.append(frame)
                if self.on_fit is not None:
                    self.on_fit(frame)
                self.counter.step()
                if frame.fit is None:
                    end, message = "no hand", f"frame {frame.index}: no hand ({frame.error})"
                    break
                if frame.fit.verdict != "ok":
                    why = frame.fit.quality.reason if frame.fit.quality else "no quality"
                    end, message = "doubtful", f"frame {frame.index} is {frame.fit.verdict} ({why})"
                    break
                if stop is not None and stop.is_set() and len(frames) < len(order):
                    end, message = "stopped", f"stopped after frame {frame.index}"
                    break
            fits.close()
        self.counter.drop(len(order) - len(frames))
        return Pass(
            mark.index, direction, tuple(frames), end, f"{direction} from {mark.index}: {message}"
        )


def propagate(
    annotations: Annotations,
    recording,
    start: int,
    *,
    backwards: bool = False,
    model: HandModel | None = None,
    settings: FitSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
    stop: threading.Event | None = None,
    hand_at: tuple[float, float] | None = None,
    save: bool = True,
    on_fit: Callable[[FrameFit], None] | None = None,
) -> Propagation:
    """Fit the stretch after (``backwards``: before) the annotated frame ``start`` of
    ``recording`` (an open :class:`~handviz.depth.recordings.Recording` whose annotations are
    ``annotations``); see the module's docstring. Returns what was done; ``save``: write the
    fits into the file's fitted poses (one write, at the end).

    ``progress(done, total)`` after each fit; ``on_fit(frame_fit)`` with each fit as it is
    made, before ``progress`` (e.g. to show its verdict at once); ``stop``: set it (from any
    thread) to end after the frame being fitted. Both callbacks run in the calling thread.
    ``hand_at`` (u, v): the hand's pixel in the first frame of each pass (then followed), as
    in :func:`~handviz.pipeline.fit_frames`. Raises AnnotationError for a frame out of range,
    one without an annotation, or annotations of another recording.
    """
    job = _Propagator(annotations, recording, model or HandModel(), settings or FitSettings(),
                      _Counter(0, progress), stop, hand_at, save, on_fit)  # fmt: skip
    marks, stretch, other = job.plan(start, backwards)
    job.counter.total = len(stretch) * (1 if other is None else 2)
    return job.run(marks, start, backwards, stretch, other)


def propagate_all(
    annotations: Annotations,
    recording,
    *,
    model: HandModel | None = None,
    settings: FitSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
    stop: threading.Event | None = None,
    hand_at: tuple[float, float] | None = None,
    save: bool = True,
    on_fit: Callable[[FrameFit], None] | None = None,
) -> list[Propagation]:
    """Every stretch of the recording: backwards from the first annotated frame, forwards
    from each (a stretch between two is fitted from both ends). ``progress`` counts over all
    of them; a ``stop`` ends the one running and begins no more. Each stretch is saved as it
    ends."""
    marks = annotations.annotations()
    if not marks:
        raise AnnotationError(f"{annotations.path}: no annotated frames to propagate from")
    job = _Propagator(annotations, recording, model or HandModel(), settings or FitSettings(),
                      _Counter(0, progress), stop, hand_at, save, on_fit)  # fmt: skip
    jobs = [(min(marks), True)] + [(m, False) for m in marks]
    plans = [(start, back, *job.plan(start, back)) for start, back in jobs]
    job.counter.total = sum(len(st) * (1 if other is None else 2) for *_, st, other in plans)
    out = []
    for start, back, marks_now, stretch, other in plans:
        if stop is not None and stop.is_set():
            break
        out.append(job.run(marks_now, start, back, stretch, other))
    return out
