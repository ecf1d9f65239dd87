"""Annotations: the poses a person set as the ground truth of frames of a recording.

They live beside the recording, in ``NAME.poses.json`` (NAME: the recording's file or folder
name without its suffix), or in the user's folder for a bundled demo recording or a read-only
folder (:func:`annotations_place`). The file holds three things:

- ``annotations``: per frame, the pose set as ground truth: ``{"index", "theta": {name: value},
  "side", "source", "detail", "time", "writer"}``. ``source`` says where it came from (``user``,
  ``fit file``, ``fitted``: a fitted pose accepted, ``recording``: its own theta), ``detail``
  more of it (e.g. the fit file's path), ``time`` when it was written (ISO 8601, UTC),
  ``writer`` the process (``host:pid``). The poses are kept exactly (full float precision);
- ``fitted``: poses that propagation fitted (:mod:`handviz.pipeline.propagation`), kept apart
  from the annotations, each with its verdict (ok, doubtful, failed) and reason, the annotated
  frame it was tracked from (``from``) and the direction; a frame without a hand has
  ``theta`` null and its ``error``;
- ``history``: every write in order, ``{"time", "writer", "action", ...}``: ``annotate`` with
  the poses it set (so an overwritten annotation can be found again), ``remove`` with the
  frames, ``fitted`` with the frames, their verdicts and the frames it cleared (not the poses:
  propagation makes them again, an annotation is a person's work).

Writes are read-modify-write under an exclusive lock (``fcntl.flock`` on a hidden ``.lock``
file beside it), so that two writers at once (two viewer tabs, two processes) lose nothing:
each write reads the file as the last writer left it, adds its change and its history entry,
and replaces the file atomically (:func:`handviz.files.write_atomic`): a reader, or a writer
killed halfway, leaves the old file or the new one, never half. The last write of a frame
wins. :class:`Annotations` is the API; one object may be shared by threads.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import socket
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from functools import cached_property
from pathlib import Path

import numpy as np
import orjson

from handviz.files import write_atomic
from handviz.fitting.quality import VERDICTS
from handviz.model.parameters import (
    N_PARAMETERS,
    PARAMETER_NAMES,
    ParameterError,
    check_theta,
    prepare_theta,
)
from handviz.resources import resource_dir

ANNOTATIONS_VERSION = 1
SUFFIX = ".poses.json"
SIDES = ("right", "left")
DIRECTIONS = ("forwards", "backwards")
#: what a frame is, in :meth:`Annotations.states`: a person's pose; a fitted pose whose verdict
#: is ok, doubtful, or failed (or no hand found); nothing
STATES = ("annotated", "fitted", "doubtful", "failed", "empty")
_STATE_OF_VERDICT = {"ok": "fitted", "doubtful": "doubtful", "failed": "failed"}

PoseLike = Mapping[str, float] | Sequence[float] | np.ndarray | str


class AnnotationError(ValueError):
    """Annotations that cannot be read, written or used; the message names the file or frame."""


#: the environment variable naming the user's folder of annotations (see annotations_place)
ANNOTATIONS_DIR_ENV = "HANDVIZ_ANNOTATIONS_DIR"


def annotations_beside(recording: str | Path) -> Path:
    """``NAME.poses.json`` beside the recording's file or folder."""
    path = Path(recording)
    if not path.stem:  # "." or "/": the folder's own name
        path = path.resolve()
    return path.with_name(path.stem + SUFFIX)


def user_annotations_dir() -> Path:
    """The user's folder for annotations that cannot go beside their recording."""
    env = os.environ.get(ANNOTATIONS_DIR_ENV)
    if env:
        return Path(env)
    data = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(data) / "handviz" / "annotations"


@dataclass(frozen=True)
class Place:
    """Where a recording's annotations are kept, and why there (the viewer says it)."""

    path: Path
    why: str


def _inside(path: Path, folder: Path) -> bool:
    try:
        return path.resolve().parent == folder.resolve()
    except OSError:
        return False


