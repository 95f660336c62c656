"""Skeletons (joint hierarchy + rest offsets) and forward kinematics on batched arrays."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from . import quat


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy. Joints are ordered so that every parent comes before its children.

    offsets: (J, 3) rest translation of each joint relative to its parent (roots: to the origin).
    tails: (J, 3) offset of the joint's End Site, NaN where the joint has none; used for the
    standing height and for drawing leaf bones.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    tails: np.ndarray = field(default=None)

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        tails = self.tails
        tails = np.full_like(offsets, np.nan) if tails is None else np.asarray(tails, dtype=np.float64)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "tails", tails)
        if not (len(self.names) == len(parents) == len(offsets) == len(tails)):
            raise ValueError("names, parents, offsets and tails must have one row per joint")
        if np.any(parents >= np.arange(len(parents))):
            raise ValueError("every parent must come before its children")

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def children(self, joint: int) -> list[int]:
        return [int(j) for j in np.flatnonzero(self.parents == joint)]

    def rest_positions(self) -> np.ndarray:
        """World positions (J, 3) of the joints in the rest pose (all rotations identity)."""
        pos = np.zeros_like(self.offsets)
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos

    def rest_points(self) -> np.ndarray:
        """Rest positions of the joints and of their End Sites together, (J + sites, 3)."""
        pos = self.rest_positions()
        has_tail = ~np.isnan(self.tails[:, 0])
        return np.concatenate([pos, pos[has_tail] + self.tails[has_tail]])

    def scaled(self, factor: float) -> "Skeleton":
        return Skeleton(self.names, self.parents, self.offsets * factor, self.tails * factor)

    def rotated(self, q: np.ndarray) -> "Skeleton":
        return Skeleton(self.names, self.parents, quat.rotate(q, self.offsets), quat.rotate(q, self.tails))

    def subset(self, keep: list[int]) -> "Skeleton":
        """The skeleton of the joints in `keep` (each kept joint's parent must be kept or a root)."""
        remap = {old: new for new, old in enumerate(keep)}
        parents = [remap.get(int(self.parents[j]), -1) for j in keep]
        return Skeleton([self.names[j] for j in keep], parents, self.offsets[keep], self.tails[keep])

    def signature(self, decimals: int = 4) -> str:
        """Identity of the skeleton: names, hierarchy and offsets (rounded). Same clip rig -> same hash."""
        h = hashlib.sha1()
        h.update("\0".join(self.names).encode())
        h.update(self.parents.tobytes())
        h.update(np.round(self.offsets, decimals).astype(np.float64).tobytes())
        return h.hexdigest()[:16]


def forward_kinematics(parents: np.ndarray, rotations: np.ndarray, translations: np.ndarray):
    """Global rotations and positions from local ones.

    rotations: (..., J, 4) local quaternions, translations: (..., J, 3) local translations.
    Returns (global_rotations (..., J, 4), global_positions (..., J, 3)). Vectorised over the
    leading dimensions; one small loop over joints (parents come first).
    """
    g_rot = np.empty_like(rotations)
    g_pos = np.empty_like(translations)
    for j, p in enumerate(parents):
        if p < 0:
            g_rot[..., j, :] = rotations[..., j, :]
            g_pos[..., j, :] = translations[..., j, :]
        else:
            g_rot[..., j, :] = quat.multiply(g_rot[..., p, :], rotations[..., j, :])
            g_pos[..., j, :] = g_pos[..., p, :] + quat.rotate(g_rot[..., p, :], translations[..., j, :])
    return g_rot, g_pos


def local_from_world(parents, g_rot: np.ndarray, g_pos: np.ndarray):
    """Local rotations and translations from global ones, (F, J, 4) and (F, J, 3): inverse FK."""
    parents = np.asarray(parents)
    is_root = parents < 0
    par = np.where(is_root, 0, parents)
    parent_inv = quat.conjugate(g_rot[:, par])
    rotations = quat.multiply(parent_inv, g_rot)
    translations = quat.rotate(parent_inv, g_pos - g_pos[:, par])
    rotations[:, is_root] = g_rot[:, is_root]
    translations[:, is_root] = g_pos[:, is_root]
    return rotations, translations
