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
from typing import NamedTuple

import numpy as np

from .contacts import CONTACT_BONES
from .labels import LABELS

FPS = 30.0  # the network's frame rate: the one place "30 Hz" is declared
FRAME_S = 1.0 / FPS  # seconds per network frame
KEYS = 13
PAST_KEYS = 6
KEY_STEP = 5  # frames between keys at 30 Hz
FUTURE_KEYS = KEYS - PAST_KEYS - 1
BALL_KEYS = PAST_KEYS + 1  # past to current
PHASE_KEYS = FUTURE_KEYS + 1  # current to +1 s
OPPONENT_RADIUS = 5.0
BALL_CONTROL_RADIUS = 1.25


class Field(NamedTuple):
    """One named group of columns in a feature row, and how a change of root frame acts on it:
    "point" (moved, then its x, y turned), "vector" (x, y turned, z kept), "scalar" (kept), or
    "step" (already in the frame the step started from: left alone, the root stage turns it)."""

    name: str
    size: int
    frame: str


# Per-key control values: trajectory position, direction, velocity (2-D each, floor plane), dribble
# pivot (direction x, y and height), dribble momentum (pivot turn rate x, y and vertical ball
# speed), and one value per action label.
CONTROL_FIELDS = (Field("position", 2, "point"), Field("direction", 2, "vector"), Field("velocity", 2, "vector"),
                  Field("pivot", 3, "vector"), Field("momentum", 3, "vector"), Field("actions", len(LABELS), "scalar"))
# Per posture bone: position, forward axis, up axis, velocity.
POSTURE_FIELDS = (Field("position", 3, "point"), Field("forward", 3, "vector"), Field("up", 3, "vector"),
                  Field("velocity", 3, "vector"))
# Per ball key: the control weight w, then w * position and w * velocity.
BALL_FIELDS = (Field("weight", 1, "scalar"), Field("position", 3, "point"), Field("velocity", 3, "vector"))
# Per opponent key: (5 - distance) * position, direction and velocity (no opponent yet: zeros).
OPPONENT_FIELDS = (Field("position", 2, "point"), Field("direction", 2, "vector"), Field("velocity", 2, "vector"))
# The root output: the frame's step (dx, dy in the frame it starts from, and its turn), then the
# current key's velocity, pivot, momentum and actions in the new root frame.
ROOT_FIELDS = (Field("delta", 2, "step"), Field("turn", 1, "step"), Field("velocity", 2, "vector"),
               Field("pivot", 3, "vector"), Field("momentum", 3, "vector"), Field("actions", len(LABELS), "scalar"))
# The ball output: the ball input's fields, then the change of the ball's forward and up axes.
BALL_OUTPUT_FIELDS = BALL_FIELDS + (Field("forward_change", 3, "vector"), Field("up_change", 3, "vector"))
# Per phase key and contact bone: the update vector and the state vector.
PHASE_OUTPUT_FIELDS = (Field("update", 2, "scalar"), Field("state", 2, "scalar"))


def width(fields) -> int:
    return sum(f.size for f in fields)


def field_slice(fields, name: str) -> slice:
    """Columns of the field `name` inside a row laid out as `fields`."""
    start = 0
    for f in fields:
        if f.name == name:
            return slice(start, start + f.size)
        start += f.size
    raise KeyError(f"no field '{name}'")


CONTROL_PER_KEY = width(CONTROL_FIELDS)  # 17
POSTURE_PER_BONE = width(POSTURE_FIELDS)  # 12
BALL_PER_KEY = width(BALL_FIELDS)  # 7
OPPONENT_PER_KEY = width(OPPONENT_FIELDS)  # 6
ROOT_OUTPUT = width(ROOT_FIELDS)  # 16
BALL_OUTPUT = width(BALL_OUTPUT_FIELDS)  # 13
PHASE_OUTPUT_PER_BONE = width(PHASE_OUTPUT_FIELDS)  # 4
PHASE_PER_BONE = 2  # a phase vector: amplitude * (sin, cos)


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
        object.__setattr__(self, "gating", _blocks([("phases", KEYS * contacts * PHASE_PER_BONE)]))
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

    @property
    def mirrored_contacts(self) -> list[int]:
        """Each contact bone's left/right partner (itself when it has none): the contact columns of
        a mirrored clip."""
        swap = {"left": "right", "right": "left"}
        partner = ["_".join(swap.get(w, w) for w in name.split("_")) for name in self.contact_bones]
        return [self.contact_bones.index(p) if p in self.contact_bones else k for k, p in enumerate(partner)]

    def input(self, name: str) -> slice:
        return _find(self.inputs, name).slice

    def output(self, name: str) -> slice:
        return _find(self.outputs, name).slice

    def gate(self, name: str = "phases") -> slice:
        return _find(self.gating, name).slice

    # -- (de)serialisation: the bundle stores the layout as JSON -------------------------------------
    def to_json(self) -> dict:
        return {
            "posture_bones": list(self.posture_bones),
            "contact_bones": list(self.contact_bones),
            "keys": KEYS, "past_keys": PAST_KEYS, "key_step": KEY_STEP, "fps": FPS,
            "control_fields": [[f.name, f.size] for f in CONTROL_FIELDS],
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
