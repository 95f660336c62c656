"""Foot IK: foot locking on predicted contacts, and the two-bone IK (legs and arms) that holds them.

`two_bone_ik` takes the world positions of a chain's root a (hip / shoulder), middle b (knee /
elbow) and end c (ankle / wrist) and a target, and returns two world-space rotations: one about b
that bends the middle joint so that |c - a| becomes the (reachable) target distance, then one about
a that swings the whole chain onto the target. The chain's plane (where the knee points) is kept
except for that final shortest-arc swing.
"""
from __future__ import annotations

import numpy as np

from .. import quat
from ..features import FRAME_S
from .vectors import clip, cross, length, matrix, smoothstep


NO_HIP_NEED = -1e3  # state.hip_need with no foot planted


def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    return v / np.maximum(length(v, True), eps)


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc unit quaternions turning directions u onto v, (..., 4)."""
    u, v = _unit(u), _unit(v)
    dot = np.add.reduce(u * v, axis=-1, keepdims=True)  # np.sum's reduction, without its wrapper
    axis = cross(u, v)
    q = np.concatenate([1.0 + dot, axis], axis=-1)
    # Opposite vectors: any axis perpendicular to u, half a turn.
    opposite = dot[..., 0] < -1.0 + 1e-9
    if np.any(opposite):
        helper = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        perp = _unit(cross(u, helper))
        q = np.where(opposite[..., None], np.concatenate([np.zeros_like(dot), perp], axis=-1), q)
    return quat.normalize(q)


def two_bone_ik(a, b, c, target, bend_axis, max_extension: float = 0.999):
    """World rotations (knee about b, hip about a), each (..., 4), putting c on `target`.

    a, b, c, target: (..., 3) world positions. bend_axis: (..., 3) world axis to bend the middle
    joint about when the chain is straight (its own plane is undefined then); a bend about it by a
    negative angle must fold the chain the natural way (for a leg facing +x: the lateral axis
    pointing to the character's right, -y). Targets beyond reach stretch the chain to
    `max_extension` of its length, never more.
    """
    a, b, c, target = (np.asarray(x, dtype=float) for x in (a, b, c, target))
    l_ab = length(b - a)
    l_bc = length(c - b)
    # (np.minimum(np.maximum(..)) is np.clip without its wrapper's overhead, the same values)
    reach = np.minimum(np.maximum(length(target - a), 1e-6), max_extension * (l_ab + l_bc))
    reach = np.maximum(reach, np.abs(l_ab - l_bc) + 1e-6)
    ba, bc = _unit(a - b), _unit(c - b)
    angle_now = np.arccos(np.minimum(np.maximum(np.add.reduce(ba * bc, axis=-1), -1.0), 1.0))
    cos_want = (l_ab ** 2 + l_bc ** 2 - reach ** 2) / np.maximum(2 * l_ab * l_bc, 1e-12)
    angle_want = np.arccos(np.minimum(np.maximum(cos_want, -1.0), 1.0))
    axis = cross(ba, bc)
    norm = length(axis, True)
    bent = norm > 1e-6
    if bent.all():  # the usual case: no straight chain
        axis = axis / np.maximum(norm, 1e-12)
    else:  # straight chain: bend about the given axis (about the chain's own axis a positive angle opens it)
        axis = np.where(bent, axis / np.maximum(norm, 1e-12), _unit(np.asarray(bend_axis, dtype=float)))
    knee = quat.from_axis_angle(axis, angle_want - angle_now)
    c_bent = b + (matrix(knee) @ (c - b)[..., None])[..., 0]
    hip = rotation_between(c_bent - a, target - a)
    return knee, hip


def apply_two_bone(g_rot: np.ndarray, upper, middle, knee: np.ndarray, hip: np.ndarray) -> None:
    """Update the world rotations (..., J, 4) of a chain in place: upper <- hip * upper,
    middle <- hip * knee * middle (the end joint and what hangs below keep their world rotation
    when the caller recomputes their locals). upper / middle: joint indices, or arrays of them
    (several chains at once, e.g. both legs) with knee / hip (..., chains, 4)."""
    g_rot[..., upper, :] = quat.multiply(hip, g_rot[..., upper, :])
    g_rot[..., middle, :] = quat.multiply(hip, quat.multiply(knee, g_rot[..., middle, :]))


def sole_offsets(rest: np.ndarray, ankle: int, toe: int, tail: np.ndarray) -> tuple[list[int], np.ndarray]:
    """A foot's floor points from its rest pose (`rest` (J, 3) joint positions, the foot flat): the heel
    under the ankle and the ball under the toe joint on the rest sole (the lowest of the ankle, the toe
    joint and the toe end `tail`), and the toe end itself. Returns their bones [ankle, toe, toe] and
    (3, 3) offsets in those bones' frames (rest rotations: the world's)."""
    sole = min(rest[ankle, 2], rest[toe, 2], rest[toe, 2] + tail[2])
    return [ankle, toe, toe], np.array([[0.0, 0.0, sole - rest[ankle, 2]], [0.0, 0.0, sole - rest[toe, 2]], tail])


class FootSoles:
    """Where each foot of a rig can touch the floor, from its rest pose (the foot flat, as the
    mannequin's sole is made): a heel point under the ankle and a ball point under the toe joint on
    the rest pose's sole (the lowest of the ankle, the toe joint and the toe end), and the toe end
    itself; each as an offset in its bone's frame (rest rotations: the world's).

    `lowest(g_rot, g_pos)` is (N, S) the lowest of them for the rig's legs (`rig.leg_sides`)."""

    def __init__(self, rig):
        sk = rig.skeleton
        rest = np.zeros((len(sk.names), 3))
        for j, p in enumerate(sk.parents):  # rest pose: identity rotations, offsets summed
            rest[j] = sk.offsets[j] + (rest[p] if p >= 0 else 0.0)
        self.joints, self.offsets = [], []  # per leg side: (K,) joints and (K, 3) offsets
        for side, (_, _, ankle) in zip(rig.leg_sides, rig.leg_chains):
            k = np.flatnonzero(rig.foot_sides == side)
            toe = int(rig.foot_joints[k[0]]) if len(k) else ankle
            tail = rig.foot_tails[k[0], :, 0] if len(k) else np.zeros(3)
            joints, offsets = sole_offsets(rest, ankle, toe, tail)
            self.joints.append(joints)
            self.offsets.append(offsets)
        self.joints = np.array(self.joints, dtype=int).reshape(-1, 3)  # (S, 3)
        self.offsets = np.array(self.offsets, dtype=float).reshape(-1, 3, 3)  # (S, 3, 3)

    def points(self, g_rot, g_pos) -> np.ndarray:
        """(N, S, 3, 3) the sole points of each leg's foot in the world."""
        m = matrix(g_rot[:, self.joints])  # (N, S, 3, 3, 3)
        return g_pos[:, self.joints] + (m @ self.offsets[None, ..., None])[..., 0]

    def lowest(self, g_rot, g_pos) -> np.ndarray:
        return self.points(g_rot, g_pos)[..., 2].min(axis=-1)


