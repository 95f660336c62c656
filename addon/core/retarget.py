"""Retargeting a Take onto another humanoid skeleton: world-space bone rotations relative to each rest.

A Take's rotations are relative to its skeleton's rest pose (identity rest rotations, BVH
semantics), so a joint's world rotation W_s says how far the bone has turned from its rest. The
target bone mapped to it turns the same way after a fixed rest alignment C that turns the target's
rest bone onto the source's: W_t = W_s C. The target's world bone direction is then the source's
exactly, whatever the two rest poses (T-pose or A-pose); bone rolls live in the rest frames that
`core.bonespace` applies afterwards, so they cancel too. C is the shortest arc for limb bones and
a frame alignment (the bone and the body's left-right axis) for the hips, spine, neck and head. A
foot's C aligns the floor and the left-right axis instead: rest feet stand flat on the floor, so the
foot turns from its rest as the source's does and its sole tilts as the source's (a foot of another
shape, Rigify's with its ankle higher above the toes, would tilt by the difference of the rest bones'
pitch if its bone copied the source's direction: 19 degrees heel down, the heel under the floor).

Chains with different bone counts (spine, neck) share the chain's rotation by rest length: the
source chain's rotations relative to the bone above it, sampled at each target bone's end
(`_sample_chain`): 3 source bones onto 1 give it the top one's rotation, 1 onto 3 spread it.
Target bones the map leaves out (twist segments, fingers, a root bone) turn with their parent.

Proportions: the path of the top of the legs (the upper legs' midpoint, where the hips carry them)
is scaled by the leg-length ratio about the take's start on the floor, so its height over the floor
is that ratio of the source's whatever the height of each rig's hips joint above it. Then two-bone IK
(`core.runtime.foot_ik`) pins the ends of planted feet (toe tips; the take's foot contacts) to the
source's scaled the same way (the foot keeps its rotation); the same goal holds wherever the source's
sole is near the floor and blends smoothly into the transferred pose as the foot rises and away from
its contacts (`_foot_weight`), so a foot of another shape neither pops at its contacts nor dips into
the floor between them. It also moves a hand that holds the ball (its hand contact)
so that the ball sits on its palm where it sat on the source's; where the arm cannot reach (other
arm proportions), the ball moves onto the palm instead, faded in and out around the hold.

A control rig (Rigify's generated rig) is retargeted onto its ORG bones; `control_take` turns that into
keys on the controls that drive them.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from . import quat
from .ball import BALL_RADIUS_M
from .contacts import CONTACT_BONES
from .errors import CourtsideError
from .retarget_map import CHAINS, MULTI_BONE_CHAINS, SIDES, BoneMap, RigifyControls, auto_map, is_generated_rigify
from .runtime.foot_ik import apply_two_bone, rotation_between, sole_offsets, two_bone_ik
from .runtime.rig import HAND_OFFSET
from .runtime.vectors import smoothstep
from .skeleton import Skeleton, forward_kinematics
from .take import Take

CONTACT_ON = 0.5  # a contact value above this is a planted foot / a hand on the ball
MAX_LEG_RATIO = 3.0  # legs 3 times longer or shorter: different units, not a different body
FOOT_BLEND_S = 0.2  # a foot's pin fades in and out over this around each contact
FOOT_NEAR_M = (0.04, 0.12)  # the source's sole this high: its foot end followed fully / not at all
FOOT_EASE_S = 0.2  # ... and that weight eased over this, so a quick step does not pop the foot
IK_TOLERANCE_M = 1e-6  # an IK goal this close to the chain's end is left alone
BALL_BLEND_S = 0.2  # a held ball the hand cannot reach moves onto the palm, faded in / out over this
ROOT_YAW_SMOOTHING_S = 0.25  # root motion: the facing through a Gaussian of this sigma (seconds)
FLOOR_UP = np.array([0.0, 0.0, 1.0])  # the floor's normal; rest poses stand on it
LEG_PARTS = ("upper_leg", "lower_leg", "foot")
ARM_PARTS = ("upper_arm", "forearm", "hand")


@dataclass
class Retargeted:
    take: Take  # on the target skeleton
    leg_ratio: float  # target leg length / source leg length: the scale of the root's path
    foot_goals: np.ndarray  # (F, 2, 3) where each planted foot end was pinned (left, right); NaN: not planted
    palm_goals: np.ndarray  # (F, 2, 3) where the IK put each palm to hold the ball; NaN: not holding
    ball_offsets: np.ndarray  # (F, 2, 3) the held ball's centre from the source's palm; NaN: not holding
    palms: np.ndarray  # (F, 2, 3) the target's palm centres after the IK (the ball sits at goal + miss)
    source_map: BoneMap
    target_map: BoneMap
    foot_weights: np.ndarray  # (F, 2) how far each foot end follows the source's (1: planted or near the floor)


class _Body:
    """A skeleton's mapped chains as joint indices, and its rest directions."""

    def __init__(self, skeleton: Skeleton, bone_map: BoneMap):
        self.skeleton = skeleton
        self.rest = skeleton.rest_positions()
        self.chain = {c: [skeleton.index(b) for b in bone_map.bones(c)] for c in CHAINS}
        self.one = {c: bones[0] for c, bones in self.chain.items() if bones and c not in MULTI_BONE_CHAINS}
        # Each mapped bone points at the next joint along the body's chains.
        self.next = {}
        torso = [self.one["hips"]] + self.chain["spine"] + self.chain["neck"] + [self.one["head"]]
        for a, b in zip(torso[1:-1], torso[2:]):
            self.next[a] = b
        for side in SIDES:
            for parts in (("shoulder",) + ARM_PARTS, LEG_PARTS + ("toe",)):
                limb = [self.one[f"{side}_{p}"] for p in parts if f"{side}_{p}" in self.one]
                for a, b in zip(limb, limb[1:]):
                    self.next[a] = b
        self.up = self._unit(self.rest[self.one["head"]] - self.rest[self.one["hips"]])
        self.lateral = self._unit(self.rest[self.one["left_upper_leg"]] - self.rest[self.one["right_upper_leg"]])
        self.leg_length = float(np.mean([self.limb_length(side, LEG_PARTS) for side in SIDES]))

    @staticmethod
    def _unit(v):
        n = np.linalg.norm(v)
        if n < 1e-9:
            raise CourtsideError("two joints of the bone map sit at the same rest position")
        return v / n

    def limb_length(self, side: str, parts) -> float:
        j = [self.one[f"{side}_{p}"] for p in parts]
        return float(sum(np.linalg.norm(self.rest[b] - self.rest[a]) for a, b in zip(j, j[1:])))

    def aim(self, joint: int) -> np.ndarray:
        """The rest direction of the bone at `joint`: to the next mapped joint away from it (CMU's
        spine has bones of no length), else its first child away from it, its End Site, or on from
        its parent."""
        sk = self.skeleton
        ahead = self.next.get(joint)
        while ahead is not None:
            if np.linalg.norm(self.rest[ahead] - self.rest[joint]) > 1e-6:
                return self._unit(self.rest[ahead] - self.rest[joint])
            ahead = self.next.get(ahead)
        reach = self._first_reach(joint)
        if reach is not None:
            return self._unit(reach)
        if not np.isnan(sk.tails[joint, 0]) and np.linalg.norm(sk.tails[joint]) > 1e-6:
            return self._unit(sk.tails[joint])
        return self._unit(sk.offsets[joint])

    def _first_reach(self, joint: int):
        """The offset of the first child away from `joint`, looking below children of no length
        (CMU's LeftFingerBase sits on the wrist: its LeftHandIndex1 says where the hand points)."""
        for child in self.skeleton.children(joint):
            if np.linalg.norm(self.skeleton.offsets[child]) > 1e-6:
                return self.rest[child] - self.rest[joint]
            deeper = self._first_reach(child)
            if deeper is not None:
                return self.rest[child] - self.rest[joint] + deeper
        return None

    def legs_top(self, pos: np.ndarray) -> np.ndarray:
        """(F, 3) the midpoint of the upper legs' joints in a pose."""
        return np.mean([pos[:, self.one[f"{side}_upper_leg"]] for side in SIDES], axis=0)

    def foot_end(self, side: str, w: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(F, 3) the foot's end in a pose: the toe's End Site (else the toe joint, else the ankle),
        where the contact detector and the controller's foot locking measure a planted foot."""
        joint = self.one.get(f"{side}_toe", self.one[f"{side}_foot"])
        tail = self.skeleton.tails[joint]
        return pos[:, joint] + (0.0 if np.isnan(tail[0]) else quat.rotate(w[:, joint], tail))

    def lowest_sole(self, side: str, w: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(F,) the height of the foot's lowest point in a pose: of the heel (under the ankle) and the ball
        (under the toe joint) on the rest pose's sole (the lowest of the ankle, the toe joint and the toe's
        end, the foot flat), and the toe's end; as the controller's foot locks find a sole."""
        foot = self.one[f"{side}_foot"]
        toe = self.one.get(f"{side}_toe", foot)
        tail = self.skeleton.tails[toe]
        joints, offsets = sole_offsets(self.rest, foot, toe, np.zeros(3) if np.isnan(tail[0]) else tail)
        points = pos[:, joints] + quat.rotate(w[:, joints], np.broadcast_to(offsets, pos[:, joints].shape))
        return points[..., 2].min(axis=1)

    def palm(self, side: str, w: np.ndarray, pos: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """(F, 3) the palm centre of a pose: HAND_OFFSET (times `scale`) along the hand bone."""
        hand = self.one[f"{side}_hand"]
        return pos[:, hand] + scale * HAND_OFFSET * quat.rotate(w[:, hand], self.aim(hand))

    def chain_points(self, chain: str) -> list[int]:
        """The chain's joints and the joint it ends at (the next chain's first, or the head)."""
        bones = self.chain[chain]
        after = (self.chain["neck"] + [self.one["head"]])[0] if chain == "spine" else self.one["head"]
        return bones + [after]

    def chain_direction(self, chain: str) -> np.ndarray:
        """The rest direction from the chain's first joint to its end (the body's up for an empty one)."""
        points = self.rest[self.chain_points(chain)]
        span = points[-1] - points[0]
        return self._unit(span) if np.linalg.norm(span) > 1e-6 else self.up

    def chain_anchor(self, chain: str) -> int:
        """The joint above the chain: the hips for the spine, the top of the spine for the neck."""
        return (self.chain["spine"] or [self.one["hips"]])[-1] if chain == "neck" else self.one["hips"]

    def end_fractions(self, chain: str) -> np.ndarray:
        """Where each chain bone ends, as a fraction of the chain's rest length."""
        points = self.rest[self.chain_points(chain)]
        lengths = np.linalg.norm(np.diff(points, axis=0), axis=-1)
        return np.cumsum(lengths) / max(lengths.sum(), 1e-9)


