"""The `handviz` command: thin wiring from arguments to the package's capabilities.

Each capability registers its own subcommands (``register(subparsers)`` in its ``commands``
module), so this file only lists them. A capability whose optional dependencies are missing
still shows its commands; running one says what to install.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subpackage modules that provide `register(subparsers)`; the order is the help's order
COMMAND_MODULES = (
    "handviz.viewer.commands",
    "handviz.api.commands",
    "handviz.fitting.commands",
    "handviz.depth.commands",
    "handviz.model.commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="handviz",
        description="The 21-parameter cylinder-cuboid hand: viewer, REST service, fitting, depth.",
    )
    from handviz import __version__

    parser.add_argument("--version", action="version", version=f"handviz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("handviz"):
                continue  # capability not built yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
