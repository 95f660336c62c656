"""Entry point of the `courtside` command (console script and `python -m courtside`).

Each sub-command lives in `courtside/commands/<name>.py` and exposes `NAME`, `HELP`,
`add_arguments(parser)` and `run(args) -> int`. Commands that need Blender import `bpy` inside
`run`, so `courtside inspect` starts in milliseconds.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# Order is the order shown in --help.
COMMANDS = ("demo", "inspect", "import_library", "analyze", "train", "synthesize", "evaluate", "bake", "retarget", "build_extension")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="courtside",
        description="Courtside: basketball animation with local motion phases, from the command line.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in COMMANDS:
        module = importlib.import_module(f".commands.{module_name}", __package__)
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("courtside: interrupted", file=sys.stderr)
        return 130