def foot_soles(rig) -> FootSoles:
    """The rig's `FootSoles` (made once per rig)."""
    soles = getattr(rig, "_foot_soles", None)
    if soles is None:
        soles = FootSoles(rig)
        rig._foot_soles = soles
    return soles


def release_peak(s, far):
    """How high (m) a released foot's lowest sole point is lifted mid-way back to the network's toe
    `far` m away: `release_lift_per_m` of the distance, within `release_lift_min_m` ..
    `release_lift_max_m`."""
    return clip(s.release_lift_per_m * np.asarray(far), s.release_lift_min_m, s.release_lift_max_m)


def roll_heel(rig, s, g_rot, g_pos, tips, goal, hip_pos, limit, over) -> np.ndarray:
    """A foot whose ankle `goal` (N, S, 3; its toe tip `tips` before the move) is farther than
    `limit` from the hip rolls up onto its ball (the toe joint; without one, the toe tip) as a foot
    pushing off does: the ankle turns about the ball towards the hip, by at most
    `max_heel_roll_deg`, the toes keeping their place and world rotation. Turns the ankles' world
    rotations in g_rot (in place) where `over`; returns the new ankle goals (still out of reach
    where the roll was not enough: the lock slides for the rest)."""
    end = rig.leg_chains[:, 2]
    ankle = g_pos[:, end]
    ball = np.where((rig.leg_balls >= 0)[None, :, None], g_pos[:, np.maximum(rig.leg_balls, 0)], tips)
    pivot = goal + (ball - ankle)  # where the ball is once the ankle is on its goal
    f, u = goal - pivot, hip_pos - pivot
    lf, lu = length(f), np.maximum(length(u), 1e-9)
    # The ankle on the circle of radius lf about the ball, `limit` from the hip: the angle it must
    # make with the ball-to-hip line (law of cosines), against the angle it makes now.
    want = np.arccos(clip((lf ** 2 + lu ** 2 - limit ** 2) / np.maximum(2 * lf * lu, 1e-12), -1.0, 1.0))
    now = np.arccos(clip(np.add.reduce(f * u, axis=-1) / np.maximum(lf * lu, 1e-12), -1.0, 1.0))
    axis = cross(f, u)  # (ankle, ball and hip in a line: no plane to turn in, no roll)
    turnable = over & (length(axis) > 1e-9 * lf * lu)
    roll = quat.from_axis_angle(axis, np.where(turnable, clip(now - want, 0.0, np.radians(s.max_heel_roll_deg)), 0.0))
    g_rot[:, end] = quat.multiply(roll, g_rot[:, end])
    return pivot + quat.rotate(roll, f)


