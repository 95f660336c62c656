"""Training presets (quick / default / full) and a time estimate, in plain Python (no numpy, no torch).

`training/config.py` applies a preset under `--preset NAME` (flags and `--config` override it); the
Blender Train panel offers the same presets and shows `estimate_seconds` before a run starts. The
settings a preset does not name keep `TrainConfig`'s defaults (the reference's). docs/training.md
gives each preset's measured time and validation loss on the CMU clips.
"""
from __future__ import annotations

import math

PRESETS = {
    # a usable network from a small library in minutes: 4 experts of 128, one cosine cycle
    "quick": {"experts": 4, "hidden": (128, 128), "gating_hidden": (64, 64), "epochs": 10, "control_epochs": 3,
              "float16": True, "threads": 1},
    # the shipped default network's recipe (docs/training.md): 8 experts of 256, two cycles (10 + 20)
    "default": {"experts": 8, "hidden": (256, 256), "epochs": 30, "control_epochs": 10, "float16": True},
    # the paper's reference: 8 experts of 512, three cycles (10 + 20 + 40); `TrainConfig`'s defaults
    "full": {"experts": 8, "hidden": (512, 512), "epochs": 70, "control_epochs": 10},
}
PRESET_NAMES = tuple(PRESETS)
PRESET_HELP = {
    "quick": "4 experts x 128, 10 epochs, one thread: minutes for a small library",
    "default": "8 experts x 256, 30 epochs: the shipped default network's recipe",
    "full": "8 experts x 512, 70 epochs: the paper's reference (hours on a CPU; a GPU is better)",
}

# The estimate: rows of the dataset from seconds of mocap (30 Hz x mirrored x two frame shifts), and
# seconds of a training step from its multiply-adds, calibrated on 2 shared CPU cores (docs/training.md).
ROWS_PER_MOCAP_SECOND = 120.0
SEQUENCE_LENGTH = 8
TRAINING_SEQUENCES_PER_ROW = 0.9  # 8-frame windows inside clips, less the validation clips (CMU: 12,324 / 13,670)
DATASET_SECONDS_PER_ROW = 0.8e-3  # dataset build (analysis of clips without sidecars, features): CMU 10 s
# One motion step (32 sequences x 8 frames: forward, backward, AdamW) on one thread: a fixed part (the
# 8-frame unroll's many small operations, the phase feedback, the optimiser) plus a part per 1e9
# multiply-adds of the forward pass. Fitted to `quick` (4 x 128: 0.056 s a step, measured on this
# 2-core machine, one thread) and the default recipe (8 x 256: 0.085 s, 17 min for 30 epochs on one
# core). More threads do not help these sizes: `quick` with 2 threads took 0.17 s a step alone on
# the 2 cores and 0.56 s beside another job (the threads wait on each other), so `quick` trains on
# one thread and the estimate is for one.
STEP_OVERHEAD_S = 0.047
STEP_S_PER_GMAC = 0.046
CONTROL_STEP_S = 0.004  # one control-model step (batch 40, 221 -> 256 -> 110 -> 256 -> 221 + discriminator)
# `balance_share` repeats rare sequences (training/balance.py): on the CMU clips 0.06 draws 5 % more
# sequences an epoch, 0.12 draws 20 % more; the estimate counts 1 + 1.6 x share times the sequences.
BALANCE_GROWTH_PER_SHARE = 1.6


def rows_for(mocap_seconds: float) -> int:
    return int(round(mocap_seconds * ROWS_PER_MOCAP_SECOND))


def _macs_per_frame(settings: dict, inputs: int, gating: int, outputs: int) -> float:
    experts, hidden = int(settings.get("experts", 8)), tuple(settings.get("hidden", (512, 512)))
    gating_hidden = tuple(settings.get("gating_hidden", (128, 128)))
    sizes = [inputs, *hidden, outputs]
    motion = experts * sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))
    g_sizes = [gating, *gating_hidden, experts]
    return motion + sum(a * b for a, b in zip(g_sizes[:-1], g_sizes[1:]))


def estimate_seconds(settings: dict, rows: int, *, build_dataset: bool = True,
                     inputs: int = 721, gating: int = 130, outputs: int = 576) -> float:
    """Seconds a run with `settings` (TrainConfig fields) takes on `rows` dataset rows: the dataset
    build, the motion epochs and the control epochs, on one CPU thread. A rough guide (+-30 % on the
    machine it was calibrated on, more on a loaded one), not a promise; the default sizes are the
    CMU skeleton's layout."""
    batch = int(settings.get("batch_size", 32))
    epochs, control_epochs = int(settings.get("epochs", 70)), int(settings.get("control_epochs", 10))
    sequences = int(rows * TRAINING_SEQUENCES_PER_ROW * (1.0 + BALANCE_GROWTH_PER_SHARE
                                                          * float(settings.get("balance_share", 0.0) or 0.0)))
    steps = sequences // batch
    gmacs = _macs_per_frame(settings, inputs, gating, outputs) * batch * SEQUENCE_LENGTH / 1e9
    step = STEP_OVERHEAD_S + STEP_S_PER_GMAC * gmacs
    control = int(rows * 0.93) // int(settings.get("control_batch_size", 40)) * CONTROL_STEP_S  # training rows
    total = epochs * steps * step + control_epochs * control
    if build_dataset:
        total += rows * DATASET_SECONDS_PER_ROW
    return float(total)


def describe_estimate(seconds: float) -> str:
    if not math.isfinite(seconds) or seconds <= 0:
        return "unknown"
    if seconds < 90:
        return f"about {int(round(seconds))} s"
    if seconds < 5400:
        return f"about {int(round(seconds / 60))} min"
    return f"about {seconds / 3600:.1f} h"
