"""Bone roles and left/right mirror pairs, detected from joint names.

Works for CMU (MotionBuilder-friendly: LeftUpLeg, LHipJoint, LThumb; ASF: lfemur, lhand), Mixamo
(mixamorig:LeftArm), 3ds Max Biped (Bip01 L Thigh) and 3ds Max BVH (LeftHip, LeftCollar, lhand,
LFingers), Blender (thigh.L, hand_l), Rigify (DEF- / ORG- bones: DEF-thigh.L.001, DEF-spine.004;
FK controls: upper_arm_fk.L), the Unreal mannequin (pelvis, spine_01, thigh_l, calf_l, ball_l,
upperarm_l), keypoint sets (L_Wrist, left_wrist, L_Ankle, Pelvis) and the paper's 26-bone set. Roles are a plain dict of names, so users can edit them and they serialise
into the sidecar as they are.

Keypoint and 3ds Max skeletons name a joint after the point it sits at: `L_Hip` / `LeftShoulder`
start the upper leg / upper arm there. So a hip or shoulder joint is the upper leg / upper arm
when its side has no joint named as one (`detect_roles` resolves this from the hierarchy).
"""
from __future__ import annotations

import re

import numpy as np

from .skeleton import Skeleton

# Roles the motion engine needs; the posture set is derived, the rest must be found.
REQUIRED_ROLES = ("hips", "head", "left_hand", "right_hand", "left_foot", "right_foot")

# Base names (side token removed, lower case, separators removed) -> limb role.
_LIMB_PATTERNS = [
    ("finger", r"(fingers?|thumb|index|middle|ring|pinky|little|hand(index|thumb|middle|ring|pinky))(base)?\d*"),
    ("toe", r"(toebase|(big|small)?toes?|toe_?end|ball(of)?foot|ball|footindex)\d*"),
    ("upper_leg", r"(upleg|upperleg|thigh|femur)\d*"),
    ("lower_leg", r"(leg|lowerleg|calf|shin|knee|tibia)\d*"),
    ("foot", r"(foot|ankle)\d*"),
    ("shoulder", r"(shoulder|clavicle|collar|thorax)\d*"),
    ("forearm", r"(forearm|lowerarm|elbow|radius)\d*"),
    ("upper_arm", r"(arm|upperarm|humerus)\d*"),
    ("hand", r"(hand|wrist)\d*"),
    ("hip_joint", r"(hipjoint|hip)\d*"),
]
_CENTER_PATTERNS = [
    ("hips", r"(hips|pelvis|root|hip)"),
    ("head", r"head"),
    ("neck", r"(lower|upper)?neck\d*"),
    ("spine", r"(spine|chest|upperchest|lowerback|upperback|abdomen|torso|back|thorax)\d*"),
]
BALL_NAMES = re.compile(r"^(basket)?ball\d*$")  # a centre joint: Unreal's ball_l is a toe
# Rigify's human metarig names its torso one chain: spine (the hips), .001-.003, .004-.005 (neck), .006 (head).
_RIGIFY_SPINE = re.compile(r"^(?:DEF|ORG)-spine(?:\.(\d{3}))?$")
_RIGIFY_SPINE_ROLES = ("hips", "spine", "spine", "spine", "neck", "neck", "head")
# Rig machinery that is not a body part: Rigify mechanism / widget / tweak bones, IK and pole controls.
_NOT_A_BODY_PART = re.compile(r"^(MCH|VIS|WGT)[-_]|^(tweak|ik)_|"
                              r"_(ik|tweak|parent|target|pole|socket|twist|master)(?=[._\d]|$)", re.IGNORECASE)
# Rigify deform / original copies and FK controls are named after the bone they move.
_RIGIFY_PREFIX = re.compile(r"^(DEF|ORG)-")
_FK_SUFFIX = re.compile(r"_fk(?=[._\-]|$)")
# Body words that a bare lower-case side letter may precede (ASF / 3ds Max BVH: lhand, rfemur, lhipjoint).
_PREFIXED_WORDS = ("hipjoint|hip|femur|upleg|thigh|knee|tibia|leg|shin|calf|ankle|foot|toes?|clavicle|collar|shoulder|"
                   "humerus|uparm|arm|elbow|radius|forearm|wrist|hand|fingers?|thumb|index|middle|ring|pinky")