def lock_feet(st, rig, s, g_rot, g_pos, toes) -> bool:
    """Foot locking: update the lock state and bend the legs in g_rot (in place) so that the
    foot ends (toe tips, where the contact detector measures a foot contact) stay where they
    touched down on the floor, with the foot's lowest sole point (`FootSoles`: heel, ball or toe
    tip, from the rest pose) on the floor, never below it. The feet keep the world rotation the
    network gave them, so a heel still lifts and rolls over the locked toe. Planting (the foot
    brought down onto the floor) blends in over `lock_blend_in_s` and, letting go, out over
    `plant_release_s`, so a lock never pops; a foot the leg cannot reach down to is planted as
    low as it reaches (the lock does not slide for it). A lock the leg cannot hold without
    stretching beyond `max_leg_extension` first rolls onto its ball (`roll_heel`), then slides just
    enough; one the network's toe has left
    `lock_max_offset_m` behind steps (lets go and locks afresh under the toe). Letting go, the foot
    swings back to the network's toe on an arc above the floor. Returns whether a leg changed."""
    sides = rig.leg_sides
    if not len(sides):
        return False
    upper, middle, end = rig.leg_chains.T  # (S,) joint indices per side
    on = st.contacts[:, sides] > s.contact_threshold  # (N, S)
    # A contact during a release (a step, below, or a contact back on before the foot has swung to
    # the network's toe) waits for the release to end: the foot locks afresh under the toe, never
    # mid-swing (that dropped the lifted foot onto the floor in one frame).
    stepping = on & ~st.locked[:, sides] & (st.lock_weight[:, sides] > 0)
    on &= ~stepping
    right = np.zeros((len(g_rot), 3))
    np.sin(st.root_yaw, out=right[:, 0])
    right[:, 1] = -np.cos(st.root_yaw)
    toe = toes[:, sides]  # (N, S, 3)
    # How far the foot's lowest sole point is above the floor (negative: below it).
    drop = foot_soles(rig).lowest(g_rot, g_pos) - s.floor  # (N, S)
    lock_pos = st.lock_pos[:, sides]
    previous = st.lock_weight[:, sides]
    start = on & ~st.locked[:, sides]
    if start.any():  # a new lock starts where the toe is shown (a release is over first: under the toe)
        lock_pos[..., :2] = np.where(start[..., None], toe[..., :2], lock_pos[..., :2])
    # A lock the network's toe has left lock_max_offset_m behind (the body moved on while the contact
    # stays predicted) steps: it lets go and the foot swings after the toe (the release below), and
    # locks afresh under it. A spin's pivot foot slides instead: the body turns about it.
    offset = lock_pos[..., :2] - toe[..., :2]
    far = np.sqrt(np.add.reduce(offset * offset, axis=-1))
    pivot = (st.pivot_side[:, None] == sides[None]) & (st.pivot_weight[:, None] > 0)
    step = on & ~start & ~pivot & (far > s.lock_max_offset_m)
    stepping |= step
    on &= ~step
    # (the height the network has the toe at while locked: letting go, its lift from there releases the lock)
    lock_pos[..., 2] = np.where(on, toe[..., 2], lock_pos[..., 2])
    st.locked[:, sides] = on
    plant = st.plant_weight[:, sides]
    plant = clip(plant + np.where(on, FRAME_S / max(s.lock_blend_in_s, 1e-6), -FRAME_S / max(s.plant_release_s, 1e-6)),
                 0.0, 1.0)
    st.plant_weight[:, sides] = plant
    grow = on
    # A pivot's lock slides after the network's toe once it is lock_max_offset_m away on the floor.
    sliding = grow & (far > s.lock_max_offset_m)
    if sliding.any():  # (no slide: nothing to subtract)
        pull = np.where(sliding, 1.0 - s.lock_max_offset_m / np.maximum(far, 1e-9), 0.0)
        lock_pos[..., :2] -= offset * pull[..., None]
    unlocked = np.where(grow, 0.0, st.unlocked_s[:, sides] + FRAME_S)
    st.unlocked_s[:, sides] = unlocked
    # Released: the weight follows the toe's lift (none of the slide back happens on the floor),
    # drops at most at the blend-out rate, and is gone after lock_hold_s.
    lifted = 1.0 - smoothstep((toe[..., 2] - lock_pos[..., 2]) / s.lock_lift_m)
    release = np.minimum(previous, np.maximum(previous - FRAME_S / s.lock_blend_out_s, lifted))
    release = np.minimum(release, clip(1.0 - unlocked / s.lock_hold_s, 0.0, 1.0))
    # A step is over in step_s (the toe it swings after stays on the floor: nothing else ends it sooner).
    stepped = np.maximum(np.minimum(release, previous - FRAME_S / max(s.step_s, 1e-6)), 0.0)
    release = np.where(stepping, stepped, release)
    # A lock starts where the toe is shown, so it holds at once (no blend in, no jump).
    w = np.where(grow, 1.0, release)
    st.lock_weight[:, sides] = w
    # (letting go: the toe eases back to the network's along a smoothstep of the weight, no corner)
    target = toe + (lock_pos - toe) * np.where(grow, w, smoothstep(w))[..., None]
    # Height: the planted foot brought down onto the floor by the plant weight (letting go, the foot
    # lifts as the network lifts it: the weights fade); whatever the weights, no sole point below it.
    down = drop * smoothstep(np.minimum(plant, w))
    target[..., 2] = np.maximum(toe[..., 2] - down, toe[..., 2] - drop)
    # Letting go, the foot swings back to the network's toe on an arc (its lowest sole point at least
    # `arc` above the floor, highest mid-way), so a toe the network leaves low does not slide on the floor.
    releasing = ~grow & (w > 0) & (w < 1)
    if releasing.any():
        u = 1.0 - w
        peak = release_peak(s, far)
        arc = np.where(releasing, 4.0 * peak * u * (1.0 - u), 0.0)
        target[..., 2] = np.maximum(target[..., 2], toe[..., 2] - drop + arc)
    # Pivoting on the other foot in a spin: this one swings round, lifted off the floor.
    swing = (st.pivot_side[:, None] >= 0) & (st.pivot_side[:, None] != sides[None])
    moving = (w > 0) | (drop < 0)
    if swing.any():  # (no swing: no lift to add)
        lift = np.where(swing, (s.spin_swing_lift_m * st.spin_weight * st.pivot_weight)[:, None], 0.0)
        target[..., 2] += lift
        moving |= lift > 0
    # Swept over the floor unlocked: the foot clears it (its lowest sole point swing_clearance_m up).
    speed = np.where(st.toe_known[:, None], length(toe[..., :2] - st.toe_last[:, sides, :2]) / FRAME_S, 0.0)
    st.toe_last[:, sides], st.toe_known[:] = toe, True
    low, high = s.swing_speed_m_s
    clearance = np.where(grow, 0.0, s.swing_clearance_m * smoothstep((speed - low) / max(high - low, 1e-6)))
    if clearance.any():
        target[..., 2] = np.maximum(target[..., 2], toe[..., 2] - drop + clearance)
        moving |= clearance > 0
    active = moving & np.any(np.abs(target - toe) > 1e-6, axis=-1)
    st.hip_need = np.full(len(g_rot), NO_HIP_NEED)
    if not active.any():
        st.lock_pos[:, sides] = lock_pos
        return False
    ankle, hip_pos = g_pos[:, end], g_pos[:, upper]
    goal = target - (toe - ankle)
    limit = s.max_leg_extension * rig.leg_lengths  # (S,)
    # Planted lower than the leg reaches (the network stands the hips too high for it): down only
    # as far as the leg reaches, never higher than the network has the foot, so the lock does not
    # slide for the plant's sake.
    d = goal - hip_pos
    flat2 = d[..., 0] ** 2 + d[..., 1] ** 2
    lowest_reach = hip_pos[..., 2] - np.sqrt(np.maximum(limit ** 2 - flat2, 0.0))
    # How much lower the hips would have to be for the planted feet (`pose` lowers them next frame).
    planting = smoothstep(np.minimum(plant, w)) * grow
    st.hip_need = np.where(planting > 0, (lowest_reach - goal[..., 2]) * planting, NO_HIP_NEED).max(axis=-1)
    goal[..., 2] = np.maximum(goal[..., 2], np.minimum(lowest_reach, ankle[..., 2]))
    d = goal - hip_pos
    reach = np.sqrt(np.add.reduce(d * d, axis=-1))
    over = (reach > limit) & active.any(axis=0)  # (a leg at rest is left alone)
    if over.any():  # first the heel rises (the foot rolls onto its ball), then what is left slides
        goal = roll_heel(rig, s, g_rot, g_pos, toe, goal, hip_pos, limit, over)
        d = goal - hip_pos
        over &= np.add.reduce(d * d, axis=-1) > (limit + 1e-6) ** 2
    if over.any():  # slide the lock horizontally towards the hip, just enough
        flat = np.sqrt(np.sum(d[..., :2] * d[..., :2], axis=-1))
        allowed = np.sqrt(np.maximum(limit ** 2 - d[..., 2] ** 2, 0.0))
        fixed = goal.copy()
        fixed[..., :2] = hip_pos[..., :2] + d[..., :2] * (allowed / np.maximum(flat, 1e-9))[..., None]
        shift = np.where(over[..., None], fixed - goal, 0.0)
        goal = goal + shift
        held = w > 0  # (a foot only lifted for a spin's swing has no lock to move)
        lock_pos += np.where(held[..., None], shift / np.maximum(w, 1e-3)[..., None], 0.0)
    st.lock_pos[:, sides] = lock_pos
    knee, hip = two_bone_ik(hip_pos, g_pos[:, middle], ankle, goal, right[:, None])
    if not active.all():  # a leg at rest keeps its pose
        knee = np.where(active[..., None], knee, quat.identity())
        hip = np.where(active[..., None], hip, quat.identity())
    apply_two_bone(g_rot, upper, middle, knee, hip)
    return True
