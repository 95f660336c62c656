"""The feature layout: every input, gating and output column of the network, in one place.

The dataset builder, the trainer, the model bundle and the runtime all slice their arrays with a
`FeatureLayout`, never with hand-counted offsets. The layout follows the reference basketball
network (lmp.md sections 3 to 5), parameterised by the skeleton's posture bones and the contact
bones; with the paper's 26 bones it has 734 motion inputs, 130 gating inputs and 588 outputs.

Time keys: 13 keys from -1 s to +1 s, 1/6 s apart (every 5th frame at 30 Hz); key 6 is now.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .contacts import CONTACT_BONES
from .labels import LABELS

FPS = 30.0
KEYS = 13
PAST_KEYS = 6
KEY_STEP = 5  # frames between keys at 30 Hz
FUTURE_KEYS = KEYS - PAST_KEYS - 1
BALL_KEYS = PAST_KEYS + 1  # past to current
PHASE_KEYS = FUTURE_KEYS + 1  # current to +1 s
OPPONENT_RADIUS = 5.0
BALL_CONTROL_RADIUS = 1.25

# Per-key control values: trajectory position, direction, velocity (2-D each, floor plane), dribble
# pivot (3), dribble momentum (3), and one value per action label.
CONTROL_FIELDS = (("position", 2), ("direction", 2), ("velocity", 2), ("pivot", 3), ("momentum", 3),
                  ("actions", len(LABELS)))
CONTROL_PER_KEY = sum(n for _, n in CONTROL_FIELDS)  # 17
POSTURE_PER_BONE = 12  # position, forward axis, up axis, velocity
BALL_PER_KEY = 7  # weight, weight * position (3), weight * velocity (3)
OPPONENT_PER_KEY = 6  # (5 - distance) * position (2), direction (2), velocity (2)
ROOT_OUTPUT = 16  # delta (dx, dyaw, dz), velocity (2), pivot (3), momentum (3), actions (5)
BALL_OUTPUT = 13  # weight, w*position, w*velocity, forward and up axis change
PHASE_OUTPUT_PER_BONE = 4  # update vector (2) + state vector (2)


@dataclass(frozen=True)
class Block:
    name: str
    size: int
    start: int

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.size)


def _blocks(pairs) -> tuple[Block, ...]:
    out, start = [], 0
    for name, size in pairs:
        out.append(Block(name, size, start))
        start += size
    return tuple(out)


@dataclass(frozen=True)
class FeatureLayout:
    posture_bones: tuple[str, ...]
    contact_bones: tuple[str, ...] = CONTACT_BONES
    inputs: tuple[Block, ...] = field(init=False)
    gating: tuple[Block, ...] = field(init=False)
    outputs: tuple[Block, ...] = field(init=False)

    def __post_init__(self):
        bones, contacts = len(self.posture_bones), len(self.contact_bones)
        object.__setattr__(self, "posture_bones", tuple(self.posture_bones))
        object.__setattr__(self, "contact_bones", tuple(self.contact_bones))
        object.__setattr__(self, "inputs", _blocks([
            ("control", KEYS * CONTROL_PER_KEY),
            ("posture", bones * POSTURE_PER_BONE),
            ("ball", BALL_KEYS * BALL_PER_KEY),
            ("contacts", BALL_KEYS * contacts),
            ("opponent_weights", KEYS),
            ("opponent", KEYS * OPPONENT_PER_KEY),
            ("opponent_distances", bones),
        ]))
        object.__setattr__(self, "gating", _blocks([("phases", KEYS * contacts * 2)]))
        object.__setattr__(self, "outputs", _blocks([
            ("root", ROOT_OUTPUT),
            ("future_control", FUTURE_KEYS * CONTROL_PER_KEY),
            ("posture", bones * POSTURE_PER_BONE),
            ("ball", BALL_OUTPUT),
            ("contacts", contacts),
            ("phase_updates", PHASE_KEYS * contacts * PHASE_OUTPUT_PER_BONE),
        ]))

    # -- sizes and slices -----------------------------------------------------------------------
    @property
    def input_size(self) -> int:
        return sum(b.size for b in self.inputs)

    @property
    def gating_size(self) -> int:
        return sum(b.size for b in self.gating)

    @property
    def output_size(self) -> int:
        return sum(b.size for b in self.outputs)

    def input(self, name: str) -> slice:
        return _find(self.inputs, name).slice

    def output(self, name: str) -> slice:
        return _find(self.outputs, name).slice

    def gate(self, name: str = "phases") -> slice:
        return _find(self.gating, name).slice

    def control_field(self, name: str) -> slice:
        """Columns of one control field inside a per-key control row of CONTROL_PER_KEY values."""
        start = 0
        for field_name, size in CONTROL_FIELDS:
            if field_name == name:
                return slice(start, start + size)
            start += size
        raise KeyError(name)

    # -- (de)serialisation: the bundle stores the layout as JSON -------------------------------------
    def to_json(self) -> dict:
        return {
            "posture_bones": list(self.posture_bones),
            "contact_bones": list(self.contact_bones),
            "keys": KEYS, "past_keys": PAST_KEYS, "key_step": KEY_STEP, "fps": FPS,
            "control_fields": [list(f) for f in CONTROL_FIELDS],
            "inputs": {b.name: [b.start, b.size] for b in self.inputs},
            "gating": {b.name: [b.start, b.size] for b in self.gating},
            "outputs": {b.name: [b.start, b.size] for b in self.outputs},
            "input_size": self.input_size, "gating_size": self.gating_size, "output_size": self.output_size,
        }

    @classmethod
    def from_json(cls, data: dict) -> "FeatureLayout":
        layout = cls(tuple(data["posture_bones"]), tuple(data["contact_bones"]))
        if layout.to_json() != data:
            raise ValueError("feature layout in the file does not match this Courtside version's layout")
        return layout

    def describe(self) -> str:
        rows = [f"inputs {self.input_size}, gating {self.gating_size}, outputs {self.output_size}"]
        for title, blocks in (("input", self.inputs), ("gating", self.gating), ("output", self.outputs)):
            rows += [f"  {title:<6} {b.name:<20} {b.start:>5} +{b.size}" for b in blocks]
        return "\n".join(rows)

    def fingerprint(self) -> str:
        return json.dumps(self.to_json(), sort_keys=True)


def _find(blocks, name) -> Block:
    for b in blocks:
        if b.name == name:
            return b
    raise KeyError(f"no feature block '{name}'")


# -- the run-time phase update (lmp.md section 6), shared by teacher forcing and the runtime ---------

PHASE_BLEND = 0.9


def _angle(vec):
    """Phase in cycles [-0.5, 0.5) of a vector amplitude * (sin 2 pi phi, cos 2 pi phi)."""
    return np.arctan2(vec[..., 0], vec[..., 1]) / (2 * np.pi)


def advance_phases(current, update, state, blend: float = PHASE_BLEND):
    """Next phase vectors from the current ones and the network's update and state vectors, (..., 2).

    A = phi + phase(update); B = phi + signed_difference(phi, phase(state)); the new phase is the
    direction of lerp(vec(A), vec(B), blend) and the new amplitude is |update|.
    """
    phi = _angle(current)
    a = phi + _angle(update)
    diff = (_angle(state) - phi + 0.5) % 1.0 - 0.5
    b = phi + diff
    va = np.stack([np.sin(2 * np.pi * a), np.cos(2 * np.pi * a)], axis=-1)
    vb = np.stack([np.sin(2 * np.pi * b), np.cos(2 * np.pi * b)], axis=-1)
    mixed = va + (vb - va) * blend
    direction = mixed / np.maximum(np.linalg.norm(mixed, axis=-1, keepdims=True), 1e-9)
    return direction * np.linalg.norm(update, axis=-1, keepdims=True)
