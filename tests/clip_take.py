"""An imported clip as a Take, for the exporter and bake tests (production takes come from a
TakeRecorder or from baked strips)."""
from __future__ import annotations

import numpy as np

from addon.core.take import Take


def take_from_clip(clip, analysis=None, name: str | None = None) -> Take:
    """With the clip's `core.analysis.ClipAnalysis`, its ball track, contacts, phases and labels
    come along."""
    take = Take(name=name or clip.name, skeleton=clip.skeleton, rotations=clip.rotations,
                translations=clip.translations, fps=clip.fps, ball=clip.ball)
    if analysis is not None:
        take.ball = analysis.ball if analysis.ball is not None else clip.ball
        take.contacts = analysis.contacts.astype(np.float32)
        take.phases = None if analysis.phases is None else analysis.phases.vectors
        take.labels = analysis.label_values
    return take.validate()
