"""Bone maps for retargeting: body chains (by role) -> the bones of one skeleton.

A `BoneMap` names, for every body chain, the bones of a skeleton that make it, root end first:
single-bone chains (`hips`, `left_hand`, ...) and the two chains whose bone counts differ between
rigs (`spine`: hips to neck, `neck`: spine to head). `auto_map` builds one from the roles that
`core.roles` detects by name; the user can override any row and save it as a JSON preset:

    {"format": "courtside-bone-map", "version": 1, "name": "my rig",
     "chains": {"hips": ["pelvis"], "spine": ["spine_01", "spine_02"], ...}}

Every field is checked on reading (the error names the file and the field) and before writing.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

from .atomic import write_text_atomic
from .errors import CourtsideError
from .jsonfile import read_json
from .names import file_in
from .roles import detect_roles, joint_kinds
from .skeleton import Skeleton

FORMAT = "courtside-bone-map"
VERSION = 1
SIDES = ("left", "right")
LIMB_PARTS = ("shoulder", "upper_arm", "forearm", "hand", "upper_leg", "lower_leg", "foot", "toe")
CENTRE_CHAINS = ("hips", "spine", "neck", "head")
CHAINS = CENTRE_CHAINS + tuple(f"{side}_{part}" for side in SIDES for part in LIMB_PARTS)
MULTI_BONE_CHAINS = ("spine", "neck")  # the others hold one bone
# What a humanoid retarget cannot do without: the legs, the arms, the torso's ends.
REQUIRED_CHAINS = ("hips", "head") + tuple(f"{side}_{part}" for side in SIDES
                                           for part in ("upper_arm", "forearm", "hand", "upper_leg", "lower_leg", "foot"))


@dataclass
class BoneMap:
    name: str = "auto"
    chains: dict = field(default_factory=dict)  # chain -> [bone names], root end first

    def bones(self, chain: str) -> list[str]:
        return list(self.chains.get(chain) or [])

    def missing(self) -> list[str]:
        """The required chains that name no bone."""
        return [c for c in REQUIRED_CHAINS if not self.chains.get(c)]

    def check_against(self, skeleton: Skeleton, what: str = "the target") -> "BoneMap":
        """Raise a CourtsideError naming the empty required chains, or the bones `skeleton` lacks."""
        missing = self.missing()
        if missing:
            raise CourtsideError(f"{what} is not a humanoid the retarget can use: no bones for "
                                 f"{', '.join(missing)} (map them by hand in a bone map preset)")
        absent = [b for c in CHAINS for b in self.bones(c) if b not in skeleton.names]
        if absent:
            raise CourtsideError(f"the bone map '{self.name}' names bones that {what} does not have: "
                                 f"{', '.join(absent)}")
        return self

    def to_json(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "name": self.name,
                "chains": {c: self.bones(c) for c in CHAINS if self.chains.get(c)}}


def auto_map(skeleton: Skeleton, name: str = "auto") -> BoneMap:
    """The map that the detected roles give: the path from the hips to the head split by name into
    spine and neck (a bone named neither counts as spine below the first neck bone, as neck above)."""
    if any(n.startswith("MCH-") for n in skeleton.names) and any(n.startswith("ORG-") for n in skeleton.names):
        raise CourtsideError(f"'{name}' is a generated Rigify rig: its bones follow the controls' constraints, so "
                             "keys on them would not show; retarget onto its metarig (then generate the rig "
                             "again), or map the bones of a deform-only export in a bone map preset")
    roles = detect_roles(skeleton)
    chains = {c: [roles[c]] for c in CHAINS if c not in MULTI_BONE_CHAINS and roles.get(c)}
    path = roles.get("spine") or []
    kind_of = {n: role for n, (_, role) in zip(skeleton.names, joint_kinds(skeleton))}
    kinds = [kind_of[b] for b in path]
    first_neck = kinds.index("neck") if "neck" in kinds else len(path)
    chains["spine"], chains["neck"] = list(path[:first_neck]), list(path[first_neck:])
    return BoneMap(name=name, chains={c: v for c, v in chains.items() if v})


def bone_map_from_json(data, source=None) -> BoneMap:
    """A BoneMap from parsed JSON, every field checked; errors name `source` and the field."""
    def fail(problem):
        raise CourtsideError(problem, source)

    if not isinstance(data, dict):
        fail("a bone map must be a JSON object")
    if data.get("format") != FORMAT:
        fail(f'field "format" must be "{FORMAT}"')
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        fail('field "version" must be a positive whole number')
    if version > VERSION:
        fail(f"bone map version {version} is newer than this Courtside reads ({VERSION})")
    unknown = sorted(set(data) - {"format", "version", "name", "chains"})
    if unknown:
        fail(f"unknown fields {', '.join(unknown)}")
    name = data.get("name", "")
    if not isinstance(name, str) or not name.strip():
        fail('field "name" must be a non-empty text')
    chains = data.get("chains")
    if not isinstance(chains, dict):
        fail('field "chains" must be an object of chain -> list of bone names')
    seen = {}
    for chain, bones in chains.items():
        where = f'field "chains.{chain}"'
        if chain not in CHAINS:
            fail(f"{where}: unknown chain (known: {', '.join(CHAINS)})")
        if not isinstance(bones, list) or not all(isinstance(b, str) and b for b in bones):
            fail(f"{where} must be a list of bone names")
        if chain not in MULTI_BONE_CHAINS and len(bones) > 1:
            fail(f"{where} holds one bone, not {len(bones)}")
        for b in bones:
            if b in seen:
                fail(f"{where}: bone '{b}' is already mapped to {seen[b]}")
            seen[b] = chain
    return BoneMap(name=name, chains={c: list(v) for c, v in chains.items() if v})


def read_bone_map(path) -> BoneMap:
    return bone_map_from_json(read_json(path, "bone map"), path)


def save_bone_map(folder, bone_map: BoneMap):
    """Write the map as `<folder>/<safe name>.json` (atomically); returns the path."""
    data = bone_map.to_json()
    bone_map_from_json(data, f"bone map '{bone_map.name}'")  # never write what could not be read back
    path = file_in(folder, bone_map.name, ".json", fallback="bone_map")
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")
    return path


__all__ = ["BoneMap", "CHAINS", "REQUIRED_CHAINS", "auto_map", "bone_map_from_json", "read_bone_map",
           "save_bone_map"]