def _frame_alignment(u_from, v_from, u_to, v_to) -> np.ndarray:
    """The rotation taking direction u_from onto u_to and the plane (u, v) onto (u_to, v_to)."""
    def frame(u, v):
        w = v - np.dot(v, u) * u
        w = w / np.linalg.norm(w)
        return np.stack([u, w, np.cross(u, w)], axis=-1)

    return quat.from_matrix(frame(u_to, v_to) @ frame(u_from, v_from).T)


def _sample_chain(q_knots: np.ndarray, f_knots: np.ndarray, f: float) -> np.ndarray:
    """Chain rotations (K+1, F, 4) at fractions f_knots (K+1,) (the first: 0, identity) sampled at f.
    The chain's end is its last bone's rotation, even after bones of no length (CMU's Spine1)."""
    if f >= f_knots[-1] - 1e-9:
        return q_knots[-1]
    k = int(np.clip(np.searchsorted(f_knots, f), 1, len(f_knots) - 1))
    t = np.clip((f - f_knots[k - 1]) / max(f_knots[k] - f_knots[k - 1], 1e-12), 0.0, 1.0)
    return quat.slerp(q_knots[k - 1], q_knots[k], t)


def _inherit(w: np.ndarray, mapped: np.ndarray, parents: np.ndarray, local: np.ndarray) -> None:
    """Unmapped joints keep their local rotation `local` (J or F, J, 4) under their parent, in place."""
    for j, p in enumerate(parents):
        if not mapped[j]:
            w[:, j] = local[..., j, :] if p < 0 else quat.multiply(w[:, p], local[..., j, :])