def annotations_place(recording: str | Path, demo_dir: Path | None = None) -> Place:
    """Where a recording's annotations live: beside it (``NAME.poses.json``) when its folder
    can be written; in the user's folder (``$HANDVIZ_ANNOTATIONS_DIR``, default
    ``~/.local/share/handviz/annotations``) for a bundled demo recording (in ``demo_dir``,
    default the package's ``demo_data/``: it stays as shipped) or a read-only folder. The
    viewer, ``handviz annotate`` and ``handviz fit`` all find them here."""
    recording = Path(recording)
    beside = annotations_beside(recording)
    home = user_annotations_dir()
    if _inside(recording, demo_dir if demo_dir is not None else resource_dir("demo_data")):
        return Place(
            home / "demo" / beside.name,
            "a bundled demo recording: its annotations are kept in your folder, not in the "
            f"demo data (${ANNOTATIONS_DIR_ENV} moves it)",
        )
    if os.access(beside.parent, os.W_OK):
        return Place(beside, "beside the recording")
    folder = hashlib.sha1(str(beside.parent.resolve()).encode()).hexdigest()[:10]
    return Place(
        home / folder / beside.name,
        f"the recording's folder {beside.parent} is read-only: kept in your folder instead",
    )


def annotations_path(recording: str | Path, demo_dir: Path | None = None) -> Path:
    """The file of a recording's annotations (:func:`annotations_place`)."""
    return annotations_place(recording, demo_dir).path


