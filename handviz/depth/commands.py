"""`handviz synth` (write a synthetic recording) and `handviz record` (any source to a file)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def configure_synth(p: argparse.ArgumentParser) -> None:
    from handviz.depth.synthetic import DEFAULT_MOTION, MOTIONS

    p.description = (
        "Render a scripted motion of the model as Kinect v1 depth frames and write a native "
        "recording (.npz) with the ground-truth poses."
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument("--motion", choices=sorted(MOTIONS), default=DEFAULT_MOTION)
    what.add_argument(
        "--animation",
        type=Path,
        metavar="FILE",
        help="a keyframe animation (JSON) instead: its frames at its fps over its duration",
    )
    p.add_argument("--frames", type=_positive_int, help="number of frames (90)")
    p.add_argument("--seed", type=int, default=0, help="seed of the motion and the noise (0)")
    p.add_argument("--fps", type=_positive_float, help="frame rate (30)")
    p.add_argument("--no-noise", action="store_true", help="exact depth, no sensor effects")
    p.add_argument(
        "--no-wall", action="store_true", help="no wall behind (0 = no reading there; smaller)"
    )
    what.add_argument(
        "--scene",
        choices=["random"],
        help="instead of a motion: a random scene a frame (arm directions, hand orientations, "
        "right and left hands, bodies, held objects, tables with clutter, head-mounted views), "
        "with per-pixel labels",
    )
    p.add_argument(
        "--sensor",
        default="kinect_v1",
        help="the camera of --scene random: kinect_v1, sr305 or azure (default kinect_v1)",
    )
    p.add_argument("--out", type=Path, required=True, help="output file, .npz")
    p.set_defaults(func=run_synth)


def configure_record(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Record from SOURCE: kinect, realsense, k4a, synthetic[:MOTION], or a recording (.npz, "
        "a PNG folder, NYU frames, .ply/.pcd). Stops after --frames or --seconds, at the end "
        "of a recording, or on Ctrl-C; what was recorded is saved."
    )
    p.add_argument("source", help="kinect | realsense | k4a | synthetic[:MOTION] | PATH")
    p.add_argument("--out", type=Path, required=True, help="output file, .npz")
    p.add_argument("--frames", type=_positive_int, help="stop after this many frames")
    p.add_argument("--seconds", type=_positive_float, help="stop after this many seconds")
    p.add_argument("--realtime", action="store_true", help="play a recording at its own pace")
    p.add_argument("--sensor", help="for image folders without intrinsics.json: sr305, kinect_v1")
    p.add_argument("--intrinsics", type=_intrinsics, metavar="FX,FY,CX,CY[,W,H]")
    p.add_argument("--depth-unit", type=_positive_float, metavar="MM", help="mm per raw unit")
    p.add_argument("--seed", type=int, help="seed of a synthetic source")
    p.set_defaults(func=run_record)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _intrinsics(text: str):
    from handviz.depth.camera import Intrinsics

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected FX,FY,CX,CY[,W,H] numbers, got {text}"
        ) from None
    if len(values) == 4:
        return values
    if len(values) == 6:
        try:
            return Intrinsics(*values[:4], int(values[4]), int(values[5]))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    raise argparse.ArgumentTypeError(f"expected 4 or 6 values FX,FY,CX,CY[,W,H], got {text}")


def _progress(total: int | None, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, dynamic_ncols=True)


def run_synth(args) -> int:
    from handviz import __version__
    from handviz.depth.recordings import save_recording
    from handviz.depth.synthetic import KinectNoise, synthesize

    if args.scene == "random":
        return _run_random_scenes(args, __version__)

    effects = KinectNoise(wall_mm=None) if args.no_wall else KinectNoise()
    if args.no_noise:
        effects = effects.sensor_free()
    motion, model, name = _synth_motion(args)
    with _progress(args.frames, f"synth {name}") as bar:
        out = synthesize(
            motion,
            args.frames,
            args.seed,
            noise=effects,
            fps=args.fps,
            model=model,
            progress=bar.update,
        )
    meta = {
        "generator": f"handviz {__version__} synth",
        "command": _command_line(args),
        "motion": name,
        "seed": args.seed,
        "noise": not args.no_noise,
        "wall_mm": effects.wall_mm,
    }
    if model is not None:
        meta["side"] = model.side  # the hand the ground truth is of
    path = save_recording(args.out, **out, meta=meta)
    print(f"wrote {path}: {args.frames} frames of {name}, {_size(path)}")
    return 0


def _run_random_scenes(args, version: str) -> int:
    from handviz.depth.recordings import save_recording
    from handviz.depth.scenes import SENSORS, scene_recording

    if args.sensor not in SENSORS:
        raise ValueError(f"unknown --sensor {args.sensor!r}; sensors are {', '.join(SENSORS)}")
    args.frames = 90 if args.frames is None else args.frames
    args.fps = 30.0 if args.fps is None else args.fps
    with _progress(args.frames, "synth random scenes") as bar:
        out = scene_recording(args.frames, args.seed, args.sensor, args.fps, progress=bar.update)
    scenes = out.pop("scenes")
    meta = {
        "generator": f"handviz {version} synth",
        "command": f"handviz synth --scene random --frames {args.frames} --seed {args.seed} "
        f"--sensor {args.sensor} --out {args.out.name}",
        "scene": "random",
        "seed": args.seed,
        "sensor": args.sensor,
        "frames": scenes,
    }
    path = save_recording(args.out, **out, meta=meta)
    kinds = sorted({s["kind"] for s in scenes})
    print(f"wrote {path}: {args.frames} random scenes ({', '.join(kinds)}), {_size(path)}")
    return 0


def _synth_motion(args):
    """What to render: (a motion's name or the poses, the model, a name for the messages).
    Fills in ``args.frames`` and ``args.fps``: the defaults, or an animation's own."""
    if args.animation is None:
        args.frames = 90 if args.frames is None else args.frames
        args.fps = 30.0 if args.fps is None else args.fps
        return args.motion, None, args.motion
    from handviz.animation import load_animation
    from handviz.model import HandModel

    if args.frames is not None or args.fps is not None:
        raise ValueError("--frames and --fps come from the animation (its duration and fps)")
    animation = load_animation(args.animation)
    poses = animation.frames()
    args.frames, args.fps = len(poses), animation.fps
    return poses, HandModel(side=animation.side), args.animation.name


def _command_line(args) -> str:
    if args.animation is not None:  # its frames and fps are its own
        parts = [f"handviz synth --animation {args.animation.name} --seed {args.seed}"]
    else:
        parts = [f"handviz synth --motion {args.motion} --frames {args.frames} --seed {args.seed}"]
        if args.fps != 30.0:
            parts.append(f"--fps {args.fps:g}")
    if args.no_noise:
        parts.append("--no-noise")
    if args.no_wall:
        parts.append("--no-wall")
    parts.append(f"--out {args.out.name}")
    return " ".join(parts)


def _size(path: Path) -> str:
    return f"{path.stat().st_size / 1e6:.1f} MB"


def run_record(args) -> int:
    from handviz.depth.recordings import save_recording
    from handviz.depth.sources import SENSOR_SOURCES, SourceError, open_source

    if args.out.suffix != ".npz":
        raise ValueError(f"{args.out}: the output must be a .npz file")
    name = args.source.lower()
    opts: dict = {}
    if name in SENSOR_SOURCES:
        pass
    elif name == "synthetic" or name.startswith("synthetic:"):
        opts.update(realtime=args.realtime, loop=False)
        if args.seed is not None:
            opts["seed"] = args.seed
        if args.frames:
            opts["n_frames"] = args.frames
    else:
        opts.update(realtime=args.realtime, loop=False)
        for key, value in (
            ("sensor", args.sensor),
            ("intrinsics", args.intrinsics),
            ("depth_unit_mm", args.depth_unit),
        ):
            if value is not None:
                opts[key] = value
    try:
        source = open_source(args.source, **opts)
    except SourceError as exc:
        print(f"handviz record: error: {exc}", file=sys.stderr)
        return 2
    total = args.frames or (len(source.recording) if hasattr(source, "recording") else None)
    depth, stamps, thetas = [], [], []
    interrupted = False
    with _progress(total, f"record {args.source}") as bar:
        try:
            for frame in source:
                if (
                    args.seconds is not None
                    and stamps
                    and frame.timestamp - stamps[0] >= args.seconds
                ):
                    break
                depth.append(np.clip(np.rint(frame.depth), 0, 65535).astype(np.uint16))
                stamps.append(frame.timestamp)
                thetas.append(frame.theta)
                bar.update(1)
                if args.frames and len(depth) >= args.frames:
                    break
        except KeyboardInterrupt:
            interrupted = True
        finally:
            source.close()
    if source.error is not None:
        print(f"handviz record: the stream ended early: {source.error}", file=sys.stderr)
    if not depth:
        print("handviz record: error: no frames recorded", file=sys.stderr)
        return 1
    theta = None if any(t is None for t in thetas) else np.stack(thetas)
    times = np.asarray(stamps) - stamps[0]
    meta = {"source": args.source, "frames": len(depth)}
    path = save_recording(args.out, np.stack(depth), source.intrinsics, times, theta, meta=meta)
    note = " (stopped by Ctrl-C)" if interrupted else ""
    print(f"wrote {path}: {len(depth)} frames{note}, {_size(path)}")
    return 1 if source.error is not None else 0