def _pose(skeleton: Skeleton, w: np.ndarray, hips: int, hips_pos: np.ndarray):
    """Local rotations and translations, world positions of the target with world rotations `w`
    and the hips joint at `hips_pos` (F, 3), whatever hangs above it."""
    parents = skeleton.parents
    par = np.where(parents < 0, 0, parents)
    local = quat.multiply(quat.conjugate(w[:, par]), w)
    local[:, parents < 0] = w[:, parents < 0]
    translations = np.repeat(skeleton.offsets[None], len(w), axis=0)
    p = int(parents[hips])
    if p < 0:
        translations[:, hips] = hips_pos
    else:
        _, pos = forward_kinematics(parents, local, translations)
        translations[:, hips] = quat.rotate(quat.conjugate(w[:, p]), hips_pos - pos[:, p])
    _, pos = forward_kinematics(parents, local, translations)
    return quat.make_continuous(local), translations, pos


def _transfer(src: _Body, dst: _Body, w_src: np.ndarray):
    """World rotations (F, J, 4) of the target's mapped bones from the source's, and which are mapped."""
    frames, joints = len(w_src), len(dst.skeleton)
    w = np.zeros((frames, joints, 4))
    mapped = np.zeros(joints, dtype=bool)

    def put(j, rotation):
        w[:, j] = rotation
        mapped[j] = True

    for chain in CHAINS:
        if chain in MULTI_BONE_CHAINS:
            continue
        s, t = src.one.get(chain), dst.one.get(chain)
        if s is None or t is None:
            continue
        if chain.endswith("_foot"):  # the rest soles (flat on the floor) onto each other, not the bones
            align = _frame_alignment(FLOOR_UP, dst.lateral, FLOOR_UP, src.lateral)
        elif chain in ("hips", "head"):
            aims = (dst.up, src.up) if chain == "hips" else (dst.aim(t), src.aim(s))
            align = _frame_alignment(aims[0], dst.lateral, aims[1], src.lateral)
        else:
            align = rotation_between(dst.aim(t), src.aim(s))
        put(t, quat.multiply(w_src[:, s], align))
    for chain in MULTI_BONE_CHAINS:
        s_bones, t_bones = src.chain[chain], dst.chain[chain]
        if len(s_bones) == len(t_bones):  # one to one, each bone aligned on its own
            for s, t in zip(s_bones, t_bones):
                put(t, quat.multiply(w_src[:, s], _frame_alignment(dst.aim(t), dst.lateral, src.aim(s), src.lateral)))
            continue
        if not t_bones:
            continue
        align = _frame_alignment(dst.chain_direction(chain), dst.lateral, src.chain_direction(chain), src.lateral)
        anchor = w_src[:, src.chain_anchor(chain)]
        if not s_bones:  # the target's chain turns with the bone above it
            for t in t_bones:
                put(t, quat.multiply(anchor, align))
            continue
        knots = np.concatenate([np.broadcast_to(quat.identity(), (1, frames, 4)),
                                quat.multiply(quat.conjugate(anchor)[None], w_src[:, s_bones].transpose(1, 0, 2))])
        f_knots = np.concatenate([[0.0], src.end_fractions(chain)])
        for t, f in zip(t_bones, dst.end_fractions(chain)):
            put(t, quat.multiply(anchor, quat.multiply(_sample_chain(knots, f_knots, f), align)))
    return w, mapped


