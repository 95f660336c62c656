"""The character's skeleton as the stages index it: the posture bones the network predicts, the
rest posed level by level, the leg and arm chains, foot ends, palms and neck (from the bone
roles), and the search for the skeleton that belongs to a bundle."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bundle import Bundle
from ..errors import CourtsideError
from ..names import safe_component
from ..skeleton import Skeleton

SIDES = ("left", "right")
HAND_OFFSET = 0.1  # m: palm centre along the hand bone (contacts.ContactSettings.hand_offset)


def _chain(roles, names, side, parts):
    chain = [roles.get(f"{side}_{part}") for part in parts]
    return [names.index(n) for n in chain] if all(n in names for n in chain) else None


class Rig:
    """Joint indices of a skeleton for a layout's posture bones and a set of bone roles."""

    def __init__(self, skeleton: Skeleton, posture_bones, roles: dict):
        names = skeleton.names
        self.skeleton = skeleton
        self.parents = skeleton.parents
        self.parent0 = np.where(self.parents < 0, 0, self.parents)  # roots: any index (their own row is reset)
        self.root_joints = np.flatnonzero(self.parents < 0)  # (the skeleton's roots, usually one)
        self.ancestors = np.zeros((len(names), len(names)))  # [j, k] = 1: k is j or above it
        for j in range(len(names)):
            k = j
            while k >= 0:
                self.ancestors[j, k] = 1.0
                k = self.parents[k]
        self.posture_index = np.array([names.index(b) for b in posture_bones])
        self.other_index = np.array([j for j in range(len(names)) if j not in set(self.posture_index)], dtype=int)
        # ... posed level by level (a level's parents are posed already), one product per level.
        self.other_levels, posed, waiting = [], set(self.posture_index.tolist()), list(self.other_index)
        while waiting:
            level = [j for j in waiting if self.parents[j] < 0 or self.parents[j] in posed]
            self.other_levels.append((np.array(level), self.parents[level], bool((self.parents[level] < 0).any())))
            posed.update(level)
            waiting = [j for j in waiting if j not in posed]
        self.root_joint = int(self.root_joints[0])
        self.root_in_posture = int(np.flatnonzero(self.posture_index == self.root_joint)[0]) \
            if self.root_joint in self.posture_index else None
        offsets = skeleton.offsets
        legs = [_chain(roles, names, side, ("upper_leg", "lower_leg", "foot")) for side in SIDES]
        # The legs the foot IK works on, as arrays so both legs go through one pass.
        self.leg_sides = np.array([k for k, c in enumerate(legs) if c is not None], dtype=int)
        self.leg_chains = np.array([c for c in legs if c is not None], dtype=int).reshape(-1, 3)
        # The joint each leg's foot rolls about pushing off (`foot_ik.roll_heel`): its toe joint below
        # the ankle, or -1 (none: the toe tip).
        def ball(side, chain):
            toe = roles.get(f"{side}_toe")
            j = names.index(toe) if toe in names else -1
            return j if j >= 0 and j != chain[2] and self.ancestors[j, chain[2]] else -1
        self.leg_balls = np.array([ball(side, c) for side, c in zip(SIDES, legs) if c is not None], dtype=int)
        self.leg_lengths = np.array([float(np.linalg.norm(offsets[c[1]]) + np.linalg.norm(offsets[c[2]]))
                                     for c in legs if c is not None])
        self.hands = [names.index(roles[f"{s}_hand"]) if roles.get(f"{s}_hand") in names else None for s in SIDES]
        self.arms = [_chain(roles, names, side, ("upper_arm", "forearm", "hand")) for side in SIDES]
        self.hand_dir = [self._child_direction(h) for h in self.hands]
        feet = []
        for side in SIDES:
            toe = roles.get(f"{side}_toe") or roles.get(f"{side}_foot")
            j = names.index(toe) if toe in names else None
            tail = None if j is None or np.isnan(skeleton.tails[j, 0]) else skeleton.tails[j]
            feet.append((j, tail))
        # Both feet (both palms) as index arrays, so they take one matrix product (a missing tail is
        # a zero offset: adding the 0 changes nothing).
        self.foot_sides = np.array([k for k, (j, _) in enumerate(feet) if j is not None], dtype=int)
        self.foot_joints = np.array([feet[k][0] for k in self.foot_sides], dtype=int)
        self.foot_tails = np.array([np.zeros(3) if feet[k][1] is None else feet[k][1] for k in self.foot_sides],
                                   dtype=float).reshape(-1, 3, 1)
        self.palm_sides = np.array([k for k, h in enumerate(self.hands) if h is not None], dtype=int)
        self.palm_joints = np.array([self.hands[k] for k in self.palm_sides], dtype=int)
        self.palm_dirs = np.array([self.hand_dir[k] for k in self.palm_sides], dtype=float).reshape(-1, 3, 1)
        neck = roles.get("neck") or roles.get("head")
        self.neck = names.index(neck) if neck in names else None

    def _child_direction(self, joint):
        """The unit direction a bone points in at rest (to its child, its End Site, or from its parent)."""
        if joint is None:
            return None
        sk = self.skeleton
        for child in sk.children(joint):
            if np.linalg.norm(sk.offsets[child]) > 1e-6:
                return sk.offsets[child] / np.linalg.norm(sk.offsets[child])
        tail = sk.tails[joint]
        if not np.isnan(tail[0]) and np.linalg.norm(tail) > 1e-6:
            return tail / np.linalg.norm(tail)
        return sk.offsets[joint] / max(np.linalg.norm(sk.offsets[joint]), 1e-9)


def skeleton_for_bundle(bundle: Bundle, path=None, search=()) -> Skeleton:
    """The character skeleton for a bundle: from `path` (a BVH of the character), else from the
    bundle's metadata when it carries rest offsets, else from one of the bundle's training clips
    found in the `search` folders (default: the bundle's own folder; an installed extension has
    no repository around it to look in)."""
    from ..library import load_clip

    if path is not None:
        return load_clip(path, remove_tpose=False, use_sidecar=False).skeleton
    meta = bundle.metadata.get("skeleton") or {}
    if "offsets" in meta and "parents" in meta:
        tails = meta.get("tails")
        tails = None if tails is None else np.array([[np.nan] * 3 if t is None else t for t in tails], dtype=float)
        return Skeleton(meta["names"], meta["parents"], np.asarray(meta["offsets"], dtype=float), tails)
    clips = [c for c in (bundle.metadata.get("dataset") or {}).get("clips") or [] if c]
    folders = list(search) or ([Path(bundle.path).parent] if bundle.path else [])
    for folder in folders:
        for name in clips:
            if not isinstance(name, str) or safe_component(name) != name:  # metadata is data: no "../x", no "/x"
                continue
            candidate = Path(folder) / name
            if candidate.is_file():
                skeleton = load_clip(candidate, remove_tpose=False, use_sidecar=False).skeleton
                if skeleton.names == bundle.skeleton_names:
                    return skeleton
    raise CourtsideError("the model bundle does not carry its skeleton's rest offsets and none of its training "
                         "clips was found; give the character's skeleton (a BVH file of it)", bundle.path)
