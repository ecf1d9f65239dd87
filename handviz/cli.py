"""The `handviz` command: thin wiring from arguments to the package's capabilities.

Each capability configures its own subcommands (a ``configure_<name>(parser)`` function in its
``commands`` module). This file lists them with their one line of help and imports only the
module of the command that runs, so ``handviz --help`` imports nothing of the package.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: command -> (its module, one line of help); the order is the help's order
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("handviz.viewer.commands", "start the web viewer (and the REST service beside it)"),
    "api": ("handviz.api.commands", "serve the REST service (forward kinematics over HTTP)"),
    "fit": ("handviz.cluster.commands", "fit the hand model to every frame of depth recordings"),
    "annotate": (
        "handviz.pipeline.commands",
        "set ground-truth poses of a recording's frames, propagate them by tracking, export",
    ),
    "synth": (
        "handviz.depth.commands",
        "write a synthetic Kinect recording of a scripted motion (with ground truth)",
    ),
    "record": (
        "handviz.depth.commands",
        "record frames from a source (sensor, recording, synthetic) to a .npz file",
    ),
    "model": ("handviz.model.commands", "print the parameters, joints and primitives of the model"),
    "mesh": (
        "handviz.animation.commands",
        "write the posed model as GLB, OBJ or PLY, or an animation as an animated GLB",
    ),
    "animation": (
        "handviz.animation.commands",
        "check a keyframe animation file and write its poses sampled at its fps",
    ),
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("handviz")
    except PackageNotFoundError:  # run from a checkout that is not installed
        return "unknown"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s own options are configured (its module imported)."""
    parser = argparse.ArgumentParser(
        prog="handviz",
        description="The 21-parameter cylinder-cuboid hand: viewer, REST service, fitting, depth.",
    )
    parser.add_argument("--version", action="version", version=f"handviz {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name == command:
            configure = getattr(importlib.import_module(module), f"configure_{name}")
            configure(p)
    return parser


def _command_word(argv: list[str]) -> str | None:
    """The first argument that names a command (options before it take no values)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_word(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, OSError) as exc:
        # bad input or an unreadable file: one clear line, no traceback
        print(f"handviz {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