class PoseTransfer:
    """The rotation transfer and proportion scaling of one skeleton onto another, pose by pose: what
    `retarget` does before its IK, and what a live session runs on every tick (maps: detected from the
    names unless given; the same refusals as `retarget`)."""

    def __init__(self, source: Skeleton, target: Skeleton, target_map: BoneMap | None = None,
                 source_map: BoneMap | None = None):
        self.source, self.target = source, target
        if is_generated_rigify(target.names):
            raise CourtsideError("the target is a generated Rigify rig: its bones follow its controls through "
                                 "constraints, so it is retargeted onto its ORG bones and baked onto its FK "
                                 "controls in Blender (Retarget Take, or courtside retarget --out FILE.blend)")
        self.source_map = (source_map or auto_map(source, "source")).check_against(source, "the take's skeleton")
        self.target_map = (target_map or auto_map(target, "target")).check_against(target, "the target")
        self.src, self.dst = _Body(source, self.source_map), _Body(target, self.target_map)
        self.ratio = self.dst.leg_length / self.src.leg_length
        if not 1.0 / MAX_LEG_RATIO <= self.ratio <= MAX_LEG_RATIO:
            raise CourtsideError(f"the target's legs are {self.dst.leg_length:.4g} long against the take's "
                                 f"{self.src.leg_length:.4g} m: the rig is in other units (scale it to metres)")
        # Unmapped bones: the source's rotation for a bone of the same name (fingers, hip joints), else rest.
        self.same = [(j, source.index(n)) for j, n in enumerate(target.names) if n in source.names]

    def origin(self, source_positions: np.ndarray, floor: float = 0.0) -> np.ndarray:
        """The point on the floor under the source's hips in the first pose, which scaling keeps."""
        hips = source_positions[0, self.src.one["hips"]]
        return np.array([hips[0], hips[1], floor])

    def scaled(self, points: np.ndarray, origin: np.ndarray, lift: float = 0.0) -> np.ndarray:
        """Source points scaled by the leg ratio about `origin` raised by `lift`."""
        base = origin + np.array([0.0, 0.0, lift])
        return base + self.ratio * (points - base)

    def scaled_ball(self, ball: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """The ball's centre scaled about its resting height (a bounce stays on the floor)."""
        return self.scaled(ball, origin, BALL_RADIUS_M)

    def world(self, rotations: np.ndarray, w_src: np.ndarray, p_src: np.ndarray, origin: np.ndarray):
        """The target's world rotations (F, J, 4) from the source's local `rotations` and world pose
        (w_src, p_src), which bones are mapped, the unmapped bones' local rotations, and where the
        hips joint goes (F, 3) so that the top of the legs follows the source's, scaled."""
        frames, joints = len(w_src), len(self.target)
        w, mapped = _transfer(self.src, self.dst, w_src)
        unmapped_local = np.broadcast_to(quat.identity(), (frames, joints, 4)).copy()
        for j, s in self.same:
            unmapped_local[:, j] = rotations[:, s]
        _inherit(w, mapped, self.target.parents, unmapped_local)
        hips_s, hips_t = self.src.one["hips"], self.dst.one["hips"]
        # The top of the legs (the upper legs' midpoint) follows the source's, scaled: rigs place their
        # hips joint at other heights above it (Rigify's metarig: 10 cm higher than CMU's).
        provisional = _pose(self.target, w, hips_t, p_src[:, hips_s])[2]
        hips_pos = p_src[:, hips_s] + self.scaled(self.src.legs_top(p_src), origin) - self.dst.legs_top(provisional)
        return w, mapped, unmapped_local, hips_pos

    def pose(self, rotations: np.ndarray, translations: np.ndarray, origin: np.ndarray):
        """The target's local rotations (F, J, 4), translations (F, J, 3) and world positions for source
        poses (local rotations and translations), without the contact IK."""
        w_src, p_src = forward_kinematics(self.source.parents, rotations, translations)
        w, _, _, hips_pos = self.world(rotations, w_src, p_src, origin)
        return _pose(self.target, w, self.dst.one["hips"], hips_pos)


def retarget(take: Take, target: Skeleton, target_map: BoneMap | None = None, source_map: BoneMap | None = None,
             *, foot_ik: bool = True, hand_ik: bool = True, floor: float = 0.0) -> Retargeted:
    """The take on `target` (maps: detected from the names unless given). Raises a CourtsideError
    naming the missing chains when either skeleton is not a humanoid the maps cover, and one naming
    both leg lengths when the skeletons are in different units."""
    take.validate()
    transfer = PoseTransfer(take.skeleton, target, target_map, source_map)
    src, dst, ratio = transfer.src, transfer.dst, transfer.ratio
    w_src, p_src = take.world()
    frames = take.frames
    origin = transfer.origin(p_src, floor)

    def scaled(points):
        return transfer.scaled(points, origin)

    w, mapped, unmapped_local, hips_pos = transfer.world(take.rotations, w_src, p_src, origin)
    hips_t = dst.one["hips"]
    _, _, pos = _pose(target, w, hips_t, hips_pos)
    ball = None if take.ball is None else transfer.scaled_ball(take.ball, origin)
    contacts = np.zeros((frames, len(CONTACT_BONES))) if take.contacts is None else np.asarray(take.contacts)
    right = quat.rotate(w[:, hips_t], -np.broadcast_to(dst.lateral, (frames, 3)))
    foot_goals = np.full((frames, 2, 3), np.nan)
    foot_weights = np.zeros((frames, 2))
    palm_goals = np.full((frames, 2, 3), np.nan)
    ball_offsets = np.full((frames, 2, 3), np.nan)
    changed = False
    for k, side in enumerate(SIDES):
        if not foot_ik:
            break
        planted = contacts[:, CONTACT_BONES.index(f"{side}_foot")] > CONTACT_ON
        goal = scaled(src.foot_end(side, w_src, p_src))  # where the contact is measured: the toe tip
        foot_goals[planted, k] = goal[planted]
        # Near the floor and around its contacts the foot end follows the source's (scaled) fully, in the
        # air its own rotation transfer; in between a smooth blend (feet of other shapes: no pops).
        weight = foot_weights[:, k] = _foot_weight(planted, src.lowest_sole(side, w_src, p_src) - floor, take.fps)
        end = dst.foot_end(side, w, pos)
        ankle_goal = end + weight[:, None] * (goal - end) - (end - pos[:, dst.one[f"{side}_foot"]])
        changed |= _reach(w, pos, [dst.one[f"{side}_{p}"] for p in LEG_PARTS], ankle_goal, weight > 0, right)
    if changed:
        _inherit(w, mapped, target.parents, unmapped_local)
        _, _, pos = _pose(target, w, hips_t, hips_pos)
    changed = False
    for k, side in enumerate(SIDES):
        if not hand_ik or take.ball is None:
            break
        held = (contacts[:, CONTACT_BONES.index(f"{side}_hand")] > CONTACT_ON) & np.isfinite(take.ball).all(axis=1)
        offset = take.ball - src.palm(side, w_src, p_src)
        palm_goal = ball - offset  # the ball where it sat on the source's palm
        palm_goals[held, k], ball_offsets[held, k] = palm_goal[held], offset[held]
        wrist_goal = palm_goal - (dst.palm(side, w, pos, ratio) - pos[:, dst.one[f"{side}_hand"]])
        changed |= _reach(w, pos, [dst.one[f"{side}_{p}"] for p in ARM_PARTS], wrist_goal, held, right)
    if changed:
        _inherit(w, mapped, target.parents, unmapped_local)
    local, translations, pos = _pose(target, w, hips_t, hips_pos)
    palms = np.stack([dst.palm(side, w, pos, ratio) for side in SIDES], axis=1)
    if ball is not None:
        ball = ball + _ball_correction(palms - palm_goals, take.fps)
    out = Take(name=take.name, skeleton=target, rotations=local, translations=translations, fps=take.fps,
               ball=ball, contacts=take.contacts, phases=take.phases, labels=take.labels).validate()
    return Retargeted(out, ratio, foot_goals, palm_goals, ball_offsets, palms, transfer.source_map,
                      transfer.target_map, foot_weights)


def control_take(take: Take, controls: Skeleton, follows, rig: RigifyControls) -> Take:
    """The retarget's result on a control rig's ORG bones (`take`, on the skeleton of `rig.proxy_names`) as
    keys on the controls that drive them: `controls` is the Skeleton of `rig.keyed` (the rig's rest, each
    joint's parent its nearest Blender ancestor among them, what the bake checks) and `follows[j]` the
    control whose pose control j follows, through the rig's mechanism bones and their constraints (-1: none;
    Rigify's upper_arm_fk hangs from ORG-shoulder, which copies the shoulder control).

    A control whose ORG bone copies it, or hangs from it as it did at rest, takes that bone's world
    rotation (relative to each rest: the same W); the neck's one control, which moves both ORG neck bones,
    is turned on from the first so that its end carries the head where the retarget put it; the controls
    kept at rest (Rigify's hips and chest) turn with the one they follow. The root control (the torso) takes
    the hips' rotation and sits where its children's heads land on the retargeted body. Each row of the
    result holds the rotation relative to the followed control, which is what the bake keys (`pose_basis`
    turns a local rotation into a bone basis by the bone's own rest alone)."""
    proxy = take.skeleton
    w_p, p_p = take.world()
    rest_p, rest_c = proxy.rest_positions(), controls.rest_positions()
    frames, joints = take.frames, len(controls)
    follows = [int(f) for f in follows]
    if len(follows) != joints or any(f >= j for j, f in enumerate(follows)):
        raise CourtsideError("the controls must be listed after the controls they follow")
    w = np.zeros((frames, joints, 4))
    heads = np.full((frames, joints, 3), np.nan)  # where each driven control's head belongs on the body
    for j, control in enumerate(controls.names):
        if control not in rig.driven:
            if follows[j] < 0:
                raise CourtsideError(f"the control '{control}' kept at rest follows no keyed control")
            w[:, j] = w[:, follows[j]]
            continue
        d = proxy.index(rig.driven[control][0])
        w[:, j] = w_p[:, d]
        if control in rig.aim_at:
            e = proxy.index(rig.aim_at[control])
            w[:, j] = quat.multiply(rotation_between(quat.rotate(w_p[:, d], np.broadcast_to(rest_p[e] - rest_p[d],
                                                                                          (frames, 3))),
                                                     p_p[:, e] - p_p[:, d]), w_p[:, d])
        heads[:, j] = p_p[:, d] + quat.rotate(w_p[:, d], np.broadcast_to(rest_c[j] - rest_p[d], (frames, 3)))
    local = w.copy()
    for j, f in enumerate(follows):
        if f >= 0:
            local[:, j] = quat.multiply(quat.conjugate(w[:, f]), w[:, j])
    translations = np.repeat(controls.offsets[None], frames, axis=0)
    for j in (j for j, f in enumerate(follows) if f < 0):
        children = [k for k, f in enumerate(follows) if f == j and not np.isnan(heads[0, k, 0])]
        k = children[0] if children else j
        if np.isnan(heads[0, k, 0]):
            raise CourtsideError(f"the root control '{controls.names[j]}' moves no ORG bone")
        translations[:, j] = heads[:, k] - quat.rotate(w[:, j], np.broadcast_to(rest_c[k] - rest_c[j], (frames, 3)))
    return Take(name=take.name, skeleton=controls, rotations=quat.make_continuous(local), translations=translations,
                fps=take.fps, ball=take.ball, contacts=take.contacts, phases=take.phases,
                labels=take.labels).validate()


def facing_yaw(take: Take, bone_map: BoneMap | None = None) -> np.ndarray:
    """(F,) the body's facing in every frame, radians about the up axis from its facing at rest, unwrapped:
    the turn of the line across the upper legs and the line across the shoulders (the upper arms), each
    projected on the floor in units of its rest length, summed (Unity's body orientation: the average of
    the lower and upper body's). A skeleton without those chains turns with its hips joint."""
    skeleton = take.skeleton
    bone_map = bone_map or auto_map(skeleton)
    w, pos = take.world()
    rest = skeleton.rest_positions()

    def across(part):
        """The line from the right joint to the left one on the floor, now (F, 2) and at rest (2,), in
        units of its rest length: a line that stands up (a body lying on its side) counts for little."""
        left, right = (bone_map.chains.get(f"{side}_{part}") for side in SIDES)
        if not left or not right:
            return None
        l, r = skeleton.index(left[0]), skeleton.index(right[0])
        length = max(float(np.linalg.norm(rest[l] - rest[r])), 1e-9)
        return (pos[:, l, :2] - pos[:, r, :2]) / length, (rest[l, :2] - rest[r, :2]) / length

    lines = [line for line in (across("upper_leg"), across("upper_arm")) if line is not None]
    if lines:
        now, then = sum(n for n, _ in lines), sum(t for _, t in lines)
    else:  # no legs or arms named: the hips joint's own turn of an axis across the floor
        hips = skeleton.index(bone_map.chains["hips"][0])
        then = np.array([1.0, 0.0])
        now = quat.rotate(w[:, hips], np.broadcast_to([1.0, 0.0, 0.0], (take.frames, 3)))[:, :2]
    return np.unwrap(np.arctan2(now[:, 1], now[:, 0]) - np.arctan2(then[1], then[0]))


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """`x` (F,) through a Gaussian of `sigma` frames, zero phase; the ends extended by odd reflection, so a
    steady turn (a straight line) passes exactly, to its first and last frame."""
    if sigma <= 0 or len(x) < 2:
        return x.copy()
    half = int(min(np.ceil(3.0 * sigma), len(x) - 1))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    padded = np.concatenate([2 * x[0] - x[half:0:-1], x, 2 * x[-1] - x[-2:-half - 2:-1]])
    return np.convolve(padded, kernel / kernel.sum(), mode="valid")


def with_root_motion(take: Take, bone_map: BoneMap | None = None, *, floor: float = 0.0,
                     yaw_smoothing_s: float = ROOT_YAW_SMOOTHING_S) -> Take:
    """The take with its motion handed to a root bone above the hips that the map leaves out (Unreal's
    `root`), the way game engines read root motion: the root is the ground projection of the body, under
    the hips on the floor (x, y of the hips joint, z = `floor`), turned only about the up axis, with the
    body's facing (`facing_yaw`, through a Gaussian of `yaw_smoothing_s` seconds so the root does not
    sway with every stride; 0: the raw facing). The root's child that carries the hips takes the rest of
    their motion relative to it (the hips keep their height, their pitch and roll, and the yaw the smoothing
    leaves), so the world pose of the body, everything from that child down, is exactly the input's. The
    root's other children (Unreal's `ik_foot_root`, a prop bone), which the retarget left at rest under a
    still root, keep their pose relative to it and travel with it. A take whose hips are a root comes back
    as is. `bone_map`: the skeleton's (the retarget's target map), detected from the names unless given."""
    skeleton = take.skeleton
    bone_map = bone_map or auto_map(skeleton)
    if not bone_map.chains.get("hips"):
        raise CourtsideError(f"take '{take.name}': no hips in the bone map, so no root motion")
    parents = skeleton.parents
    hips = body = skeleton.index(bone_map.chains["hips"][0])
    if parents[hips] < 0:
        return take
    while parents[parents[body]] >= 0:  # up to the root's child that carries the hips
        body = int(parents[body])
    root = int(parents[body])
    w, pos = take.world()
    yaw = _smooth(facing_yaw(take, bone_map), yaw_smoothing_s * take.fps)
    turn = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)  # (F, 4): a pure yaw
    ground = np.column_stack([pos[:, hips, :2], np.full(take.frames, float(floor))])
    rotations, translations = take.rotations.copy(), take.translations.copy()
    rotations[:, root], translations[:, root] = turn, ground
    back = quat.conjugate(turn)
    rotations[:, body] = quat.make_continuous(quat.multiply(back, w[:, body]))
    translations[:, body] = quat.rotate(back, pos[:, body] - ground)
    return replace(take, rotations=rotations, translations=translations)


