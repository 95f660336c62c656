"""A Take: one finished motion, what baking and every exporter consume.

A Take is a clip plus the per-frame signals Courtside bakes beside the pose: the ball, the
contacts, the local phases and the action labels. It comes from a `TakeRecorder` fed the
controller's step results (offline synthesis in `core.synthesis`, a live recording in Blender) or
is read back from baked strips.
Conventions are the Clip's: Blender axes (Z up), metres, w x y z quaternions, local rotations and
translations per joint, the root joint's translation in world space.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import quat
from .contacts import (CONTACT_BONES, ContactSettings, body_points, flagged_hands, foot_contacts,
                       known_ball_contacts)
from .errors import CourtsideError
from .labels import LABELS
from .skeleton import Skeleton, forward_kinematics


@dataclass
class Take:
    name: str
    skeleton: Skeleton
    rotations: np.ndarray  # (F, J, 4) local rotations
    translations: np.ndarray  # (F, J, 3) local translations (rest offsets where not animated)
    fps: float
    ball: np.ndarray | None = None  # (F, 3) ball centre, NaN where unknown; None: no ball
    contacts: np.ndarray | None = None  # (F, 5) 0..1 in CONTACT_BONES order
    phases: np.ndarray | None = None  # (F, 5, 2) phase vectors, amplitude * (sin, cos)
    labels: np.ndarray | None = None  # (F, 5) 0..1 in LABELS order

    @property
    def frames(self) -> int:
        return len(self.rotations)

    @property
    def duration(self) -> float:
        return self.frames / self.fps

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """(global rotations (F, J, 4), global positions (F, J, 3))."""
        return forward_kinematics(self.skeleton.parents, self.rotations, self.translations)

    def signals(self) -> dict[str, np.ndarray]:
        """The per-frame scalar signals by name, each (F,) float32: `contact_<bone>`,
        `phase_<bone>_sin` / `_cos`, `label_<label>`; only those the take has."""
        out = {}
        if self.contacts is not None:
            for k, bone in enumerate(CONTACT_BONES):
                out[f"contact_{bone}"] = self.contacts[:, k].astype(np.float32)
        if self.phases is not None:
            for k, bone in enumerate(CONTACT_BONES):
                out[f"phase_{bone}_sin"] = self.phases[:, k, 0].astype(np.float32)
                out[f"phase_{bone}_cos"] = self.phases[:, k, 1].astype(np.float32)
        if self.labels is not None:
            for k, label in enumerate(LABELS):
                out[f"label_{label}"] = self.labels[:, k].astype(np.float32)
        return out

    def validate(self) -> "Take":
        """Raise a CourtsideError naming the take and the problem; returns self when sound."""
        frames, joints = self.frames, len(self.skeleton)
        if frames == 0:
            raise CourtsideError(f"take '{self.name}' is empty: it has no frames")
        if not self.fps > 0:
            raise CourtsideError(f"take '{self.name}' has no frame rate ({self.fps})")
        shapes = {"rotations": (self.rotations, (frames, joints, 4)),
                  "translations": (self.translations, (frames, joints, 3)),
                  "ball": (self.ball, (frames, 3)), "contacts": (self.contacts, (frames, len(CONTACT_BONES))),
                  "phases": (self.phases, (frames, len(CONTACT_BONES), 2)), "labels": (self.labels, (frames, len(LABELS)))}
        for what, (array, shape) in shapes.items():
            if array is not None and np.shape(array) != shape:
                raise CourtsideError(f"take '{self.name}': {what} has shape {np.shape(array)}, expected {shape} "
                                     f"({frames} frames, {joints} joints)")
        for what in ("rotations", "translations"):
            if not np.isfinite(getattr(self, what)).all():
                raise CourtsideError(f"take '{self.name}': {what} has NaN or infinite values")
        return self

    def with_frames(self, index) -> "Take":
        pick = (lambda a: None if a is None else a[index])
        return replace(self, rotations=self.rotations[index], translations=self.translations[index],
                       ball=pick(self.ball), contacts=pick(self.contacts), phases=pick(self.phases),
                       labels=pick(self.labels))


def measured_take(clip, hand_flag: np.ndarray | None = None, settings: ContactSettings = ContactSettings()) -> "Take":
    """A mocap Clip as a take (for retargeting): its ball (if any) and contacts measured on the motion:
    feet from height and speed, hands and floor from the ball (none where it is unknown); with
    `hand_flag`, (F,) bool from the source, the hands are that flag given to the palms near the ball."""
    points = body_points(clip, settings)
    contacts = np.zeros((clip.frames, len(CONTACT_BONES)))
    contacts[:, :2] = foot_contacts(points, clip.fps, settings)
    if clip.ball is not None:
        contacts[:, 2:] = known_ball_contacts(points, clip.ball, settings, source=clip.source)
        if hand_flag is not None:
            known = np.isfinite(clip.ball).all(axis=1)
            contacts[:, 2:4] = flagged_hands(points, clip.ball, hand_flag & known, settings.ball_radius)
    return Take(name=clip.name, skeleton=clip.skeleton, rotations=clip.rotations, translations=clip.translations,
                fps=clip.fps, ball=clip.ball, contacts=contacts).validate()


@dataclass
class TakeRecorder:
    """One character's motion, frame by frame, from the controller's step results.

    `append(result)` keeps a copy of each frame (a `StepResult`: local rotations, root translation,
    ball, predicted contacts, phases and action values); `take(name, skeleton, fps)` stacks them
    into a validated Take. With `records_ball=False` the ball is recorded as unknown (NaN): a ball
    shared by several characters is baked once, with the first character's take."""

    records_ball: bool = True
    rotations: list = field(default_factory=list)  # (J, 4) per frame
    roots: list = field(default_factory=list)  # (3,) the root joint's translation
    balls: list = field(default_factory=list)  # (3,)
    contacts: list = field(default_factory=list)  # (5,)
    phases: list = field(default_factory=list)  # (5, 2)
    actions: list = field(default_factory=list)  # (5,)

    def __len__(self) -> int:
        return len(self.rotations)

    def append(self, result) -> None:
        self.rotations.append(np.array(result.rotations, dtype=np.float64))
        self.roots.append(np.array(result.root_translation, dtype=np.float64))
        self.balls.append(np.array(result.ball, dtype=np.float64) if self.records_ball else np.full(3, np.nan))
        self.contacts.append(np.array(result.contacts, dtype=np.float64))
        self.phases.append(np.array(result.phases, dtype=np.float64))
        self.actions.append(np.array(result.actions, dtype=np.float64))

    def take(self, name: str, skeleton: Skeleton, fps: float) -> Take:
        """The recording as a Take: rotations sign-continuous, the other joints at their rest
        offsets, contacts and action values clipped to 0..1. Raises a CourtsideError when empty."""
        frames = len(self)
        if frames == 0:
            raise CourtsideError(f"take '{name}' is empty: nothing was recorded")
        translations = np.repeat(skeleton.offsets[None], frames, axis=0)
        root = int(np.flatnonzero(skeleton.parents < 0)[0])  # the controller moves the first root
        translations[:, root] = np.stack(self.roots)
        return Take(name=name, skeleton=skeleton, rotations=quat.make_continuous(np.stack(self.rotations)),
                    translations=translations, fps=float(fps), ball=np.stack(self.balls),
                    contacts=np.clip(np.stack(self.contacts), 0.0, 1.0), phases=np.stack(self.phases),
                    labels=np.clip(np.stack(self.actions), 0.0, 1.0)).validate()


__all__ = ["Take", "TakeRecorder"]
