"""`courtside train DATASET --out RUN [--resume] [--device cuda]`: train and export a model bundle."""
from __future__ import annotations

import sys

from addon.core.errors import CourtsideError
from training.config import add_arguments as _add_arguments
from training.config import config_from_args
from training.dataset import dataset_from_args

NAME = "train"
HELP = "Train the motion network and its control model on a dataset; export the model bundle"


def add_arguments(parser):
    _add_arguments(parser)


def run(args) -> int:
    try:
        args.dataset = dataset_from_args(args) or args.dataset
        config = config_from_args(args)
    except ValueError as exc:
        print(f"courtside train: {exc}", file=sys.stderr)
        return 2
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    from training.train import train  # imports torch

    try:
        result = train(config, resume=args.resume)
    except CourtsideError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"done: {result['step']} steps, bundle {result['bundle']}")
    return 0