def _ball_correction(miss: np.ndarray, fps: float) -> np.ndarray:
    """(F, 3) the shift that puts a held ball on the palm where the IK fell short, `miss` (F, 2, 3)
    palm - goal per hand (NaN: not holding), faded in and out over BALL_BLEND_S around each hold."""
    held = np.isfinite(miss[..., 0])
    holding = held.any(axis=1)
    if not holding.any():
        return np.zeros((len(miss), 3))
    count = np.maximum(held.sum(axis=1), 1)[:, None]
    shift = np.where(held[..., None], miss, 0.0).sum(axis=1) / count  # both hands on it: halfway
    nearest = _nearest_on(holding)
    fade = np.clip(1.0 - np.abs(nearest - np.arange(len(miss))) / max(BALL_BLEND_S * fps, 1.0), 0.0, 1.0)
    return shift[nearest] * fade[:, None]


def _nearest_on(mask: np.ndarray) -> np.ndarray:
    """(F,) for each frame the nearest frame where `mask` (F,) bool is True (it has one)."""
    frames = np.arange(len(mask))
    on = np.flatnonzero(mask)
    after = on[np.clip(np.searchsorted(on, frames), 0, len(on) - 1)]
    before = on[np.clip(np.searchsorted(on, frames) - 1, 0, len(on) - 1)]
    return np.where(np.abs(before - frames) < np.abs(after - frames), before, after)


