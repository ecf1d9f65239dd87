"""`handviz mesh` (a pose as GLB, OBJ or PLY, or an animation as an animated GLB) and
`handviz animation` (check an animation file, write its sampled poses).

The mesh command lives here, above the model, so that the model does not import animations:
``--pose`` is handled by :mod:`handviz.model.commands` as it is, ``--animation`` here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from handviz.model import commands as model_commands


def configure_mesh(p: argparse.ArgumentParser) -> None:
    model_commands.configure_mesh(p)  # --pose, --geometry, --clamp, --out
    p.add_argument(
        "--animation",
        type=Path,
        metavar="FILE",
        help="a keyframe animation (JSON) instead of a pose: written as an animated .glb",
    )
    p.set_defaults(func=run_mesh)


def configure_animation(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Check a keyframe animation file and print its keys; with --out, write its poses "
        "sampled at its fps (.npz: theta (N, 21) and times (N,); .json: the same, name-keyed). "
        "For an animated GLB use `handviz mesh --animation FILE --out X.glb`."
    )
    p.add_argument("file", type=Path, help="the animation (JSON)")
    p.add_argument("--out", type=Path, help="write the sampled poses: .npz or .json")
    p.set_defaults(func=run_animation)


def _geometry(args):
    from handviz.model import HandGeometry

    return HandGeometry.load(args.geometry) if args.geometry else None


def run_mesh(args) -> int:
    if args.animation is None:
        return model_commands.run_mesh(args)
    from handviz.animation.file import load_animation
    from handviz.animation.gltf import sample_times, save_glb
    from handviz.model import HandModel

    if args.pose is not None or args.clamp:
        raise ValueError("--pose and --clamp are for one pose; --animation takes neither")
    if args.out.suffix.lower() != ".glb":
        raise ValueError(
            f"{args.out}: an animation is written as an animated glTF binary (.glb); OBJ and "
            "PLY hold no animation (`handviz animation FILE --out X.npz` writes the poses)"
        )
    animation = load_animation(args.animation)
    model = HandModel(_geometry(args), animation.side)
    path = save_glb(animation, args.out, model)
    print(
        f"wrote {path}: {len(model.primitives())} animated nodes, "
        f"{len(sample_times(animation))} samples over {animation.duration:g} s "
        f"({animation.side} hand), {path.stat().st_size / 1e6:.2f} MB"
    )
    return 0


def run_animation(args) -> int:
    from handviz.animation.file import load_animation
    from handviz.animation.samples import save_samples

    animation = load_animation(args.file)
    print(
        f"{args.file}: {len(animation)} keys over {animation.duration:g} s, "
        f"{animation.fps:g} fps ({len(animation.frame_times())} frames), {animation.side} hand"
    )
    print(f"  keys at {', '.join(f'{t:g}' for t in animation.times)} s")
    if args.out is not None:
        path = save_samples(animation, args.out)
        print(f"wrote {path}: {len(animation.frame_times())} poses")
    return 0
