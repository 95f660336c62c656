"""Left/right mirroring of clips.

Reflect across the body's sagittal plane (normal = the lateral axis, found from the mirror pairs'
rest positions) and swap every left joint with its right partner, skeleton offsets included, so
the mirrored clip is an exact reflection and mirroring twice gives the original back.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .clip import Clip
from .errors import CourtsideError
from .roles import mirror_pairs, mirror_permutation
from .skeleton import Skeleton


def lateral_axis(skeleton: Skeleton, pairs) -> int:
    """Axis (0, 1 or 2) along which left and right joints differ most in the rest pose."""
    rest = skeleton.rest_positions()
    index = {n: i for i, n in enumerate(skeleton.names)}
    if not pairs:
        return 0
    diff = np.array([rest[index[a]] - rest[index[b]] for a, b in pairs])
    return int(np.argmax(np.abs(diff).sum(axis=0)))


def reflect_vectors(v: np.ndarray, axis: int) -> np.ndarray:
    out = np.array(v, dtype=float)
    out[..., axis] *= -1
    return out


def reflect_quaternions(q: np.ndarray, axis: int) -> np.ndarray:
    """M R M for the reflection M = diag with -1 on `axis`: the other two vector parts flip."""
    out = np.array(q, dtype=float)
    for other in range(3):
        if other != axis:
            out[..., 1 + other] *= -1
    return out


def mirror_clip(clip: Clip, pairs=None, axis: int | None = None) -> Clip:
    if pairs is None:
        pairs = clip.mirror_pairs or mirror_pairs(clip.skeleton.names)
    if not pairs:
        raise CourtsideError("no left/right joint pairs found, cannot mirror", clip.source)
    axis = lateral_axis(clip.skeleton, pairs) if axis is None else axis
    perm = mirror_permutation(clip.skeleton.names, pairs)
    sk = clip.skeleton
    # Mirroring must map the hierarchy onto itself: the partner of a joint's parent is the
    # parent of the joint's partner.
    expected = np.where(sk.parents >= 0, perm[sk.parents], -1)
    if np.any(sk.parents[perm] != expected):
        raise CourtsideError("left/right pairs do not match the hierarchy, cannot mirror", clip.source)
    skeleton = Skeleton(sk.names, sk.parents, reflect_vectors(sk.offsets[perm], axis),
                        reflect_vectors(sk.tails[perm], axis))
    name = clip.name.removesuffix("_mirror") if clip.mirrored else clip.name + "_mirror"
    return replace(
        clip,
        name=name,
        skeleton=skeleton,
        rotations=reflect_quaternions(clip.rotations[:, perm], axis),
        translations=reflect_vectors(clip.translations[:, perm], axis),
        mirrored=not clip.mirrored,
        ball=None if clip.ball is None else reflect_vectors(clip.ball, axis),
    )
