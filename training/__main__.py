"""`python -m training DATASET --out RUN [--resume] [--device cuda] ...` (also under torchrun)."""
from __future__ import annotations

import argparse
import sys

from addon.core.errors import CourtsideError

from .config import add_arguments, config_from_args
from .dataset import dataset_from_args


def run(args) -> int:
    """Build the dataset if asked (--library), train, export; shared by both command lines."""
    try:
        args.dataset = dataset_from_args(args) or args.dataset
        config = config_from_args(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    from .train import train  # torch is imported here, after the arguments are checked

    try:
        result = train(config, resume=args.resume)
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted: `--resume` continues from the last checkpoint", file=sys.stderr)
        return 130
    if result and result.get("bundle"):  # only the main process exports
        print(f"done: {result.get('step')} steps, bundle {result['bundle']}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training", description="Train a Courtside motion network "
                                     "(gating + mixture of experts) and its control model; export the bundle.")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
