"""`handviz annotate RECORDING ...`: the ground-truth poses of a recording's frames.

The annotations live beside the recording in ``NAME.poses.json``
(:mod:`handviz.pipeline.annotations`). One run does, in this order, what its options ask:
``--from FITS`` (annotate the frames a fit file fitted), ``--set FRAME POSE``, ``--remove``,
``--accept`` (fitted poses become annotations), ``--propagate FROM|all`` (track from annotated
frames, :mod:`handviz.pipeline.propagation`), ``--export OUT.npz``
(:mod:`handviz.pipeline.export`); then, or when nothing else was asked, it lists the frames'
states.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

from handviz.pipeline.annotations import (
    SIDES,
    STATES,
    AnnotationError,
    Annotations,
    check_frame,
    frame_ranges,
    parse_frames,
    poses_from_fit_file,
)
from handviz.pipeline.export import FILL_SOURCES, export_annotated
from handviz.pipeline.propagation import propagate, propagate_all


def configure_annotate(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Set ground-truth poses of a recording's frames (kept in NAME.poses.json beside it), "
        "fill the frames between them by tracking, and export the recording with them as its "
        "theta. handviz fit measures its joint errors against them. Without an action, list "
        "the frames' states."
    )
    p.add_argument("recording", metavar="RECORDING", help="recording file or folder")
    p.add_argument(
        "--sensor",
        metavar="NAME",
        help="camera of an image folder without intrinsics.json (sr305, kinect_v1, nyu)",
    )
    p.add_argument(
        "--from",
        dest="from_fits",
        metavar="FITS.json",
        help="annotate the frames a fit file of this recording fitted (handviz fit); "
        "replaces their annotations (the history keeps them)",
    )
    p.add_argument(
        "--ok-only", action="store_true", help="with --from: only frames whose verdict is ok"
    )
    p.add_argument(
        "--set",
        nargs=2,
        action="append",
        metavar=("FRAME", "POSE"),
        help="annotate a frame with a pose: a pose JSON file or a preset's name (repeatable)",
    )
    p.add_argument("--side", choices=SIDES, default="right", help="the hand of --set poses")
    p.add_argument("--remove", metavar="FRAMES", help="remove annotations (e.g. 3, 3-7, 0,4)")
    p.add_argument(
        "--accept",
        metavar="FRAMES",
        help="make the fitted poses of frames (whose verdict is ok) their annotations",
    )
    p.add_argument(
        "--propagate",
        metavar="FROM",
        help="track from the annotated frame FROM to the next annotated frame (fitting a "
        "stretch with annotations at both ends from both, the better fit kept), or until a "
        "fit is doubtful; 'all': every stretch. Ctrl-C stops it and keeps what was fitted",
    )
    p.add_argument(
        "--backwards", action="store_true", help="with --propagate FROM: towards frame 0"
    )
    p.add_argument(
        "--export",
        metavar="OUT.npz",
        type=Path,
        help="write a copy of the recording with the annotations as its theta; frames without "
        "an annotation are refused (named) unless --fill says where to take their poses",
    )
    p.add_argument(
        "--fill",
        action="append",
        choices=FILL_SOURCES,
        default=[],
        help="with --export: poses for frames without an annotation, from their fitted pose "
        "(verdict ok) or the recording's own theta; repeat for a second choice",
    )
    p.add_argument("--list", action="store_true", help="list the frames' states at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from handviz.depth.recordings import open_recording
    from handviz.model.commands import resolve_pose
    from handviz.model.presets import preset_theta

    recording = open_recording(args.recording, sensor=args.sensor)
    n = len(recording)
    store = Annotations.beside(args.recording, n)
    name = Path(args.recording).name
    # every argument checked before anything is written
    sets = [(parse_frames(frame, n, name), resolve_pose(pose)) for frame, pose in args.set or []]
    remove = parse_frames(args.remove, n, name) if args.remove else None
    accept = parse_frames(args.accept, n, name) if args.accept else None
    start = _propagation_start(args.propagate, n, name) if args.propagate else None
    if args.export is not None and args.export.suffix != ".npz":
        raise AnnotationError(f"--export {args.export}: the copy is a native recording (.npz)")
    if args.from_fits:
        found = poses_from_fit_file(args.from_fits, args.recording, n, ok_only=args.ok_only)
        replaced = sorted(found.poses.keys() & store.annotations().keys())
        store.set_many(found.poses, side=found.sides, source="fit file", detail=args.from_fits)
        line = f"annotated {len(found.poses)} frames from {args.from_fits}"
        if found.not_ok:
            line += f"; left out, verdict not ok: {frame_ranges(found.not_ok)}"
        if found.without_fit:
            line += f"; without a fit: {frame_ranges(found.without_fit)}"
        if replaced:
            line += f"; replaced the annotations of {frame_ranges(replaced)} (kept in the history)"
        print(line)
    if sets:
        poses = {}
        for frames, value in sets:
            for i in frames:
                # a preset bends the fingers of the frame's pose where it has one
                poses[i] = preset_theta(value, store.pose(i)) if isinstance(value, str) else value
        store.set_many(poses, side=args.side, detail="command line")
        print(f"annotated frames {frame_ranges(poses)} ({args.side} hand)")
    if remove is not None:
        gone = store.remove(remove)
        print(f"removed the annotations of {frame_ranges(gone) or 'no frames (none there)'}")
    if accept is not None:
        made = store.accept(accept)
        print(f"accepted the fitted poses of {frame_ranges(a.index for a in made)}")
    if start is not None:
        _propagate(args, store, recording, start)
    if args.export:
        print(export_annotated(recording, store, args.export, fill=args.fill).message())
    acted = args.from_fits or sets or remove or accept or start is not None or args.export
    if args.list or not acted:
        print(listing(store, name))
    return 0


def _propagation_start(text: str, n_frames: int, name: str) -> int | str:
    """``--propagate``'s frame, or "all"."""
    if text == "all":
        return text
    try:
        start = int(text)
    except ValueError:
        raise AnnotationError(f"--propagate takes a frame number or 'all', got {text!r}") from None
    return check_frame(start, n_frames, "--propagate: ", name)


def _propagate(args, store, recording, start: int | str) -> None:
    from tqdm import tqdm

    stop = threading.Event()
    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if args.quiet:
            return
        if bar is None:
            bar = tqdm(total=total, unit="fit", desc="propagate")
        bar.total, bar.n = total, done
        bar.refresh()

    def interrupted(signum, frame) -> None:  # stop after this frame, keep what was fitted
        stop.set()

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, interrupted) if main_thread else None
    try:
        if start == "all":
            results = propagate_all(store, recording, progress=progress, stop=stop)
        else:
            results = [
                propagate(
                    store, recording, start, backwards=args.backwards, progress=progress, stop=stop
                )
            ]
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)
        if bar is not None:
            bar.close()
    for result in results:
        print(result.message())
    if stop.is_set():
        print("stopped (Ctrl-C): the frames fitted so far are kept")


def listing(store, name: str) -> str:
    """The frames' states in runs: ``frames 0-3  annotated`` and the counts."""
    states = store.states()
    lines = [f"{name}: {len(states)} frames; annotations in {store.path}"]
    counts = ", ".join(f"{states.count(s)} {s}" for s in STATES)
    run_start = 0
    for i in range(1, len(states) + 1):
        if i == len(states) or states[i] != states[run_start]:
            span = f"{run_start}" if i - 1 == run_start else f"{run_start}-{i - 1}"
            lines.append(f"  frames {span:>11}  {states[run_start]}")
            run_start = i
    return "\n".join([*lines, f"  ({counts})"])
