"""`handviz fit RECORDING... [--out ...] [--no-track] [--engine ...]`: a fit file a recording.

Every run goes through one driver (:func:`handviz.cluster.driver.fit_recordings`) on one of the
engines: without engine options, whole recordings on a pool of local processes (one per
recording, at most one per CPU; a single one runs in this process); with ``--engine``,
``--address``, ``--workers``, ``--resume`` or ``--chunk-frames``, chunks of recordings on the
local pool or a Dask cluster. One progress bar counts the frames of all recordings.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from handviz.cluster.engines import ENGINES

DEFAULT_CHUNK_FRAMES = 300
DEFAULT_OVERLAP = 4


def configure_fit(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Fit the 21 parameters to every frame of each recording and write one fit file (JSON) "
        "per recording. Where a recording has ground truth, print the mean joint error (all "
        "joints, and fingertips alone)."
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
    p.add_argument(
        "--side",
        choices=("right", "left", "auto"),
        default="auto",
        help="the hand: right, left, or auto (default: where a fit starts from no pose, both "
        "are fitted and the one the frame agrees with better is kept)",
    )
    p.add_argument(
        "--hand-at",
        type=_pixel,
        metavar="U,V",
        help="the pixel where the hand is in the first frame (of each chunk); later frames "
        "follow it (for a frame where the hand is not what segmentation finds first)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    g = p.add_argument_group("engines (chunked fitting on a process pool or a cluster)")
    g.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="local: a process pool on this machine; dask: a Dask cluster (pip install "
        "'handviz[cluster]'), a local one for the run unless --address is given",
    )
    g.add_argument("--address", metavar="ADDR", help="join the Dask scheduler at tcp://HOST:PORT")
    g.add_argument(
        "--workers", type=int, metavar="N", help="worker processes (default: one per CPU)"
    )
    g.add_argument(
        "--resume", action="store_true", help="skip recordings whose fit file is complete"
    )
    g.add_argument(
        "--chunk-frames",
        type=int,
        metavar="K",
        help=f"split recordings into chunks of at most K frames (as equal as they can be), "
        f"fitted in parallel and stitched (default with an engine: {DEFAULT_CHUNK_FRAMES}; "
        "0: whole recordings)",
    )
    g.add_argument(
        "--overlap",
        type=int,
        default=DEFAULT_OVERLAP,
        metavar="V",
        help=f"each chunk starts V frames early to settle tracking (default {DEFAULT_OVERLAP})",
    )
    p.set_defaults(func=run)


def _pixel(text: str) -> tuple[float, float]:
    try:
        u, v = (float(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a pixel U,V (two numbers), got {text!r}"
        ) from None
    return u, v


def wants_engine(args: argparse.Namespace) -> bool:
    """True if the options ask for the engines rather than the plain process pool."""
    return bool(args.engine or args.address or args.workers or args.resume or args.chunk_frames)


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


def report_line(path: str, out: Path, summary: dict) -> str:
    """The line printed for a fitted recording."""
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
        truth = summary.get("truth", {})
        against = [f"{truth['annotation']} annotated poses"] if truth.get("annotation") else []
        if truth.get("recording"):
            against.append(f"{truth['recording']} of the recording's poses")
        if against:
            line += f" (against {' and '.join(against)})"
    if summary.get("fitted"):
        verdicts = ", ".join(f"{n} {v}" for v, n in summary["verdicts"].items())
        sides = ", ".join(f"{n} {s}" for s, n in summary["sides"].items() if n)
        line += f"; {verdicts} ({sides} hand)"
    return line + f" -> {out}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from handviz.cluster.driver import expand_recordings, fit_recordings
    from handviz.cluster.engines import EngineError, InlineEngine, make_engine
    from handviz.fitting import FitSettings

    recordings = expand_recordings(list(args.recordings))  # a folder: its recordings
    for rec in recordings:
        if not Path(rec).exists():
            raise ValueError(f"recording {rec} does not exist")
    for name in ("jobs", "max_frames"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be at least 1, got {value}")
    folder_given = recordings != list(args.recordings)  # then --out is a folder
    outs = output_paths(recordings, args.out + os.sep if args.out and folder_given else args.out)
    if wants_engine(args):
        engine_name = args.engine or ("dask" if args.address else "local")
        chunk_frames = DEFAULT_CHUNK_FRAMES if args.chunk_frames is None else args.chunk_frames
        workers = args.workers or args.jobs
    else:  # whole recordings, a process each (none of its own for one)
        engine_name, chunk_frames = "local", 0
        workers = args.jobs or min(len(recordings), os.cpu_count() or 1)
    try:
        if engine_name == "local" and workers == 1 and not wants_engine(args):
            engine = InlineEngine()
        else:
            engine = make_engine(engine_name, workers, args.address)
    except EngineError as exc:
        print(f"handviz fit: error: {exc}", file=sys.stderr)
        return 2
    bar = None

    def on_total(total: int) -> None:
        nonlocal bar  # only once there is something to count: no empty bar around an error
        if total > 0 and not args.quiet:
            bar = tqdm(total=total, unit="frame", desc=f"fit ({engine_name})")

    def on_progress(done: int) -> None:
        if bar is not None and done != bar.n:
            bar.n = done
            bar.refresh()

    def on_outcome(o) -> None:
        if o.status == "fitted":
            tqdm.write(report_line(o.recording, o.out, o.summary))
        elif o.status == "skipped":
            tqdm.write(f"{o.recording}: {o.out} is complete, skipped (--resume)")
        else:
            named = o.error.startswith(str(o.recording))  # RecordingError names the file
            message = o.error if named else f"{o.recording}: {o.error}"
            tqdm.write(f"handviz fit: error: {message}", file=sys.stderr)

    try:
        report = fit_recordings(
            recordings,
            outs,
            engine,
            track=not args.no_track,
            settings=FitSettings(),
            calibrate=args.calibrate,
            max_frames=args.max_frames,
            sensor=args.sensor,
            hand_at=args.hand_at,
            side=args.side,
            chunk_frames=chunk_frames,
            overlap=args.overlap,
            resume=args.resume,
            on_total=on_total,
            on_progress=on_progress,
            on_outcome=on_outcome,
        )
    finally:
        if bar is not None:
            bar.close()
        engine.close()
    failed = report.failed
    if wants_engine(args):
        counts = {s: sum(o.status == s for o in report.outcomes) for s in ("fitted", "skipped")}
        rate = report.frames_fitted / report.wall_seconds if report.wall_seconds else 0.0
        print(
            f"{counts['fitted']} fitted, {counts['skipped']} skipped, {len(failed)} failed: "
            f"{report.frames_fitted} frames in {report.wall_seconds:.1f} s ({rate:.1f} frames/s) "
            f"on {engine_name} with {engine.workers} workers"
        )
    if failed:
        print("not fitted: " + ", ".join(o.recording for o in failed), file=sys.stderr)
    return 1 if failed else 0
