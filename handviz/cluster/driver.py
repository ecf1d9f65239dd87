"""The driver: plan chunks of all recordings, run them on an engine, stitch, write fit files.

A fit file is written (atomically) when all chunks of its recording are back, so a killed run
leaves whole files or none, and ``--resume`` skips recordings whose file is complete. A
recording that cannot be read, or whose task fails, is reported by name; the rest go on.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from handviz.cluster.chunks import Chunk, needs_repair, plan_chunks, stitch
from handviz.cluster.task import ChunkResult, count_frames
from handviz.fitting.settings import FitSettings
from handviz.pipeline.recording import FILE_VERSION, file_content, write_fit_file

#: times a chunk is submitted again after its worker process died (local engine; Dask retries
#: by itself, up to distributed.scheduler.allowed-failures)
MAX_ATTEMPTS = 3
RECORDING_SUFFIXES = (".npz", ".png", ".ply", ".pcd")


def expand_recordings(paths: list[str]) -> list[str]:
    """Folders that are not themselves a recording (PNG or cloud frames) expand to the
    recordings in them: ``.npz`` files and sub-folders of frames, in name order."""
    out: list[str] = []
    for p in paths:
        path = Path(p)
        if not path.is_dir() or _is_frame_folder(path):
            out.append(p)
            continue
        inside = [
            str(child)
            for child in sorted(path.iterdir())
            if (child.is_file() and child.suffix.lower() == ".npz")
            or (child.is_dir() and _is_frame_folder(child))
        ]
        if not inside:
            raise ValueError(f"folder {p} holds no recordings (.npz files or folders of frames)")
        out.extend(inside)
    return out


def _is_frame_folder(path: Path) -> bool:
    return any(c.suffix.lower() in RECORDING_SUFFIXES[1:] for c in path.iterdir() if c.is_file())


def is_complete(out: Path, n_frames: int) -> bool:
    """True if ``out`` is a whole fit file of ``n_frames`` frames (indices 0..n-1, once each)."""
    try:
        content = json.loads(Path(out).read_text())
        indices = [f["index"] for f in content["frames"]]
        return (
            content.get("version") == FILE_VERSION
            and indices == list(range(n_frames))
            and content["summary"]["frames"] == n_frames
        )
    except (OSError, ValueError, KeyError, TypeError):
        return False


@dataclass
class Outcome:
    """What happened to one recording."""

    recording: str
    out: Path
    status: str = "pending"  # fitted | skipped | failed
    summary: dict | None = None
    error: str | None = None
    replaced_overlap_frames: int = 0


@dataclass
class RunReport:
    outcomes: list[Outcome]
    frames_fitted: int = 0  # frames owned by the chunks that came back (overlap not counted)
    tasks: int = 0  # tasks submitted, resubmissions included
    repairs: int = 0  # chunks fitted again from the previous chunk's pose (see chunks.py)
    task_fit_seconds: float = 0.0  # the time tasks spent fitting, summed over tasks
    task_cpu_seconds: float = 0.0  # the CPU time the tasks' processes had meanwhile
    task_thread_cpu_seconds: float = 0.0  # the CPU time of the threads that ran them
    wall_seconds: float = 0.0
    started_at: float = 0.0  # time.time() when the run began and ended
    finished_at: float = 0.0
    #: the results that came back, without their frames: where and when each task ran
    timings: list[ChunkResult] = field(default_factory=list)

    @property
    def failed(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.status == "failed"]


def fit_recordings(
    recordings: list[str],
    outs: list[Path],
    engine,
    *,
    track: bool = True,
    settings: FitSettings | None = None,
    calibrate: bool = False,
    max_frames: int | None = None,
    sensor: str | None = None,
    hand_at: tuple[float, float] | None = None,
    side: str = "auto",
    chunk_frames: int | None = None,
    overlap: int = 0,
    resume: bool = False,
    on_total: Callable[[int], None] | None = None,
    on_progress: Callable[[int], None] | None = None,
    on_outcome: Callable[[Outcome], None] | None = None,
) -> RunReport:
    """Fit ``recordings`` into ``outs`` on ``engine``; see the module's docstring.

    ``on_total(frames)`` once the work is planned, ``on_progress(frames_done)`` as workers
    report, ``on_outcome(outcome)`` as each recording finishes (fitted, skipped or failed).
    """
    settings = settings or FitSettings()
    options = {
        "track": track,
        "settings": settings,
        "calibrate": calibrate,
        "sensor": sensor,
        "hand_at": hand_at,
        "side": side,
    }
    run = _Run(engine, options, on_outcome)
    run.plan(recordings, outs, max_frames, chunk_frames, overlap, resume)
    if on_total is not None:
        on_total(sum(c.owned for chunks in run.plans.values() for c in chunks))
    run.execute(on_progress)
    return run.report


class _Run:
    def __init__(self, engine, options: dict, on_outcome):
        self.engine, self.options, self.on_outcome = engine, options, on_outcome
        self.started = time.perf_counter()
        self.report = RunReport([], started_at=time.time())
        self.plans: dict[int, list[Chunk]] = {}
        self.results: dict[int, list[ChunkResult | None]] = {}
        self.handles: dict = {}  # engine handle -> (recording, chunk)
        self.attempts: dict[tuple[int, int], int] = {}
        self.initial: dict[tuple[int, int], object] = {}  # pose a repaired chunk tracks on from
        self.done_in_chunk: dict[tuple[int, int], int] = {}
        self.collected: set[tuple[int, int]] = set()  # chunks whose result is in

    def finish(self, outcome: Outcome, status: str, error: str | None = None) -> None:
        outcome.status, outcome.error = status, error
        if self.on_outcome is not None:
            self.on_outcome(outcome)

    def plan(self, recordings, outs, max_frames, chunk_frames, overlap, resume) -> None:
        """Chunks of each readable recording that is not done yet."""
        self.report.outcomes = [Outcome(r, Path(o)) for r, o in zip(recordings, outs, strict=True)]
        for r, outcome in enumerate(self.report.outcomes):
            try:
                n = count_frames(outcome.recording, self.options["sensor"])
            except (ValueError, OSError) as exc:
                self.finish(outcome, "failed", str(exc))
                continue
            n = n if max_frames is None else min(n, max_frames)
            if resume and is_complete(outcome.out, n):
                self.finish(outcome, "skipped")
                continue
            # without tracking the frames are independent: no warm-up needed
            self.plans[r] = plan_chunks(n, chunk_frames, overlap if self.options["track"] else 0)
            self.results[r] = [None] * len(self.plans[r])

    def submit(self, r: int, k: int) -> None:
        chunk = self.plans[r][k]
        self.attempts[r, k] = self.attempts.get((r, k), 0) + 1
        self.done_in_chunk[r, k] = 0  # a re-run chunk starts again from 0
        self.collected.discard((r, k))
        self.report.tasks += 1
        recording = self.report.outcomes[r].recording
        options = self.options
        if (r, k) in self.initial:
            options = {**options, "initial": self.initial[r, k]}
        handle = self.engine.submit(f"{r}-{k}", recording, chunk.start, chunk.stop, options)
        self.handles[handle] = (r, k)

    def review(self, r: int) -> None:
        """Write the recording's file, unless a chunk started wrong: then fit it again first."""
        chunks, results = self.plans[r], self.results[r]
        for k in range(1, len(chunks) if self.options["track"] else 0):
            if chunks[k].warmup == 0:
                continue
            owner, warmup = results[k - 1].frames[-1], results[k].frames[chunks[k].warmup - 1]
            if needs_repair(owner, warmup):
                core = chunks[k].core_start
                chunks[k] = Chunk(core, core, chunks[k].stop)
                results[k] = None
                self.initial[r, k] = owner.fit.theta
                self.attempts[r, k] = 0
                self.report.repairs += 1
                self.submit(r, k)
                return
        self.write(r)

    def frames_done(self) -> int:
        n = 0
        for (r, k), done in self.done_in_chunk.items():
            chunk = self.plans[r][k]
            n += max(0, min(done - chunk.warmup, chunk.owned))
        return n

    def execute(self, on_progress) -> None:
        self.rec_started = time.perf_counter()  # the summary's wall_time_s counts from here
        for r, chunks in self.plans.items():
            for k in range(len(chunks)):
                self.submit(r, k)
        try:
            while self.handles:
                for handle in self.engine.wait(list(self.handles), timeout=0.2):
                    if handle in self.handles:
                        self.collect(handle, *self.handles.pop(handle))
                for key, done in self.engine.progress():
                    r, k = map(int, key.split("-"))
                    # a report may arrive after its chunk's result (Dask events travel
                    # apart from results): it must not step the count back
                    if (r, k) in self.done_in_chunk and (r, k) not in self.collected:
                        self.done_in_chunk[r, k] = max(self.done_in_chunk[r, k], done)
                if on_progress is not None:
                    on_progress(self.frames_done())
        finally:
            for handle in list(self.handles):
                self.engine.cancel(handle)
        self.report.wall_seconds = time.perf_counter() - self.started
        self.report.finished_at = time.time()

    def collect(self, handle, r: int, k: int) -> None:
        outcome = self.report.outcomes[r]
        if outcome.status != "pending":
            return  # another chunk of this recording already failed
        try:
            result = self.engine.result(handle)
        except self.engine.retryable:
            if self.attempts[r, k] < MAX_ATTEMPTS:
                self.submit(r, k)
                return
            self.fail(r, f"chunk {k} lost its worker process {MAX_ATTEMPTS} times")
            return
        except (ValueError, OSError) as exc:  # the task's own error, e.g. unreadable frames
            self.fail(r, str(exc))
            return
        except Exception as exc:  # e.g. Dask's KilledWorker: the task killed workers again
            self.fail(r, f"{type(exc).__name__}: {exc}")
            return
        chunk = self.plans[r][k]
        self.done_in_chunk[r, k] = chunk.stop - chunk.start
        self.collected.add((r, k))
        self.results[r][k] = result
        self.report.task_fit_seconds += result.fit_seconds
        self.report.task_cpu_seconds += result.cpu_seconds
        self.report.task_thread_cpu_seconds += result.thread_cpu_seconds
        self.report.timings.append(replace(result, frames=[]))
        if all(x is not None for x in self.results[r]):
            self.review(r)

    def fail(self, r: int, error: str) -> None:
        for other, (r2, _) in list(self.handles.items()):
            if r2 == r:  # the recording's other chunks are not needed any more
                self.engine.cancel(other)
                del self.handles[other]
        self.finish(self.report.outcomes[r], "failed", error)

    def write(self, r: int) -> None:
        outcome, opts = self.report.outcomes[r], self.options
        try:
            frames, replaced = stitch(self.plans[r], self.results[r])
            content = file_content(
                outcome.recording,
                frames,
                opts["track"],
                opts["calibrate"],
                opts["settings"],
                self.rec_started,
            )
            write_fit_file(outcome.out, content)
            summary = content["summary"]
        except (ValueError, OSError) as exc:
            self.finish(outcome, "failed", str(exc))
            return
        outcome.summary, outcome.replaced_overlap_frames = summary, replaced
        self.report.frames_fitted += len(frames)
        self.results[r] = []  # the file holds them now
        self.finish(outcome, "fitted")
