"""Batch fitting throughput: 1 and 2 workers, local process pool and Dask, engine overhead.

Goals (issue 7): 2 workers at least 1.8x one worker's frames per second on this 2-core machine;
engine overhead under 5% of the fitting time. Also: how much a recording fitted in chunks
(each starting with a global fit, stitched over the overlap) differs from one tracked straight
through, against the synthetic ground truth; and the per-frame costs the README's estimate for
a cluster of N machines uses.

What is measured, per run (the workers are warmed up first: imports, a first task):
- fitting: the CPU time of the threads that ran the tasks (``time.thread_time`` in the task:
  opening the recording and fitting its frames), per task;
- engine overhead: the CPU time of this process and all its children (driver, Dask scheduler
  and nannies, the workers' other threads, writing the fit files) that is not fitting, plus
  the gap between one task's end and the next task's start on a worker; per task, and as a
  share of the fitting time (the goal);
- where the workers' time went otherwise: the share of a core the tasks got (less than 100%
  when other processes run), and the idle time at the start and at the end of the run (the
  tail: one worker done, the other still on its last task).

The recordings are synthetic Kinect frames (handviz.depth.synthetic) fitted with the default
settings, one task a recording. The load average is printed beside the figures: on a shared
machine, other processes take cores from the workers and the frames per second drop.

Each engine runs 1 and 2 workers in turn, ``--repeats`` times; the speedup is the ratio of the
median frames per second (the median run's other figures are printed with it).

Run: python benchmarks/scale.py [--recordings 8] [--frames 24] [--engines local,dask] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from handviz.cluster.driver import fit_recordings  # noqa: E402
from handviz.cluster.engines import make_engine  # noqa: E402
from handviz.depth.recordings import save_recording  # noqa: E402
from handviz.depth.synthetic import synthesize  # noqa: E402
from handviz.fitting.settings import FitSettings  # noqa: E402

MOTIONS = ("open_to_fist", "pinch", "pointing", "wrist_rotation")
NYU_FRAMES = 80_000


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


# A CPU-bound loop with no memory traffic: what this machine gives two processes at once.
_SPIN = "import time\nt = time.perf_counter()\ns = 0\nfor i in range(12_000_000): s += i\n"


def machine_ceiling(repeats: int = 3) -> tuple[float, float, float]:
    """Seconds for the loop alone, then two copies at once (wall), and 2 * alone / pair: the
    speedup two workers could reach here if they shared nothing (best of ``repeats``)."""
    import subprocess

    def run(copies: int) -> float:
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(copies)]
        for proc in procs:
            proc.wait()
        return time.perf_counter() - t

    alone = min(run(1) for _ in range(repeats))
    pair = min(run(2) for _ in range(repeats))
    return alone, pair, 2 * alone / pair


def make_recordings(folder: Path, count: int, frames: int) -> list[Path]:
    paths = []
    for i in range(count):
        rec = synthesize(MOTIONS[i % len(MOTIONS)], frames, seed=i)
        path = folder / f"rec{i}.npz"
        save_recording(path, rec["depth"], rec["intrinsics"], rec["timestamps"], rec["theta"])
        paths.append(path)
    return paths


def warm_up(engine, path: Path) -> None:
    """One one-frame task a worker: imports and first-call costs out of the timed run."""
    options = {"track": True, "settings": FitSettings(), "calibrate": False}
    handles = [engine.submit(f"0-{k}", str(path), 0, 1, options) for k in range(engine.workers)]
    pending = set(handles)
    while pending:
        pending -= set(engine.wait(list(pending), timeout=1.0))
    for h in handles:
        engine.result(h)
    engine.progress()


def tree_cpu() -> tuple[float, float]:
    """CPU seconds this process (the driver; with Dask also its scheduler and nannies) and its
    children (workers, spawned helpers) have used."""
    import psutil

    me = psutil.Process()
    own = sum(me.cpu_times()[:2])
    children = 0.0
    for proc in me.children(recursive=True):
        try:
            t = proc.cpu_times()
        except psutil.Error:  # exited meanwhile
            continue
        children += t.user + t.system
    return own, children


def idle_seconds(report, workers: int) -> tuple[float, float, float]:
    """Worker time outside tasks, summed over workers: before the first task, between tasks
    (the engine's dispatch gaps), after the last task (the tail)."""
    by_worker: dict[str, list] = {}
    for t in report.timings:
        by_worker.setdefault(t.worker, []).append(t)
    head = gaps = tail = 0.0
    for tasks in by_worker.values():
        tasks.sort(key=lambda t: t.started_at)
        head += tasks[0].started_at - report.started_at
        gaps += sum(b.started_at - a.finished_at for a, b in zip(tasks, tasks[1:], strict=False))
        tail += report.finished_at - tasks[-1].finished_at
    head += (workers - len(by_worker)) * report.wall_seconds  # workers that got no task
    return head, gaps, tail


def timed_run(name: str, workers: int, recordings: list[Path], out: Path, **chunking) -> dict:
    engine = make_engine(name, workers)
    try:
        warm_up(engine, recordings[0])
        outs = [out / f"{name}-{workers}-{p.stem}.fits.json" for p in recordings]
        own_before, children_before = tree_cpu()
        report = fit_recordings(recordings, outs, engine, **chunking)
        own_after, children_after = tree_cpu()
        driver = own_after - own_before
        cpu = driver + children_after - children_before
    finally:
        engine.close()
    assert not report.failed, [o.error for o in report.failed]
    tasks, fitting = report.tasks, report.task_thread_cpu_seconds
    head, gaps, tail = idle_seconds(report, workers)
    overhead = (max(0.0, cpu - fitting) + gaps) / tasks
    worker_time = workers * report.wall_seconds
    return {
        "fps": report.frames_fitted / report.wall_seconds,
        "wall": report.wall_seconds,
        "tasks": tasks,
        "frames": report.frames_fitted,
        "fit_per_task": fitting / tasks,
        "overhead_per_task": overhead,
        "overhead_share": overhead / (fitting / tasks),
        # the part of it in the workers' processes: what a worker pays on a cluster whose
        # scheduler runs elsewhere
        "worker_overhead_share": max(0.0, cpu - driver - fitting) / fitting,
        "gap_per_task": gaps / tasks,
        "core_share": fitting / report.task_fit_seconds,
        "head_share": head / worker_time,
        "tail_share": tail / worker_time,
        # frames a second if the run's CPU time (fitting and the rest) were spread over
        # ``workers`` whole cores, idle as much as measured: an estimate for a quiet machine
        # (with 1 worker the engine's CPU would partly run on the other core: it is low there)
        "whole_core_fps": report.frames_fitted
        * workers
        * (1 - (head + gaps + tail) / worker_time)
        / max(cpu, fitting),
        "outs": outs,
    }


def describe(name: str, workers: int, r: dict) -> str:
    plural = "s" if workers > 1 else " "
    return (
        f"  {name:5s} {workers} worker{plural}: {r['fps']:6.2f} frames/s ({r['frames']} frames, "
        f"{r['tasks']} tasks, {r['wall']:.1f} s)   [{load()}]\n"
        f"      fitting {r['fit_per_task']:.3f} s CPU a task; engine overhead "
        f"{r['overhead_per_task'] * 1000:.1f} ms a task = {r['overhead_share']:.1%} of fitting "
        f"(goal < 5%; dispatch gap {r['gap_per_task'] * 1000:.1f} ms of it; in the workers' "
        f"processes {r['worker_overhead_share']:.1%})\n"
        f"      the tasks had {r['core_share']:.0%} of a core; workers idle "
        f"{r['head_share']:.1%} of the run before their first task, {r['tail_share']:.1%} "
        f"after their last"
    )


def frame_costs(outs: list[Path]) -> tuple[float, float]:
    """Median time of a chunk's first (global) frame and of a tracked frame, in seconds."""
    import json

    first, tracked = [], []
    for out in outs:
        frames = json.loads(out.read_text())["frames"]
        first.append(frames[0]["time_ms"] / 1000)
        tracked += [f["time_ms"] / 1000 for f in frames[1:] if "time_ms" in f]
    return float(np.median(first)), float(np.median(tracked))


def joint_errors(out: Path) -> np.ndarray:
    import json

    frames = json.loads(out.read_text())["frames"]
    return np.array([f["joint_error_mm"]["mean"] for f in frames if "joint_error_mm" in f])


def joints(out: Path) -> np.ndarray:
    import json

    frames = json.loads(out.read_text())["frames"]
    return np.array([list(f["joints"].values()) for f in frames])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recordings", type=int, default=8)
    ap.add_argument("--frames", type=int, default=24, help="frames a recording")
    ap.add_argument("--engines", default="local,dask")
    ap.add_argument("--chunk-test-frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3, help="runs of 1 and 2 workers, in turn")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, {load()}; shared with other work, figures are noisy")
    alone, pair, ceiling = machine_ceiling()
    print(
        f"machine ceiling: a pure-Python loop takes {alone:.2f} s alone, {pair:.2f} s as two "
        f"copies at once: two processes get {ceiling:.2f}x one (the bound for any engine)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        recordings = make_recordings(tmp, args.recordings, args.frames)
        print(f"{args.recordings} recordings x {args.frames} frames, whole recordings as tasks")
        costs = None
        for name in args.engines.split(","):
            # 1 and 2 workers in turn, --repeats times: this machine's speed drifts by a
            # quarter from one minute to the next, and a drift between the two runs of a single
            # pair moves their ratio as much; the medians of interleaved runs do not follow it
            runs: dict[int, list[dict]] = {1: [], 2: []}
            for _ in range(args.repeats):
                for workers in (1, 2):
                    r = timed_run(name, workers, recordings, tmp)
                    runs[workers].append(r)
                    print(describe(name, workers, r))
                    costs = costs or frame_costs(r["outs"])
            one, two = (sorted(runs[w], key=lambda r: r["fps"])[len(runs[w]) // 2] for w in (1, 2))
            speedup = two["fps"] / one["fps"]
            pairs = [b["fps"] / a["fps"] for a, b in zip(runs[1], runs[2], strict=True)]
            print(
                f"  {name:5s} median frames/s {one['fps']:.1f} (1 worker) and {two['fps']:.1f} "
                f"(2 workers) of {args.repeats} runs each; the pairs' ratios "
                + ", ".join(f"{x:.2f}" for x in pairs)
            )
            print(
                f"  {name:5s} speedup 2 vs 1 workers: {speedup:.2f}x (goal >= 1.8x); fitting "
                f"CPU a task {two['fit_per_task'] / one['fit_per_task'] - 1:+.1%} with 2 workers "
                f"(shared caches and memory), their share of a core {one['core_share']:.0%} -> "
                f"{two['core_share']:.0%}\n"
                f"        with whole cores (from the CPU times and idle shares, an estimate): "
                f"{one['whole_core_fps']:.1f} and {two['whole_core_fps']:.1f} frames/s, "
                f"{two['whole_core_fps'] / one['whole_core_fps']:.2f}x"
            )

        # chunked vs straight on one longer recording with ground truth
        n = args.chunk_test_frames
        rec = make_recordings(tmp / "", 1, n)[0].rename(tmp / "long.npz")
        straight = timed_run("local", 2, [rec], tmp / "straight", chunk_frames=0)
        chunked = timed_run("local", 2, [rec], tmp / "chunked", chunk_frames=10, overlap=4)
        e_straight, e_chunked = joint_errors(straight["outs"][0]), joint_errors(chunked["outs"][0])
        gap = np.linalg.norm(joints(straight["outs"][0]) - joints(chunked["outs"][0]), axis=2)
        print(
            f"chunked (10 frames, overlap 4) vs straight, {n} frames: mean joint error "
            f"{e_chunked.mean():.2f} vs {e_straight.mean():.2f} mm (difference "
            f"{e_chunked.mean() - e_straight.mean():+.2f} mm); the two fits' joints differ by "
            f"{gap.mean():.2f} mm on average, {gap.max():.2f} mm at most   [{load()}]"
        )

    t_global, t_track = costs
    print(f"per-frame costs (1 worker): global fit {t_global:.2f} s, tracked frame {t_track:.3f} s")
    for k in (300, 1000):
        per_frame = t_track + (t_global + 4 * t_track) / k
        core_hours = NYU_FRAMES * per_frame / 3600
        print(
            f"  NYU {NYU_FRAMES} frames, chunks of {k} (overlap 4): {per_frame * 1000:.0f} ms a "
            f"frame, {core_hours:.2f} core-hours; on N machines of c cores at the measured "
            f"efficiency: {core_hours * 60:.0f} / (N * c * efficiency) minutes"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
