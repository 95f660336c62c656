"""Balanced drawing of the training sequences: rare kinds of motion drawn more often.

A basketball library is mostly dribbling and walking: of the 12,242 training sequences of the 16
CMU clips a held ball touches 2.1 %, a shot 2.5 %, a turn of 90 degrees or more within the coming
second 6.6 %, so an epoch shows the network about 300 shot sequences against 10,600 dribbles. `sequence_repeats` draws each
sequence that holds a rare kind (an action label on in any of its frames, a sharp turn) as many
times as brings that kind up to about `share` of the drawn sequences (class-balanced sampling by
repetition, at most `max_repeat` times); the others once. Repetition keeps the epoch a fixed,
seeded order (the distributed sampler's shuffle of the repeated list), so resuming and several
processes draw the same batches as one.
"""
from __future__ import annotations

import numpy as np

from addon.core.features import CONTROL_FIELDS, CONTROL_PER_KEY, KEYS, field_slice
from addon.core.labels import LABELS

ACTION_ON = 0.5  # an action label this high counts as on
SHARP_TURN_DEG = 90.0  # the trajectory's direction a second ahead this far from now's: a sharp turn
MAX_REPEAT = 8


def _key_columns(layout, key: int, name: str) -> np.ndarray:
    start = layout.input("control").start + key * CONTROL_PER_KEY
    part = field_slice(CONTROL_FIELDS, name)
    return np.arange(start + part.start, start + part.stop)


def rare_kinds(X: np.ndarray, sequences: np.ndarray, layout) -> dict[str, np.ndarray]:
    """(S,) bool per kind of motion: each action label on in any frame of the sequence (the current
    control key of the raw inputs X), and a sharp turn (the control direction at the last key, 1 s
    ahead, SHARP_TURN_DEG or more from the current key's) in any frame."""
    now, last = KEYS // 2, KEYS - 1
    actions = X[:, _key_columns(layout, now, "actions")]
    kinds = {label: (actions[sequences, i] >= ACTION_ON).any(axis=1) for i, label in enumerate(LABELS)}
    d0 = X[:, _key_columns(layout, now, "direction")]
    d1 = X[:, _key_columns(layout, last, "direction")]
    turn = np.abs(np.degrees(np.arctan2(d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0], np.sum(d0 * d1, axis=1))))
    kinds["sharp_turn"] = (turn[sequences] >= SHARP_TURN_DEG).any(axis=1)
    return kinds


def sequence_repeats(kinds: dict[str, np.ndarray], share: float, max_repeat: int = MAX_REPEAT) -> np.ndarray:
    """(S,) int >= 1: how often each sequence is drawn in an epoch. A kind present in fewer than
    `share` of the sequences has its sequences drawn round(share / its share) times (at most
    `max_repeat`); a sequence of several kinds takes the largest; `share` 0 draws each once."""
    count = len(next(iter(kinds.values()))) if kinds else 0
    repeats = np.ones(count, dtype=np.int64)
    if share <= 0 or count == 0:
        return repeats
    for members in kinds.values():
        have = float(members.mean())
        if 0 < have < share:
            repeats[members] = np.maximum(repeats[members], min(int(round(share / have)), max_repeat))
    return repeats


def balanced_sequences(X: np.ndarray, sequences: np.ndarray, layout, share: float) -> np.ndarray:
    """The training sequences (S, L) with each repeated as `sequence_repeats` says, in order."""
    if share <= 0 or len(sequences) == 0:
        return sequences
    return np.repeat(sequences, sequence_repeats(rare_kinds(X, sequences, layout), share), axis=0)


def kind_shares(X: np.ndarray, sequences: np.ndarray, layout) -> dict[str, float]:
    """Each kind's share of `sequences` (for the training log)."""
    return {k: float(v.mean()) for k, v in rare_kinds(X, sequences, layout).items()} if len(sequences) else {}