# Side tokens, tried in order: (regex with one group for the side letter/word, left, right).
_SIDE_RULES = [
    (re.compile(r"(Left|Right)"), "Left", "Right"),
    (re.compile(r"(left|right)"), "left", "right"),
    (re.compile(r"(LEFT|RIGHT)"), "LEFT", "RIGHT"),
    (re.compile(r"(?<=[ _.\-:])([LR])(?=[ _.\-])"), "L", "R"),  # Bip01 L Thigh, l_hand style
    (re.compile(r"(?<=[ _.\-:])([lr])(?=[ _.\-])"), "l", "r"),
    (re.compile(r"[._\-]([LR])(?=(\.\d{3})?$)"), "L", "R"),  # thigh.L, hand_R, Rigify segments thigh.L.001
    (re.compile(r"[._\-]([lr])$"), "l", "r"),  # hand_l
    (re.compile(r"^(?:[^:]*:)?([LR])(?=[A-Z_.\- ])"), "L", "R"),  # LHipJoint, LThumb, R_Hand
    (re.compile(r"^(?:[^:]*:)?([lr])(?=[_.\-])"), "l", "r"),  # l_hand
    (re.compile(rf"^(?:[^:]*:)?([lr])(?=(?:{_PREFIXED_WORDS})\d*$)"), "l", "r"),  # lhand, rfemur
]


def strip_namespace(name: str) -> str:
    """'mixamorig:LeftArm' -> 'LeftArm', 'Bip01 L Thigh' -> 'L Thigh', 'DEF-thigh.L' -> 'thigh.L'."""
    name = _RIGIFY_PREFIX.sub("", name.rsplit(":", 1)[-1].rsplit("|", 1)[-1])
    return re.sub(r"^(Bip\d+|Bone\d*)\s+", "", name)


def side_of(name: str) -> tuple[str | None, str]:
    """('left' | 'right' | None, base name without the side token), from the joint name."""
    short = strip_namespace(name)
    for rule, left, right in _SIDE_RULES:
        m = rule.search(short)
        if m:
            side = "left" if m.group(1) == left else "right"
            base = short[: m.start(1)] + short[m.end(1):]
            return side, base
    return None, short


def _normalise(base: str) -> str:
    return re.sub(r"[\s_.\-:]", "", base).lower()


def classify(name: str) -> tuple[str | None, str | None]:
    """(side, role) for one joint name; role None when the name says nothing we know."""
    rigify = _RIGIFY_SPINE.match(name)
    if rigify:
        segment = int(rigify.group(1) or 0)
        return None, _RIGIFY_SPINE_ROLES[segment] if segment < len(_RIGIFY_SPINE_ROLES) else None
    side, base = side_of(name)
    if _NOT_A_BODY_PART.search(name.rsplit(":", 1)[-1]):
        return side, None
    key = _normalise(_FK_SUFFIX.sub("", base))
    if side is None and BALL_NAMES.match(key):
        return None, "ball"
    if side is not None:
        for role, pattern in _LIMB_PATTERNS:
            if re.fullmatch(pattern, key):
                return side, role
        return side, None
    for role, pattern in _CENTER_PATTERNS:
        if re.fullmatch(pattern, key):
            return None, role
    if re.fullmatch(r"(head|skull)(top|end|site|_?end)\d*", key):
        return None, "head_end"
    return None, None


def mirror_name(name: str) -> str | None:
    """The name with its side token swapped, or None for a centre joint."""
    short = strip_namespace(name)
    prefix = name[: len(name) - len(short)]
    for rule, left, right in _SIDE_RULES:
        m = rule.search(short)
        if m:
            swapped = right if m.group(1) == left else left
            return prefix + short[: m.start(1)] + swapped + short[m.end(1):]
    return None


def mirror_pairs(names) -> list[tuple[str, str]]:
    """(left, right) name pairs present in the skeleton, in skeleton order of the left joint."""
    present = set(names)
    pairs = []
    for name in names:
        side, _ = side_of(name)
        other = mirror_name(name)
        if side == "left" and other in present:
            pairs.append((name, other))
    return pairs


def mirror_permutation(names, pairs) -> np.ndarray:
    """Index array swapping each left joint with its right partner (identity for centre joints)."""
    index = {n: i for i, n in enumerate(names)}
    perm = np.arange(len(names))
    for left, right in pairs:
        perm[index[left]], perm[index[right]] = index[right], index[left]
    return perm


