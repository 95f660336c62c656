"""Bone maps for retargeting: body chains (by role) -> the bones of one skeleton.

A `BoneMap` names, for every body chain, the bones of a skeleton that make it, root end first:
single-bone chains (`hips`, `left_hand`, ...) and the two chains whose bone counts differ between
rigs (`spine`: hips to neck, `neck`: spine to head). `auto_map` builds one from the roles that
`core.roles` detects by name; the user can override any row and save it as a JSON preset:

    {"format": "courtside-bone-map", "version": 1, "name": "my rig",
     "chains": {"hips": ["pelvis"], "spine": ["spine_01", "spine_02"], ...}}

Every field is checked on reading (the error names the file and the field) and before writing.

A rig that Rigify generated (`is_generated_rigify`: MCH- and ORG- bones) is mapped to its FK controls
(`rigify_controls`): their chains, the ORG bones they move (the body the retarget poses, in the metarig's
hierarchy), and the IK/FK and follow switches its strip keys.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

from .atomic import write_text_atomic
from .errors import CourtsideError
from .jsonfile import read_json
from .names import file_in
from .roles import classify, detect_roles, joint_kinds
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
    if is_generated_rigify(skeleton.names):
        return rigify_controls(skeleton.names, name=name).controls
    roles = detect_roles(skeleton)
    chains = {c: [roles[c]] for c in CHAINS if c not in MULTI_BONE_CHAINS and roles.get(c)}
    path = roles.get("spine") or []
    kind_of = {n: role for n, (_, role) in zip(skeleton.names, joint_kinds(skeleton))}
    kinds = [kind_of[b] for b in path]
    first_neck = kinds.index("neck") if "neck" in kinds else len(path)
    chains["spine"], chains["neck"] = list(path[:first_neck]), list(path[first_neck:])
    return BoneMap(name=name, chains={c: v for c, v in chains.items() if v})


# -- Rigify's generated rig -----------------------------------------------------------------------------------------
# Its DEF- and ORG- bones follow the controls through constraints: keys on them would not show. So a take
# is retarget onto its ORG bones (the metarig's body, as one anatomical hierarchy) and baked onto the FK
# controls that drive them; `core.retarget.control_take` turns the one into the other.
RIGIFY_LIMB_CONTROLS = {"shoulder": "shoulder", "upper_arm": "upper_arm_fk", "forearm": "forearm_fk",
                        "hand": "hand_fk", "upper_leg": "thigh_fk", "lower_leg": "shin_fk", "foot": "foot_fk",
                        "toe": "toe_fk"}
RIGIFY_SIDES = {"left": "L", "right": "R"}
RIGIFY_HIPS, RIGIFY_PELVIS_FK, RIGIFY_NECK, RIGIFY_HEAD = "torso", "spine_fk", "neck", "head"
RIGIFY_AT_REST = ("hips", "chest")  # the torso's hips and chest controls: keyed at rest (the spine FK bends it)
# Custom properties keyed on the baked strip: the limbs in FK (IK_FK 1: FK; FK_limb_follow 0: the limb in its
# parent's space), the neck and head following the chest and neck (a plain FK chain, like the source's).
RIGIFY_LIMB_SWITCHES = {"IK_FK": 1.0, "FK_limb_follow": 0.0}
RIGIFY_LIMB_PARENTS = ("upper_arm_parent", "thigh_parent")
RIGIFY_TORSO_SWITCHES = {"neck_follow": 1.0, "head_follow": 1.0}
_RIGIFY_SPINE_FK = re.compile(r"^spine_fk\.(\d{3})$")
_ORG_SPINE = re.compile(r"^ORG-spine(?:\.(\d{3}))?$")


def is_generated_rigify(names) -> bool:
    """A rig that Rigify generated: mechanism (MCH-) and original (ORG-) bones beside its controls."""
    return any(n.startswith("MCH-") for n in names) and any(n.startswith("ORG-") for n in names)


@dataclass
class RigifyControls:
    """How a take reaches a generated Rigify rig: the body chains on its controls (what Auto Map shows,
    what the user may override), the same chains on its ORG bones (the body the retarget poses: `proxy`,
    with `proxy_parents` the anatomical hierarchy its ORG spine lacks), which ORG bone each keyed control
    takes its world rotation from (`driven`; a control driving several, the neck, aims at the bone after
    them), the controls keyed at rest, and the custom properties keyed on the strip."""

    controls: BoneMap
    proxy: BoneMap
    proxy_names: list
    proxy_parents: list
    driven: dict  # control -> [ORG bones it moves], the first the one whose rotation it takes
    aim_at: dict  # control -> the ORG bone whose head its end carries (the neck: the head)
    at_rest: list
    switches: list  # (pose bone, custom property, value)

    @property
    def keyed(self) -> list[str]:
        return list(self.driven) + list(self.at_rest)


def _org_of(control: str, names) -> list[str]:
    """The ORG bones a Rigify control moves, by Rigify's naming ([] when it is none of its controls)."""
    if control == RIGIFY_HIPS:
        return ["ORG-spine"]
    if control == RIGIFY_PELVIS_FK:
        return ["ORG-spine"]
    m = _RIGIFY_SPINE_FK.match(control)
    if m:
        return [f"ORG-spine.{m.group(1)}"]
    spine = sorted((int(m.group(1) or 0), n) for n in names if (m := _ORG_SPINE.match(n)))
    if control == RIGIFY_NECK:
        return [n for _, n in spine if classify(n)[1] == "neck"]
    if control == RIGIFY_HEAD:
        return [n for _, n in spine if classify(n)[1] == "head"]
    for part, prefix in RIGIFY_LIMB_CONTROLS.items():
        for s in RIGIFY_SIDES.values():
            if control == f"{prefix}.{s}":
                return [f"ORG-{prefix.removesuffix('_fk')}.{s}"]
    return []


