"""`courtside train [DATASET | --library PATH...] --out RUN [--resume] [--device cuda]`: train and export."""
from __future__ import annotations

import training.__main__ as training_main
import training.config as training_config

NAME = "train"
HELP = "Train the motion network and its control model (building the dataset with --library); export the bundle"

add_arguments = training_config.add_arguments
run = training_main.run  # the same runner as `python -m training`