def joint_kinds(skeleton: Skeleton) -> list[tuple[str | None, str | None]]:
    """(side, role) per joint: `classify` by name, then the hierarchy where names are ambiguous.

    A side without a joint named as the upper arm (leg) takes the forearm's (lower leg's) nearest
    named ancestor as it when that one is named as a shoulder (hip): keypoint `L_Shoulder` under
    `L_Thorax`, 3ds Max `LeftShoulder` under `LeftCollar`, `LeftHip` above `LeftKnee`.
    """
    kinds = [classify(n) for n in skeleton.names]
    if "spine.006" in skeleton.names:  # Rigify's human metarig: its torso is one chain named spine.NNN
        for j, n in enumerate(skeleton.names):
            m = _RIGIFY_SPINE.match(f"ORG-{n}")
            if m and int(m.group(1) or 0) < len(_RIGIFY_SPINE_ROLES):
                kinds[j] = (None, _RIGIFY_SPINE_ROLES[int(m.group(1) or 0)])
    for side in ("left", "right"):
        for upper, lower, named_as in (("upper_arm", "forearm", "shoulder"), ("upper_leg", "lower_leg", "hip_joint")):
            if (side, upper) in kinds or (side, lower) not in kinds:
                continue
            j = int(skeleton.parents[kinds.index((side, lower))])
            while j >= 0 and kinds[j][1] is None:
                j = int(skeleton.parents[j])
            if j >= 0 and kinds[j] == (side, named_as):
                kinds[j] = (side, upper)
    return kinds


def detect_roles(skeleton: Skeleton) -> dict:
    """Role -> joint name (or list of names for 'spine' and 'posture').

    Limb roles are the first (closest to the root) joint of each kind per side; the spine chain is
    the path from the hips to the head; the posture set is every joint but fingers, the ball and
    whatever hangs below a hand (the hand's own extra joints: 3ds Max `lhand` under `LeftWrist`).
    """
    roles: dict = {}
    kinds = joint_kinds(skeleton)
    for j, (side, role) in enumerate(kinds):
        if role is None:
            continue
        key = f"{side}_{role}" if side else role
        if role in ("spine", "finger"):
            continue
        roles.setdefault(key, skeleton.names[j])
    # Unreal's root (a ground bone above the pelvis) and Biped's pelvis (above the spine) are both
    # hips by name: the hips are the deepest of them above both upper legs.
    legs = [skeleton.index(roles[k]) for k in ("left_upper_leg", "right_upper_leg") if k in roles]
    if legs:
        above = set.intersection(*(set(_ancestors(skeleton.parents, j)) for j in legs))
        named = [j for j in sorted(above) if kinds[j] == (None, "hips")]
        if named:
            roles["hips"] = skeleton.names[named[-1]]
    # The hips are the root of the body: prefer the actual root over a later "hip" match.
    body_roots = [j for j, p in enumerate(skeleton.parents) if p < 0 and kinds[j][1] != "ball"]
    if "hips" not in roles and body_roots:
        roles["hips"] = skeleton.names[body_roots[0]]
    if "head" in roles and "hips" in roles:
        chain = []
        j = skeleton.parents[skeleton.index(roles["head"])]
        hips = skeleton.index(roles["hips"])
        while j >= 0 and j != hips:
            chain.append(skeleton.names[j])
            j = skeleton.parents[j]
        roles["spine"] = chain[::-1]
    below_hand = np.zeros(len(skeleton), dtype=bool)
    hands = {skeleton.index(roles[k]) for k in ("left_hand", "right_hand") if k in roles}
    for j, p in enumerate(skeleton.parents):  # parents come first
        below_hand[j] = p >= 0 and (p in hands or below_hand[p])
    roles["posture"] = [n for n, (side, role), below in zip(skeleton.names, kinds, below_hand)
                        if role not in ("finger", "ball") and not below]
    ball = [n for n, (_, role) in zip(skeleton.names, kinds) if role == "ball"]
    if ball:
        roles["ball"] = ball[0]
    return roles


def _ancestors(parents, joint: int) -> list[int]:
    """The joints above `joint`, nearest first."""
    out, j = [], int(parents[joint])
    while j >= 0:
        out.append(j)
        j = int(parents[j])
    return out


def missing_roles(roles: dict, required=REQUIRED_ROLES) -> list[str]:
    return [r for r in required if not roles.get(r)]
