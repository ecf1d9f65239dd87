"""`handviz fit RECORDING... [--out ...] [--no-track]`: fit recordings, one file each.

Several recordings are fitted in parallel processes (one task each: :func:`fit_recording`), with
one progress bar per recording.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from handviz.fitting.recording import fit_recording, write_fit_file
from handviz.fitting.settings import FitSettings


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="fit the hand model to every frame of depth recordings",
        description="Fit the 21 parameters to every frame of each recording and write one fit "
        "file (JSON) per recording. Where a recording has ground truth, print the mean joint "
        "error (all joints, and fingertips alone).",
    )
    p.add_argument(
        "recordings", nargs="+", metavar="RECORDING_OR_FOLDER", help="recording file or folder"
    )
    p.add_argument(
        "--out",
        metavar="PATH",
        help="the fit file (one recording) or a folder for them (several); "
        "default: RECORDING-NAME.fits.json in the current folder",
    )
    p.add_argument(
        "--no-track",
        action="store_true",
        help="fit each frame on its own, from no initial pose (no tracking)",
    )
    p.add_argument(
        "--calibrate", action="store_true", help="calibrate the hand's scale on the first frame"
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="parallel processes (default: one per recording, at most the number of CPUs)",
    )
    p.add_argument(
        "--sensor",
        metavar="NAME",
        help="camera of image folders without intrinsics.json (sr305, kinect_v1, nyu)",
    )
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="fit the first N")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    from handviz.cluster.cli import add_options  # --engine, --resume, --chunk-frames, ...

    add_options(p)
    p.set_defaults(func=run)


def output_paths(recordings: list[str], out: str | None) -> list[Path]:
    """Where each recording's fit file goes; names made unique when stems repeat."""
    names, seen = [], {}
    for rec in recordings:
        stem = Path(rec.rstrip("/")).stem or "recording"
        n = seen.get(stem, 0)
        seen[stem] = n + 1
        names.append(f"{stem}.fits.json" if n == 0 else f"{stem}-{n + 1}.fits.json")
    if out is None:
        return [Path(name) for name in names]
    target = Path(out)
    if len(recordings) == 1 and not (target.is_dir() or out.endswith(("/", os.sep))):
        return [target]
    if target.exists() and not target.is_dir():
        raise ValueError(f"--out {out} is a file; with several recordings it must be a folder")
    return [target / name for name in names]


def _task(path: str, out: str, options: dict, queue, slot: int) -> dict:
    def progress(done: int, total: int) -> None:
        if queue is not None:
            queue.put((slot, done, total))

    content = fit_recording(path, progress=progress, **options)
    write_fit_file(out, content)
    return content["summary"]


def _error(path: str, exc: Exception) -> str:
    text = str(exc)
    return f"handviz fit: error: {text}" if path in text else f"handviz fit: error: {path}: {text}"


def _report(path: str, out: Path, summary: dict) -> str:
    line = f"{path}: {summary['fitted']}/{summary['frames']} frames fitted"
    if "residual_mm" in summary:
        line += (
            f", residual mean {summary['residual_mm']['mean']:.2f} mm"
            f" (median {summary['residual_mm']['median']:.2f}),"
            f" {summary['time_ms']['median']:.1f} ms a frame"
        )
    if "joint_error_mm" in summary:
        e = summary["joint_error_mm"]
        line += f"; mean joint error {e['mean']:.2f} mm, fingertips {e['fingertips']:.2f} mm"
    return line + f" -> {out}"


def run(args: argparse.Namespace) -> int:
    from handviz.cluster import cli as engines

    recordings = engines.expand_recordings(list(args.recordings))  # a folder: its recordings
    for rec in recordings:
        if not Path(rec).exists():
            raise ValueError(f"recording {rec} does not exist")
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {args.jobs}")
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be at least 1, got {args.max_frames}")
    folder_given = recordings != list(args.recordings)  # then --out is a folder
    outs = output_paths(recordings, args.out + os.sep if args.out and folder_given else args.out)
    options = {
        "track": not args.no_track,
        "calibrate": args.calibrate,
        "settings": FitSettings(),
        "max_frames": args.max_frames,
        "sensor": args.sensor,
    }
    if engines.wants_engine(args):
        return engines.run_engine(args, recordings, outs, options)
    jobs = args.jobs or min(len(recordings), os.cpu_count() or 1)
    bars = [
        tqdm(total=None, desc=Path(r).name, position=i, unit="frame", disable=args.quiet)
        for i, r in enumerate(recordings)
    ]
    failed = 0
    try:
        if jobs == 1 or len(recordings) == 1:
            for i, (rec, out) in enumerate(zip(recordings, outs, strict=True)):
                failed += _run_one(rec, out, options, bars[i], args.quiet)
        else:
            failed = _run_parallel(recordings, outs, options, bars, jobs, args.quiet)
    finally:
        for bar in bars:
            bar.close()
    return 1 if failed else 0


def _run_one(rec: str, out: Path, options: dict, bar, quiet: bool) -> int:
    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        content = fit_recording(rec, progress=progress, **options)
        write_fit_file(out, content)
    except (ValueError, OSError) as exc:
        print(_error(rec, exc), file=sys.stderr)
        return 1
    tqdm.write(_report(rec, out, content["summary"]))
    return 0


def _run_parallel(recordings, outs, options, bars, jobs: int, quiet: bool) -> int:
    ctx = multiprocessing.get_context("spawn")
    failed = 0
    with ctx.Manager() as manager:
        queue = manager.Queue()
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = {
                pool.submit(_task, rec, str(out), options, queue, i): i
                for i, (rec, out) in enumerate(zip(recordings, outs, strict=True))
            }
            pending = set(futures)
            while pending:
                while not queue.empty():
                    slot, done, total = queue.get()
                    bars[slot].total = total
                    bars[slot].n = done
                    bars[slot].refresh()
                finished = [f for f in pending if f.done()]
                for f in finished:
                    pending.discard(f)
                    i = futures[f]
                    try:
                        summary = f.result()
                    except (ValueError, OSError) as exc:
                        print(_error(recordings[i], exc), file=sys.stderr)
                        failed += 1
                    else:
                        tqdm.write(_report(recordings[i], outs[i], summary))
                if pending:
                    try:
                        slot, done, total = queue.get(timeout=0.2)
                    except Exception:  # queue.Empty through the manager proxy
                        continue
                    bars[slot].total = total
                    bars[slot].n = done
                    bars[slot].refresh()
    return failed