def rigify_controls(names, bone_map: BoneMap | None = None, name: str = "rig") -> RigifyControls:
    """The controls of a generated Rigify rig with bones `names` (from Rigify's human metarig) that a take
    is baked onto: `bone_map` names them per chain (None: Rigify's names). Raises a CourtsideError naming
    the empty required chains, the controls the rig lacks, or a bone that is no FK control of the rig."""
    names = list(names)
    present = set(names)
    if bone_map is None:
        chains = {"hips": [RIGIFY_HIPS], "neck": [RIGIFY_NECK], "head": [RIGIFY_HEAD],
                  "spine": sorted(n for n in names if _RIGIFY_SPINE_FK.match(n))}
        for side, s in RIGIFY_SIDES.items():
            for part, prefix in RIGIFY_LIMB_CONTROLS.items():
                chains[f"{side}_{part}"] = [f"{prefix}.{s}"]
        bone_map = BoneMap(name=name, chains={c: [b for b in v if b in present] for c, v in chains.items()})
        bone_map.chains = {c: v for c, v in bone_map.chains.items() if v}
    missing = bone_map.missing()
    if missing:
        raise CourtsideError(f"the generated Rigify rig '{name}' lacks the FK controls for {', '.join(missing)} "
                             "(generate it from Rigify's human metarig, or name them in the bone map)")
    absent = [b for c in CHAINS for b in bone_map.bones(c) if b not in present]
    if absent:
        raise CourtsideError(f"the bone map '{bone_map.name}' names bones that the rig '{name}' does not have: "
                             f"{', '.join(absent)}")
    proxy, driven, aim_at = {}, {}, {}
    for chain in CHAINS:
        orgs = []
        for control in bone_map.bones(chain):
            moved = [b for b in _org_of(control, names) if b in present]
            if not moved:
                raise CourtsideError(f"'{control}' ({chain}) is not one of the FK controls of the Rigify rig "
                                     f"'{name}' (map {', '.join(sorted(set(RIGIFY_LIMB_CONTROLS.values())))}, "
                                     "torso, spine_fk.NNN, neck, head, with .L / .R)")
            driven[control] = moved
            orgs += moved
        if orgs:
            proxy[chain] = orgs
    if RIGIFY_PELVIS_FK in present and RIGIFY_PELVIS_FK not in driven:
        driven[RIGIFY_PELVIS_FK] = ["ORG-spine"]  # the pelvis's own FK control, under the spine's
    head_org = proxy["head"][0]
    for control in bone_map.bones("neck"):
        aim_at[control] = head_org
    proxy_map = BoneMap(name=f"{bone_map.name} (ORG)", chains=proxy)
    # The ORG bones' anatomical hierarchy (in the rig, the spine's hang from its tweak controls).
    proxy_names, parents = [], []

    def add(bones, parent):
        for b in bones:
            proxy_names.append(b)
            parents.append(proxy_names.index(parent) if parent is not None else -1)
            parent = b
        return parent

    top = add(proxy_map.bones("hips") + proxy_map.bones("spine"), None)
    add(proxy_map.bones("neck") + proxy_map.bones("head"), top)
    for side in SIDES:
        add([proxy_map.bones(f"{side}_{p}")[0] for p in ("upper_leg", "lower_leg", "foot", "toe")
             if proxy_map.bones(f"{side}_{p}")], proxy_map.bones("hips")[0])
        add([proxy_map.bones(f"{side}_{p}")[0] for p in ("shoulder", "upper_arm", "forearm", "hand")
             if proxy_map.bones(f"{side}_{p}")], top)
    switches = [(f"{bone}.{s}", prop, value) for bone in RIGIFY_LIMB_PARENTS for s in RIGIFY_SIDES.values()
                for prop, value in RIGIFY_LIMB_SWITCHES.items()]
    switches += [(RIGIFY_HIPS, prop, value) for prop, value in RIGIFY_TORSO_SWITCHES.items()]
    return RigifyControls(bone_map, proxy_map, proxy_names, parents, driven, aim_at,
                          [b for b in RIGIFY_AT_REST if b in present and b not in driven], switches)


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


__all__ = ["BoneMap", "CHAINS", "REQUIRED_CHAINS", "RigifyControls", "auto_map", "is_generated_rigify", "rigify_controls", "bone_map_from_json", "read_bone_map",
           "save_bone_map"]
