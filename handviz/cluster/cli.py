"""The engine options of `handviz fit`, and running it on an engine with one progress bar."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from handviz.cluster.driver import Outcome, expand_recordings, fit_recordings
from handviz.cluster.engines import ENGINES, EngineError, make_engine

__all__ = ["add_options", "expand_recordings", "run_engine", "wants_engine"]

DEFAULT_CHUNK_FRAMES = 300
DEFAULT_OVERLAP = 4


def add_options(p: argparse.ArgumentParser) -> None:
    """Add --engine, --address, --workers, --resume, --chunk-frames, --overlap to `fit`."""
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


def wants_engine(args: argparse.Namespace) -> bool:
    """True if the options ask for the engines rather than the plain process pool."""
    return bool(args.engine or args.address or args.workers or args.resume or args.chunk_frames)


def run_engine(args: argparse.Namespace, recordings: list[str], outs: list[Path], options: dict):
    """Run `handviz fit` on an engine; returns the exit code (1 if anything was not fitted)."""
    from handviz.fitting.commands import _report

    engine_name = args.engine or ("dask" if args.address else "local")
    chunk_frames = DEFAULT_CHUNK_FRAMES if args.chunk_frames is None else args.chunk_frames
    try:
        engine = make_engine(engine_name, args.workers or args.jobs, args.address)
    except EngineError as exc:
        print(f"handviz fit: error: {exc}", file=sys.stderr)
        return 2
    bar = tqdm(total=0, unit="frame", desc=f"fit ({engine_name})", disable=args.quiet)

    def on_total(total: int) -> None:
        bar.total = total
        bar.refresh()

    def on_progress(done: int) -> None:
        if done != bar.n:
            bar.n = done
            bar.refresh()

    def on_outcome(o: Outcome) -> None:
        if o.status == "fitted":
            tqdm.write(_report(o.recording, o.out, o.summary))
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
            track=options["track"],
            settings=options["settings"],
            calibrate=options["calibrate"],
            max_frames=options["max_frames"],
            chunk_frames=chunk_frames,
            overlap=args.overlap,
            resume=args.resume,
            on_total=on_total,
            on_progress=on_progress,
            on_outcome=on_outcome,
        )
    finally:
        bar.close()
        engine.close()
    counts = {s: sum(o.status == s for o in report.outcomes) for s in ("fitted", "skipped")}
    failed = report.failed
    rate = report.frames_fitted / report.wall_seconds if report.wall_seconds else 0.0
    print(
        f"{counts['fitted']} fitted, {counts['skipped']} skipped, {len(failed)} failed: "
        f"{report.frames_fitted} frames in {report.wall_seconds:.1f} s ({rate:.1f} frames/s) "
        f"on {engine_name} with {engine.workers} workers"
    )
    if failed:
        print(
            "not fitted: " + ", ".join(o.recording for o in failed),
            file=sys.stderr,
        )
    return 1 if failed else 0