def _foot_weight(planted: np.ndarray, sole: np.ndarray, fps: float) -> np.ndarray:
    """(F,) how far a foot end follows the source's: 1 in its planted frames (`planted` (F,)) and where the
    source's sole (`sole` (F,), its height above the floor) is within FOOT_NEAR_M[0] of the floor, 0 above
    FOOT_NEAR_M[1]; a smoothstep between; faded in and out over FOOT_BLEND_S around each contact. Then
    eased in time (`_eased`): a foot that lifts and sets down within a few frames (a quick step) would
    otherwise swing the weight, and the foot with it, through the whole band in a frame or two."""
    low, high = FOOT_NEAR_M
    near = 1.0 - smoothstep((sole - low) / (high - low))
    if not planted.any():
        return _eased(near, fps)
    gap = np.abs(_nearest_on(planted) - np.arange(len(planted)))  # frames to the nearest planted one
    contact = 1.0 - smoothstep(gap / max(FOOT_BLEND_S * fps, 1.0))
    return _eased(np.maximum(near, contact), fps)


def _eased(weight: np.ndarray, fps: float) -> np.ndarray:
    """(F,) `weight` spread over FOOT_EASE_S: the largest within +-n frames, then the mean over +-n (a
    change takes 2n + 1 frames). Never below `weight`: every value in a frame's window is at least its own."""
    if not len(weight):  # (np.pad cannot edge-pad an empty track)
        return weight
    n = max(int(round(FOOT_EASE_S * fps / 2)), 1)
    wide = sliding_window_view(np.pad(weight, n, mode="edge"), 2 * n + 1).max(axis=1)
    return sliding_window_view(np.pad(wide, n, mode="edge"), 2 * n + 1).mean(axis=1)


def _reach(w, pos, chain, goal, on, bend_axis) -> bool:
    """Two-bone IK of `chain` (upper, middle, end) putting its end on `goal` in the frames `on`;
    world rotations `w` updated in place. Returns whether anything moved."""
    a, b, c = chain
    active = on & (np.linalg.norm(goal - pos[:, c], axis=-1) > IK_TOLERANCE_M)
    if not active.any():
        return False
    knee, hip = two_bone_ik(pos[:, a], pos[:, b], pos[:, c], goal, bend_axis)
    knee = np.where(active[:, None], knee, quat.identity())
    hip = np.where(active[:, None], hip, quat.identity())
    apply_two_bone(w, a, b, knee, hip)
    return True


__all__ = ["PoseTransfer", "Retargeted", "control_take", "facing_yaw", "retarget", "with_root_motion", "CONTACT_ON",
           "MAX_LEG_RATIO", "ROOT_YAW_SMOOTHING_S"]
