"""`courtside build-extension`: build the installable extension zips into dist/."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import extension_build as eb

NAME = "build-extension"
HELP = "Build the Blender extension zip(s), with the hidapi and OpenEXR wheels bundled."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--split-platforms", action="store_true",
        help="write one zip per platform holding only its wheels (default: one zip for all)",
    )
    parser.add_argument(
        "--platform", dest="platforms", action="append", choices=eb.ALL_PLATFORMS, metavar="P",
        help=f"platform to build for, repeatable (default: all of {', '.join(eb.ALL_PLATFORMS)})",
    )
    parser.add_argument(
        "--output-dir", type=Path, default=eb.OUTPUT_DIR,
        help="folder for the zips (default: dist/ in the repository)",
    )


def run(args: argparse.Namespace) -> int:
    try:
        zips = eb.build_extension(
            platforms=args.platforms or eb.ALL_PLATFORMS,
            output_dir=args.output_dir,
            split_platforms=args.split_platforms,
        )
    except eb.ExtensionBuildError as error:
        print(f"courtside build-extension: {error}", file=sys.stderr)
        return 1
    for built in zips:
        print(f"{built.path}  {built.size / 1e6:.2f} MB")
    return 0