def now() -> str:
    """The time of a write: ISO 8601 in UTC, to the microsecond."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def writer_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def frame_ranges(indices: Iterable[int]) -> str:
    """Frame numbers in short: ``0-3, 7, 9-10``."""
    out, run = [], []
    for i in sorted(set(indices)):
        if run and i == run[-1] + 1:
            run.append(i)
            continue
        if run:
            out.append(str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}")
        run = [i]
    if run:
        out.append(str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}")
    return ", ".join(out)


def parse_frames(text: str, n_frames: int, recording: str = "the recording") -> list[int]:
    """``"3"``, ``"3-7"``, ``"0,4,9-12"`` or ``"all"`` as frame numbers, each checked."""
    if text.strip() == "all":
        return list(range(n_frames))
    out: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", part)
        if m is None:
            raise AnnotationError(
                f"frames {text!r}: expected numbers and ranges such as 3, 3-7 or 0,4,9-12"
            )
        a = int(m.group(1))
        b = a if m.group(2) is None else int(m.group(2))
        for i in (a, b):
            check_frame(i, n_frames, recording=recording)
        out.extend(range(a, b + 1) if a <= b else range(a, b - 1, -1))
    return out


def check_frame(
    index: object, n_frames: int, where: str = "", recording: str = "the recording"
) -> int:
    """``index`` as a frame number of a recording of ``n_frames``, or an AnnotationError."""
    if isinstance(index, bool) or not isinstance(index, int | np.integer):
        raise AnnotationError(f"{where}a frame number is an integer, got {index!r}")
    if not 0 <= index < n_frames:
        raise AnnotationError(
            f"{where}frame {index} is out of range: {recording} has {n_frames} frames "
            f"(0-{n_frames - 1})"
        )
    return int(index)


def check_side(side: object, where: str = "") -> str:
    if side not in SIDES:
        raise AnnotationError(f"{where}side must be 'right' or 'left', got {side!r}")
    return str(side)


def pose_array(theta: PoseLike, where: str = "") -> np.ndarray:
    """A pose in any of its shapes (name-keyed, 21 numbers, a preset's name), checked against
    the ranges; a bad one raises ParameterError naming the parameter (and ``where``)."""
    try:
        if (
            isinstance(theta, dict)
            and tuple(theta) == PARAMETER_NAMES
            and all(type(v) is float for v in theta.values())
        ):  # as this module writes them: the 21 names in order (6x faster than the general way)
            arr = np.fromiter(theta.values(), float, N_PARAMETERS)
            check_theta(arr)
            return arr
        return prepare_theta(theta)[0].copy()
    except ParameterError as exc:
        raise ParameterError(f"{where}{exc}", exc.parameter, exc.value) from None


def _freeze(pose: Annotation | FittedPose) -> None:
    """Keep a copy of the pose, read-only: every reader shares it, nobody changes it."""
    if pose.theta is not None:
        theta = np.array(pose.theta, dtype=float)
        theta.setflags(write=False)
        object.__setattr__(pose, "theta", theta)


def _theta_json(theta: np.ndarray) -> dict[str, float]:
    return dict(zip(PARAMETER_NAMES, theta.tolist(), strict=True))


@dataclass(frozen=True)
class Annotation:
    """A pose a person set as the ground truth of a frame (see the module's docstring)."""

    index: int
    theta: np.ndarray  # (21,) the seed's order, degrees and mm
    side: str = "right"
    source: str = "user"
    detail: str | None = None
    time: str = ""
    writer: str = ""

    def __post_init__(self) -> None:
        _freeze(self)

    def to_json(self) -> dict:
        return dict(self._json)

    @cached_property
    def _json(self) -> dict:
        """The file's object (made once: every write writes every annotation)."""
        return {
            "index": self.index,
            "theta": _theta_json(self.theta),
            "side": self.side,
            "source": self.source,
            "detail": self.detail,
            "time": self.time,
            "writer": self.writer,
        }

    @classmethod
    def from_json(cls, obj: Mapping, n_frames: int, where: str) -> Annotation:
        index = check_frame(obj.get("index"), n_frames, where)
        at = f"{where}frame {index}: "
        return cls(
            index,
            pose_array(obj.get("theta", {}), at),
            check_side(obj.get("side", "right"), at),
            str(obj.get("source", "user")),
            obj.get("detail"),
            str(obj.get("time", "")),
            str(obj.get("writer", "")),
        )


@dataclass(frozen=True)
class FittedPose:
    """A pose propagation fitted to a frame: ``theta`` None where no hand was found."""

    index: int
    theta: np.ndarray | None
    side: str
    verdict: str  # ok | doubtful | failed
    reason: str
    seed: int  # the annotated frame tracked from ("from" in the file)
    direction: str  # forwards | backwards
    residual_mm: float | None = None
    error: str | None = None
    time: str = ""

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def state(self) -> str:
        return _STATE_OF_VERDICT[self.verdict]

    def to_json(self) -> dict:
        out = {
            "index": self.index,
            # unrounded, like everything here: what a reader gets is what the writer has
            "theta": None if self.theta is None else _theta_json(self.theta),
            "side": self.side,
            "verdict": self.verdict,
            "reason": self.reason,
            "from": self.seed,
            "direction": self.direction,
            "residual_mm": self.residual_mm,
            "time": self.time,
        }
        if self.error is not None:
            out["error"] = self.error
        return out

    @classmethod
    def from_json(cls, obj: Mapping, n_frames: int, where: str) -> FittedPose:
        index = check_frame(obj.get("index"), n_frames, where)
        at = f"{where}fitted frame {index}: "
        theta = obj.get("theta")
        verdict = obj.get("verdict")
        if verdict not in VERDICTS:
            raise AnnotationError(f"{at}verdict must be one of {', '.join(VERDICTS)}")
        direction = obj.get("direction")
        if direction not in DIRECTIONS:
            raise AnnotationError(f"{at}direction must be forwards or backwards")
        return cls(
            index,
            None if theta is None else pose_array(theta, at),
            check_side(obj.get("side", "right"), at),
            verdict,
            str(obj.get("reason", "")),
            check_frame(obj.get("from"), n_frames, f"{at}'from': "),
            direction,
            obj.get("residual_mm"),
            obj.get("error"),
            str(obj.get("time", "")),
        )


@dataclass(frozen=True)
class _Content:
    """The parsed file: what a read returns (never changed; a write makes a new one)."""

    annotations: dict[int, Annotation]
    fitted: dict[int, FittedPose]
    history: tuple[dict, ...]
    raw: dict  # the JSON object as read (a write copies and changes it)

    @classmethod
    def empty(cls, recording: str, n_frames: int) -> _Content:
        raw = {
            "version": ANNOTATIONS_VERSION,
            "recording": recording,
            "frames": n_frames,
            "annotations": [],
            "fitted": [],
            "history": [],
        }
        return cls({}, {}, (), raw)

    @classmethod
    def parse(cls, data: bytes, path: Path, n_frames: int) -> _Content:
        where = f"{path}: "
        try:
            raw = orjson.loads(data)
        except orjson.JSONDecodeError as exc:
            raise AnnotationError(f"{where}not valid JSON: {exc}") from None
        if not isinstance(raw, dict) or raw.get("version") != ANNOTATIONS_VERSION:
            raise AnnotationError(
                f"{where}not an annotation file (expected a JSON object with "
                f'"version": {ANNOTATIONS_VERSION})'
            )
        if raw.get("frames") != n_frames:
            raise AnnotationError(
                f"{where}holds annotations of a recording of {raw.get('frames')} frames; this "
                f"recording has {n_frames} (another recording's file, or the recording changed)"
            )
        lists = {}
        for key in ("annotations", "fitted", "history"):
            value = raw.setdefault(key, [])
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise AnnotationError(f"{where}'{key}' must be a list of objects")
            lists[key] = value
        marks = [Annotation.from_json(a, n_frames, where) for a in lists["annotations"]]
        fitted = [FittedPose.from_json(f, n_frames, where) for f in lists["fitted"]]
        return cls(
            {a.index: a for a in marks}, {f.index: f for f in fitted}, tuple(lists["history"]), raw
        )

    def replaced(
        self,
        annotations: dict[int, Annotation] | None = None,
        fitted: dict[int, FittedPose] | None = None,
        entry: dict | None = None,
    ) -> _Content:
        """A new content with these parts replaced and ``entry`` added to the history."""
        annotations = self.annotations if annotations is None else annotations
        fitted = self.fitted if fitted is None else fitted
        history = self.history + ((entry,) if entry is not None else ())
        raw = {
            **self.raw,
            "annotations": [annotations[i]._json for i in sorted(annotations)],
            "fitted": [fitted[i].to_json() for i in sorted(fitted)],
            "history": list(history),
        }
        marks, fits = dict(sorted(annotations.items())), dict(sorted(fitted.items()))
        return _Content(marks, fits, history, raw)


@contextmanager
def _exclusive(lock_path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``lock_path``: every open of it is a lock of its own, so
    threads of one process exclude each other too. The kernel lets go when a holder dies."""
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


class Annotations:
    """The annotations of one recording, in the file ``path`` (see the module's docstring).

    ``frames``: the recording's number of frames (a file of another count is refused);
    ``recording``: its name, written into a new file. Opening reads the file if it exists and
    writes nothing.

    Reads (:meth:`annotations`, :meth:`fitted`, :meth:`states`, ...) give what the file holds
    now: they read it again when another writer has replaced it (a ``stat`` a call). What they
    return is a snapshot: dicts of their own, poses that are read-only.

    Writes read the file afresh under the lock, change it and replace it; they raise
    AnnotationError (frames, or a file that cannot be written) or ParameterError (poses,
    naming the parameter) before anything is written.

    Thread-safe: one object may be used by many threads (reads take no lock and never wait
    for a write; writes go one at a time), and many objects, in many processes, by one file
    (the file lock).
    """

    def __init__(self, path: str | Path, frames: int, recording: str = ""):
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise AnnotationError(f"{path}: a recording has at least one frame, got {frames!r}")
        self.path = Path(path)
        self.frames = frames
        self.recording = recording or self.path.name.removesuffix(SUFFIX)
        self.lock_path = self.path.with_name(f".{self.path.name}.lock")
        # (the file's stat, its content) as last read or written, replaced whole (atomically),
        # so that reads take no lock and never wait for a write
        self._state: tuple[tuple | None, _Content] = (None, _Content.empty(self.recording, frames))
        self._reading = threading.Lock()  # one thread reads a replaced file, the others wait
        self._writing = threading.Lock()  # this object's writes, one at a time
        self._fresh()

    @classmethod
    def beside(cls, recording: str | Path, frames: int) -> Annotations:
        """The annotations of the recording at ``recording`` (:func:`annotations_place`)."""
        return cls(annotations_path(recording), frames, Path(recording).name)

    def _frame(self, index: object) -> int:
        return check_frame(index, self.frames, recording=self.recording)

    # -- reading ----------------------------------------------------------------------------
    def _stat(self) -> tuple | None:
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return None
        return (st.st_ino, st.st_mtime_ns, st.st_size)

    def _read(self) -> _Content:
        """The file as it is now, and its stat of the same open file (a writer may replace the
        path meanwhile: the pair still belongs together)."""
        try:
            with open(self.path, "rb") as fh:
                st = os.fstat(fh.fileno())
                data = fh.read()
        except FileNotFoundError:
            content = _Content.empty(self.recording, self.frames)
            self._state = (None, content)
            return content
        content = _Content.parse(data, self.path, self.frames)
        self._state = ((st.st_ino, st.st_mtime_ns, st.st_size), content)
        return content

    def _fresh(self) -> _Content:
        """What the file holds now: as last seen, unless another writer replaced it since."""
        stamp, content = self._state
        if self._stat() == stamp:
            return content
        with self._reading:
            stamp, content = self._state
            return content if self._stat() == stamp else self._read()

    def annotations(self) -> dict[int, Annotation]:
        """The annotated frames' poses, by frame, in frame order."""
        return dict(self._fresh().annotations)

    def annotation(self, index: int) -> Annotation | None:
        return self._fresh().annotations.get(index)

    def pose(self, index: int) -> np.ndarray | None:
        """The frame's pose as known here: its annotation, else its fitted pose, else None."""
        content = self._fresh()
        mark = content.annotations.get(self._frame(index))
        if mark is not None:
            return mark.theta
        fit = content.fitted.get(index)
        return None if fit is None else fit.theta

    def fitted(self) -> dict[int, FittedPose]:
        """The poses propagation fitted, by frame, in frame order (annotated frames may have
        one too: the annotation is what counts there)."""
        return dict(self._fresh().fitted)

    def history(self) -> list[dict]:
        """Every write, oldest first (copies)."""
        return orjson.loads(orjson.dumps(list(self._fresh().history)))

    @property
    def revision(self) -> int:
        """How many writes the file has seen: it changes with every write, by anyone."""
        return len(self._fresh().history)

    def state(self, index: int) -> str:
        """One of :data:`STATES` for the frame."""
        self._frame(index)
        return self._states(self._fresh(), [index])[0]

    def states(self) -> list[str]:
        """Every frame's state (:data:`STATES`), in frame order."""
        return self._states(self._fresh(), range(self.frames))

    @staticmethod
    def _states(content: _Content, indices: Iterable[int]) -> list[str]:
        out = []
        for i in indices:
            if i in content.annotations:
                out.append("annotated")
            elif i in content.fitted:
                out.append(content.fitted[i].state)
            else:
                out.append("empty")
        return out

    # -- writing ----------------------------------------------------------------------------
    def _write(self, change) -> object:
        """Read-modify-write under the thread lock and the file lock: ``change(content)``
        returns (new content, or None for no change to write; what to return)."""
        with self._writing, self._writable(), _exclusive(self.lock_path):
            # under the lock nobody else is writing: temporary files left are a killed
            # writer's
            for stale in self.path.parent.glob(f".{glob_escape(self.path.name)}.*.tmp"):
                stale.unlink(missing_ok=True)
            # what was read or written last is the file still, unless replaced since
            stamp, current = self._state
            if self._stat() != stamp:
                with self._reading:
                    current = self._read()
            content, result = change(current)
            if content is not None:
                # compact: the history holds every pose written, and each write is a
                # whole file (indented, the file is 2.5 times the size)
                write_atomic(self.path, orjson.dumps(content.raw) + b"\n")
                self._state = (self._stat(), content)  # still ours: we hold the lock
        return result

    @contextmanager
    def _writable(self) -> Iterator[None]:
        """OSError (a folder that cannot be written, a full disk) as an AnnotationError that
        says which file could not be written."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            yield
        except OSError as exc:
            raise AnnotationError(
                f"{self.path}: cannot write the annotations: {exc.strerror or exc}"
                f"{f' ({exc.filename})' if exc.filename else ''}"
            ) from exc

    def _entry(self, action: str, **fields) -> dict:
        return {"time": now(), "writer": writer_id(), "action": action, **fields}

    def set(
        self,
        index: int,
        theta: PoseLike,
        *,
        side: str = "right",
        source: str = "user",
        detail: str | None = None,
    ) -> Annotation:
        """Set a frame's ground truth (replacing the frame's annotation, if any)."""
        return self.set_many({index: theta}, side=side, source=source, detail=detail)[0]

    def set_many(
        self,
        poses: Mapping[int, PoseLike],
        *,
        side: str | Mapping[int, str] = "right",
        source: str = "user",
        detail: str | None = None,
    ) -> list[Annotation]:
        """Set the ground truth of many frames in one write (one history entry). ``side``: one
        for all, or by frame. Every pose is checked before anything is written."""
        checked = []
        for index, theta in poses.items():
            i = self._frame(index)
            at = f"frame {i}: "
            s = check_side(side.get(i, "right") if isinstance(side, Mapping) else side, at)
            checked.append((i, pose_array(theta, at), s))
        if not checked:
            return []

        def change(content: _Content):
            time, writer = now(), writer_id()
            marks = dict(content.annotations)
            made = []
            for i, theta, s in checked:
                marks[i] = Annotation(i, theta, s, source, detail, time, writer)
                made.append(marks[i])
            entry = self._entry(
                "annotate",
                source=source,
                detail=detail,
                poses=[
                    {"index": a.index, "theta": _theta_json(a.theta), "side": a.side} for a in made
                ],
            )
            return content.replaced(annotations=marks, entry=entry), made

        return self._write(change)

    def remove(self, indices: int | Iterable[int]) -> list[int]:
        """Remove the annotations of frames (those that have none are left alone); returns the
        frames whose annotation was removed. The history keeps the poses."""
        wanted = [self._frame(i) for i in _as_list(indices)]

        def change(content: _Content):
            gone = sorted(set(wanted) & content.annotations.keys())
            if not gone:
                return None, []
            marks = {i: a for i, a in content.annotations.items() if i not in gone}
            entry = self._entry("remove", frames=gone)
            return content.replaced(annotations=marks, entry=entry), gone

        return self._write(change)

    def accept(self, indices: int | Iterable[int], *, ok_only: bool = True) -> list[Annotation]:
        """Make fitted poses the frames' ground truth (source ``fitted``); with ``ok_only``
        only those whose verdict is ok. Frames without such a pose raise AnnotationError
        naming them, before anything is written."""
        wanted = [self._frame(i) for i in _as_list(indices)]
        fitted = self._fresh().fitted
        usable = {i: fitted[i] for i in wanted if i in fitted and fitted[i].theta is not None}
        if ok_only:
            usable = {i: f for i, f in usable.items() if f.verdict == "ok"}
        missing = [i for i in wanted if i not in usable]
        if missing:
            kind = "fitted pose whose verdict is ok" if ok_only else "fitted pose"
            raise AnnotationError(f"frames {frame_ranges(missing)} have no {kind} to accept")
        return self.set_many(
            {i: f.theta for i, f in usable.items()},
            side={i: f.side for i, f in usable.items()},
            source="fitted",
            detail="accepted fitted poses",
        )

    def set_fitted(
        self,
        poses: Iterable[FittedPose],
        *,
        clear: Iterable[int] = (),
        note: str | None = None,
    ) -> None:
        """Store fitted poses (replacing those of the same frames) and remove the fitted poses
        of the frames ``clear`` that got none now (e.g. the rest of a stretch propagated
        anew); one write. ``note``: what made them, for the history."""
        poses = list(poses)
        for p in poses:
            self._frame(p.index)
        cleared = [self._frame(i) for i in clear]

        def change(content: _Content):
            stamp = now()
            fitted = dict(content.fitted)
            got = {p.index for p in poses}
            dropped = sorted(i for i in set(cleared) - got if i in fitted)
            for i in dropped:
                del fitted[i]
            for p in poses:
                fitted[p.index] = replace(p, time=p.time or stamp)
            entry = self._entry(
                "fitted",
                note=note,
                frames=sorted(got),
                verdicts={v: sum(p.verdict == v for p in poses) for v in VERDICTS},
                cleared=dropped,
            )
            return content.replaced(fitted=fitted, entry=entry), None

        self._write(change)

    def clear_fitted(self, indices: Iterable[int] | None = None) -> None:
        """Remove fitted poses (all of them, or of the frames ``indices``)."""
        self.set_fitted([], clear=range(self.frames) if indices is None else indices, note="clear")


def _as_list(indices: int | Iterable[int]) -> list:
    return [indices] if isinstance(indices, int | np.integer) else list(indices)


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters taken literally."""
    return re.sub(r"([*?\[])", r"[\1]", name)


@dataclass(frozen=True)
class FitFilePoses:
    """The poses of a fit file to annotate with: by frame, with their sides; and the frames
    left out: for their verdict (``ok_only``), or for having no fit (no hand found)."""

    poses: dict[int, np.ndarray]
    sides: dict[int, str]
    not_ok: list[int]
    without_fit: list[int]


def poses_from_fit_file(
    path: str | Path, recording: str | Path, n_frames: int, *, ok_only: bool = False
) -> FitFilePoses:
    """The fitted frames of a fit file (``handviz fit``) of ``recording`` (its path; it has
    ``n_frames``). ``ok_only``: only frames whose verdict is ok. Raises AnnotationError for a
    file that is not a fit file, one of another recording (its summary names the recording),
    a frame out of range; ParameterError (naming frame and parameter) for a bad pose."""
    path, recording = Path(path), Path(recording)
    try:
        content = orjson.loads(path.read_bytes())
    except FileNotFoundError:
        raise AnnotationError(f"{path}: no such fit file") from None
    except orjson.JSONDecodeError as exc:
        raise AnnotationError(f"{path}: not valid JSON: {exc}") from None
    summary = content.get("summary") if isinstance(content, dict) else None
    frames = content.get("frames") if isinstance(content, dict) else None
    if not isinstance(summary, dict) or not isinstance(frames, list) or "recording" not in summary:
        raise AnnotationError(
            f"{path}: not a fit file (handviz fit writes one: frames, and a summary naming the "
            "recording)"
        )
    named = str(summary["recording"])
    if not _same_recording(Path(named), recording):
        raise AnnotationError(
            f"{path}: a fit file of the recording {named}, not of {recording}; fit this one "
            f"(handviz fit {recording})"
        )
    out = FitFilePoses({}, {}, [], [])
    for k, entry in enumerate(frames):
        if not isinstance(entry, dict):
            raise AnnotationError(f"{path}: frame entry {k} is not an object")
        index = check_frame(entry.get("index"), n_frames, f"{path}: ", recording.name)
        if entry.get("theta") is None:
            out.without_fit.append(index)
            continue
        verdict = (entry.get("quality") or {}).get("verdict", "failed")
        if ok_only and verdict != "ok":
            out.not_ok.append(index)
            continue
        at = f"{path}: frame {index}: "
        out.poses[index] = pose_array(entry["theta"], at)
        out.sides[index] = check_side(entry.get("side", "right"), at)
    return out


def _same_recording(named: Path, recording: Path) -> bool:
    """Whether a fit file's recording is ``recording``: the same file, or (moved or fitted
    from another folder) the same name."""
    try:
        if named.exists() and recording.exists() and named.samefile(recording):
            return True
    except OSError:
        pass
    return named.name == recording.name
