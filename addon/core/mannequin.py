"""A mannequin for any skeleton: a simple skinned body built from the rest pose.

Limbs are capsules whose radii follow the bone's length and role (thigh, shin, upper arm,
forearm); the pelvis and torso are rounded boxes spanned by the hip, spine and shoulder joints; the
head is a sphere; hands and feet are rounded boxes. Joints no role explains (a tail, a prop, a
non-humanoid rig) get a capsule along their bone, so every skeleton gets a body.

Weights: each part is skinned along a chain of bones. A point takes the bone whose segment is
nearest, and near the segment's ends shares its weight smoothly with the neighbouring bone (the
next in the chain, or the part's parent / child bone): half and half at the joint itself, all
its own a `JOINT_BLEND` fraction of the segment away. At most `MAX_INFLUENCES`, summing to 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .roles import detect_roles
from .skeleton import Skeleton
from .skinning import MAX_INFLUENCES, SkinnedMesh
from .units import leg_chains, standing_height, up_axis

SEGMENTS = 16  # points around a capsule's axis
CAP_RINGS = 5  # rings on each hemisphere, equator included
CYLINDER_RINGS = 4  # bands along a capsule's straight part (room to bend near the joints)
BOX_FLAT, BOX_ROUND = 3, 3  # rounded-box grid points per axis: on the flat part, on each rounded edge
JOINT_BLEND = 0.3  # fraction of a segment over which a point's weight blends into the next bone
MIN_SEGMENT_M = 1e-3  # shorter bones (CMU's LowerBack at the hips) carry no segment of their own

# Limb radius / bone length, by role (an adult's thigh 0.42 m long and 0.08 m in radius).
LIMB_RADIUS = {"upper_leg": 0.19, "lower_leg": 0.13, "upper_arm": 0.19, "forearm": 0.21, "shoulder": 0.28}
OTHER_BONE_RADIUS = 0.15  # a bone without a role
# Body sizes as fractions of the standing height (a 1.75 m adult: head radius 0.11 m).
HEAD_RADIUS = 0.062
NECK_RADIUS = 0.034
TORSO_DEPTH = 0.12
TORSO_ROUNDING = 0.045
TORSO_ABOVE_SHOULDERS = 0.02
TORSO_WIDTH_OF_SPAN = 0.85  # chest width / distance between the shoulder (upper arm) joints
PELVIS_ABOVE_HIPS = 0.03
HAND_LENGTH, HAND_WIDTH, HAND_THICKNESS = 0.1, 0.055, 0.024
FOOT_WIDTH, FOOT_ABOVE_ANKLE, HEEL_BACK = 0.06, 0.02, 0.035
OTHER_BONE_MAX_RADIUS = 0.04


@dataclass
class _Part:
    name: str
    points: np.ndarray
    triangles: np.ndarray
    chain: list  # (joint, segment start, segment end), in order along the part
    before: int | None = None  # the joint blended in at the chain's start
    after: int | None = None  # ... and at its end


# ------------------------------------------------------------------------------------- shapes

def _frame(axis: np.ndarray) -> np.ndarray:
    """Rows u, v, w: an orthonormal frame whose w is `axis` (normalised)."""
    w = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(w, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(w, u), w])


def _ring_band(first_ring: int, rings: int, segments: int) -> list:
    """Triangles joining `rings` consecutive rings of `segments` points, outward for rings going up."""
    faces = []
    for r in range(rings - 1):
        a, b = first_ring + r * segments, first_ring + (r + 1) * segments
        for s in range(segments):
            t = (s + 1) % segments
            faces += [(a + s, a + t, b + t), (a + s, b + t, b + s)]
    return faces


def capsule(a, b, radius: float, segments: int = SEGMENTS, cap_rings: int = CAP_RINGS,
            cylinder_rings: int = CYLINDER_RINGS):
    """A closed capsule around the segment a-b: (points (V, 3), triangles (T, 3)), outward facing;
    every point lies at `radius` from the segment. a == b gives a sphere."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    length = float(np.linalg.norm(b - a))
    frame = _frame(b - a) if length > 1e-9 else np.eye(3)
    u, v, w = frame
    angles = 2.0 * np.pi * np.arange(segments) / segments
    around = np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v  # (S, 3)
    lat = np.linspace(-0.5 * np.pi, 0.0, cap_rings + 1)[1:]  # bottom hemisphere up to the equator
    centres, radii = [], []
    for phi in lat:
        centres.append(a + radius * np.sin(phi) * w)
        radii.append(radius * np.cos(phi))
    if length > 1e-9:  # the straight part: equator at a, more rings, equator at b
        for k in range(1, cylinder_rings + 1):
            centres.append(a + (b - a) * k / cylinder_rings)
            radii.append(radius)
    for phi in -lat[::-1][1:]:  # the top hemisphere above b's equator
        centres.append(b + radius * np.sin(phi) * w)
        radii.append(radius * np.cos(phi))
    rings = np.array(centres)[:, None, :] + np.array(radii)[:, None, None] * around[None]
    points = np.concatenate([[a - radius * w], rings.reshape(-1, 3), [b + radius * w]])
    n_rings, top = len(centres), 1 + len(centres) * segments
    faces = [(0, 1 + (s + 1) % segments, 1 + s) for s in range(segments)]
    faces += _ring_band(1, n_rings, segments)
    last = 1 + (n_rings - 1) * segments
    faces += [(top, last + s, last + (s + 1) % segments) for s in range(segments)]
    return points, np.array(faces, dtype=np.int64)


def _grid() -> np.ndarray:
    """Rounded-box grid coordinates on [-1, 1]: the flat part inside +-1/2, the rounded edge outside."""
    flat = np.linspace(-0.5, 0.5, BOX_FLAT)
    edge = 0.5 + 0.5 * np.arange(1, BOX_ROUND + 1) / BOX_ROUND
    return np.concatenate([-edge[::-1], flat, edge])


def rounded_box(centre, axes, half_extents, rounding: float):
    """A closed box with rounded edges and corners: every point lies at `rounding` from the inner box
    of `half_extents` (3,) along the rows of `axes` (3, 3, orthonormal, right-handed) around `centre`.
    Returns (points (V, 3), triangles (T, 3)), outward facing."""
    g = _grid()
    n = len(g)
    keys, quads = {}, []

    def point(ijk) -> int:
        return keys.setdefault(ijk, len(keys))

    for axis in range(3):
        i_ax, j_ax = [k for k in range(3) if k != axis]
        for end, sign in ((0, -1.0), (n - 1, 1.0)):
            for i in range(n - 1):
                for j in range(n - 1):
                    corners = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        ijk = [0, 0, 0]
                        ijk[axis], ijk[i_ax], ijk[j_ax] = end, i + di, j + dj
                        corners.append(point(tuple(ijk)))
                    # (i, j, axis) is right-handed for axis 0 and 2, left for 1: flip to face outward.
                    outward = sign * (1.0 if axis != 1 else -1.0) > 0
                    quads.append(corners if outward else corners[::-1])
    grid_points = g[np.array(list(keys))]  # (V, 3) on the cube [-1, 1]^3, in insertion order
    inner = np.clip(grid_points / 0.5, -1.0, 1.0) * np.asarray(half_extents, dtype=np.float64)
    normal = (grid_points - np.clip(grid_points, -0.5, 0.5)) / 0.5
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    local = inner + rounding * normal
    points = np.asarray(centre, dtype=np.float64) + local @ np.asarray(axes, dtype=np.float64)
    quads = np.array(quads, dtype=np.int64)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return points, triangles


def _box_between(start, end, side_axis, width: float, thickness: float, rounding: float):
    """A rounded box from `start` to `end` (its long axis), `width` along `side_axis` (made
    orthogonal to the long axis) and `thickness` across both."""
    long = end - start
    length = float(np.linalg.norm(long))
    w = long / length
    side = side_axis - np.dot(side_axis, w) * w
    side /= np.linalg.norm(side)
    axes = np.stack([side, np.cross(w, side), w])
    half = np.array([width, thickness, length]) / 2.0 - rounding
    return rounded_box((start + end) / 2.0, axes, np.maximum(half, 0.0), rounding)


# ------------------------------------------------------------------------------------- weights

def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def chain_weights(points: np.ndarray, chain, before: int | None = None, after: int | None = None):
    """(V, MAX_INFLUENCES) joint indices and weights of `points` skinned along `chain`
    ((joint, start, end) per segment): the nearest segment's joint, sharing up to half its weight
    with its neighbour near each end (the chain's previous / next joint, `before` / `after` at the
    ends)."""
    joints = [c[0] for c in chain]
    starts = np.array([c[1] for c in chain], dtype=np.float64)
    seg = np.array([c[2] for c in chain], dtype=np.float64) - starts
    rel = points[:, None, :] - starts[None]
    t = np.clip(np.einsum("vkc,kc->vk", rel, seg) / np.einsum("kc,kc->k", seg, seg), 0.0, 1.0)
    dist = np.linalg.norm(rel - t[..., None] * seg, axis=2)
    k = np.argmin(dist, axis=1)
    tk = t[np.arange(len(points)), k]
    previous = [before] + joints[:-1]
    following = joints[1:] + [after]
    own = np.array(joints)[k]
    indices = np.stack([own, own, own, own], axis=1)
    weights = np.zeros((len(points), MAX_INFLUENCES))
    for column, partners, distance in ((1, previous, tk), (2, following, 1.0 - tk)):
        has = np.array([p is not None for p in partners])[k]
        share = np.where(has, 0.5 * (1.0 - _smoothstep(distance / JOINT_BLEND)), 0.0)
        indices[:, column] = np.where(has, np.array([-1 if p is None else p for p in partners])[k], own)
        weights[:, column] = share
    weights[:, 0] = 1.0 - weights[:, 1] - weights[:, 2]
    return indices, weights


# ------------------------------------------------------------------------------------- the body

class _Body:
    """The rest pose's measures that size the parts."""

    def __init__(self, skeleton: Skeleton, roles: dict):
        self.skeleton, self.roles = skeleton, roles
        self.rest = skeleton.rest_positions()
        self.height = standing_height(skeleton, legs=leg_chains(roles))
        # Up is a coordinate axis (Courtside's rigs stand along Z), the one from the feet to the head.
        feet = [self.roles[f"{s}_foot"] for s in ("left", "right") if self.has(f"{s}_foot")]
        axis = up_axis(skeleton, self.roles["head"] if self.has("head") else None, feet)
        self.up = np.eye(3)[axis]
        if feet and self.has("head") and self.at("head")[axis] < np.mean([self.rest[skeleton.index(f)] for f in feet],
                                                                         axis=0)[axis]:
            self.up = -self.up
        lateral = np.array([1.0, 0.0, 0.0])
        for role in ("upper_leg", "upper_arm"):
            if self.has(f"left_{role}") and self.has(f"right_{role}"):
                lateral = self.at(f"left_{role}") - self.at(f"right_{role}")
                break
        lateral = lateral - np.dot(lateral, self.up) * self.up
        if np.linalg.norm(lateral) < 1e-9:  # no sides to go by and X is up: any level axis will do
            lateral = np.roll(self.up, 1)
        self.left = lateral / np.linalg.norm(lateral)
        self.forward = np.cross(self.left, self.up)

    def level(self, point: np.ndarray, height: float) -> np.ndarray:
        """`point` moved along the up axis to `height`."""
        return point + (height - float(np.dot(point, self.up))) * self.up

    def has(self, role: str) -> bool:
        return isinstance(self.roles.get(role), str) and self.roles[role] in self.skeleton.names

    def joint(self, role: str) -> int:
        return self.skeleton.index(self.roles[role])

    def at(self, role: str) -> np.ndarray:
        return self.rest[self.joint(role)]

    def parent(self, joint: int) -> int | None:
        p = int(self.skeleton.parents[joint])
        return p if p >= 0 else None

    def descendants(self, joint: int) -> list[int]:
        below = [joint]
        for j, p in enumerate(self.skeleton.parents):  # parents come first
            if p in below:
                below.append(j)
        return below[1:]

    def bone_end(self, joint: int) -> np.ndarray | None:
        """Where the bone points: the mean of its children, else its End Site; None if neither is away."""
        children = self.skeleton.children(joint)
        if children:
            end = self.rest[children].mean(axis=0)
        elif not np.isnan(self.skeleton.tails[joint, 0]):
            end = self.rest[joint] + self.skeleton.tails[joint]
        else:
            return None
        return end if np.linalg.norm(end - self.rest[joint]) > MIN_SEGMENT_M else None

    def farthest_below(self, joint: int) -> np.ndarray | None:
        """The farthest point (joint or End Site) of the joint's subtree, None when all sit on it."""
        below = self.descendants(joint) + [joint]
        points = [self.rest[below]]
        tails = self.skeleton.tails[below]
        has = ~np.isnan(tails[:, 0])
        points.append(self.rest[below][has] + tails[has])
        points = np.concatenate(points)
        far = points[np.argmax(np.linalg.norm(points - self.rest[joint], axis=1))]
        return far if np.linalg.norm(far - self.rest[joint]) > 0.01 * self.height else None


def _limb(body: _Body, side: str, role: str, child_role: str, name: str) -> _Part | None:
    if not (body.has(f"{side}_{role}") and body.has(f"{side}_{child_role}")):
        return None
    j, child = body.joint(f"{side}_{role}"), body.joint(f"{side}_{child_role}")
    a, b = body.rest[j], body.rest[child]
    length = float(np.linalg.norm(b - a))
    if length < MIN_SEGMENT_M:
        return None
    points, triangles = capsule(a, b, LIMB_RADIUS[role] * length)
    return _Part(f"{side}_{name}", points, triangles, [(j, a, b)], body.parent(j), child)


def _hand(body: _Body, side: str) -> _Part | None:
    if not (body.has(f"{side}_hand") and body.has(f"{side}_forearm")):
        return None
    hand, wrist = body.joint(f"{side}_hand"), body.at(f"{side}_hand")
    far = body.farthest_below(hand)
    direction = (far if far is not None else 2.0 * wrist - body.at(f"{side}_forearm")) - wrist
    direction /= np.linalg.norm(direction)
    tip = wrist + HAND_LENGTH * body.height * direction
    across = body.up if abs(np.dot(body.up, direction)) < 0.9 else body.forward
    side_axis = np.cross(across, direction)  # the palm's width: across the hand, level in a T-pose
    thickness = HAND_THICKNESS * body.height
    points, triangles = _box_between(wrist, tip, side_axis, HAND_WIDTH * body.height, thickness, 0.45 * thickness)
    return _Part(f"{side}_hand", points, triangles, [(hand, wrist, tip)], body.joint(f"{side}_forearm"))


def _foot(body: _Body, side: str) -> _Part | None:
    if not body.has(f"{side}_foot"):
        return None
    foot, ankle = body.joint(f"{side}_foot"), body.at(f"{side}_foot")
    toe = body.joint(f"{side}_toe") if body.has(f"{side}_toe") else None
    toe_end = body.farthest_below(toe if toe is not None else foot)
    if toe_end is None:
        toe_end = ankle + 0.12 * body.height * body.forward
    ahead = (toe_end - ankle) - np.dot(toe_end - ankle, body.up) * body.up
    ahead /= np.linalg.norm(ahead)
    chain_points = [ankle, toe_end] + ([body.rest[toe]] if toe is not None else [])
    sole = min(float(np.dot(p, body.up)) for p in chain_points)
    top = float(np.dot(ankle, body.up)) + FOOT_ABOVE_ANKLE * body.height
    mid = 0.5 * (sole + top)
    heel = body.level(ankle - HEEL_BACK * body.height * ahead, mid)
    front = body.level(toe_end, mid)
    height = top - sole
    width = FOOT_WIDTH * body.height
    points, triangles = _box_between(heel, front, body.up, height, width, 0.45 * min(height, width))
    if toe is not None and np.linalg.norm(body.rest[toe] - ankle) > MIN_SEGMENT_M:
        chain = [(foot, ankle, body.rest[toe]), (toe, body.rest[toe], toe_end)]
    else:
        chain = [(foot, ankle, toe_end)]
    return _Part(f"{side}_foot", points, triangles, chain)  # the heel stays with the foot: no blend up the shin


def _chain_segments(body: _Body, joints: list[int], end: np.ndarray) -> list:
    """(joint, start, end) for consecutive joints ending at `end`, zero-length bones left out."""
    ends = [body.rest[j] for j in joints[1:]] + [end]
    return [(j, body.rest[j], e) for j, e in zip(joints, ends) if np.linalg.norm(e - body.rest[j]) > MIN_SEGMENT_M]


def _path_up(body: _Body, joint: int, stop: int) -> list[int]:
    """The joints from `stop` (included) down to `joint` (included), root first."""
    path = [joint]
    while path[-1] != stop and body.parent(path[-1]) is not None:
        path.append(body.parent(path[-1]))
    return path[::-1]


def _trunk(body: _Body) -> list[_Part]:
    """Pelvis, torso, clavicles, neck and head; the torso spans the spine up to the shoulder line."""
    parts = []
    if not body.has("hips"):
        return parts
    hips, pelvis_at = body.joint("hips"), body.at("hips")
    arms = [body.at(f"{s}_upper_arm") for s in ("left", "right") if body.has(f"{s}_upper_arm")]
    legs = [body.at(f"{s}_upper_leg") for s in ("left", "right") if body.has(f"{s}_upper_leg")]
    depth = TORSO_DEPTH * body.height
    rounding = TORSO_ROUNDING * body.height
    if len(legs) == 2:
        thigh = LIMB_RADIUS["upper_leg"] * (np.linalg.norm(body.at("left_lower_leg") - legs[0])
                                            if body.has("left_lower_leg") else 0.4 * body.height)
        bottom = min(float(np.dot(p, body.up)) for p in legs) - 0.5 * thigh
        top = float(np.dot(pelvis_at, body.up)) + PELVIS_ABOVE_HIPS * body.height
        centre = pelvis_at + ((top + bottom) / 2.0 - float(np.dot(pelvis_at, body.up))) * body.up
        width = float(np.linalg.norm(legs[0] - legs[1])) + 1.8 * thigh
        axes = np.stack([body.left, body.forward, body.up])
        half = np.array([width, depth, top - bottom]) / 2.0 - rounding
        points, triangles = rounded_box(centre, axes, np.maximum(half, 0.0), rounding)
        parts.append(_Part("pelvis", points, triangles, [(hips, centre - 0.5 * body.up, centre + 0.5 * body.up)]))
    chest = None
    for s in ("left", "right"):
        for role in ("shoulder", "upper_arm"):
            if chest is None and body.has(f"{s}_{role}"):
                chest = body.parent(body.joint(f"{s}_{role}"))
    if len(arms) == 2 and chest is not None:
        shoulders = (arms[0] + arms[1]) / 2.0
        spine = _path_up(body, chest, hips)
        chain = _chain_segments(body, spine, shoulders)
        top = shoulders + TORSO_ABOVE_SHOULDERS * body.height * body.up
        width = TORSO_WIDTH_OF_SPAN * float(np.linalg.norm(arms[0] - arms[1]))
        if chain:
            points, triangles = _box_between(pelvis_at, top, body.left, width, depth, rounding)
            first = chain[0][0]
            parts.append(_Part("torso", points, triangles, chain, body.parent(first) if first != hips else None))
        for s in ("left", "right"):
            clavicle = _limb(body, s, "shoulder", "upper_arm", "clavicle")
            if clavicle is not None:
                parts.append(clavicle)
    if body.has("head"):
        head = body.joint("head")
        neck = _path_up(body, head, chest)[1:-1] if chest is not None else []
        if neck:
            chain = _chain_segments(body, neck, body.at("head"))
            if chain:
                points, triangles = capsule(chain[0][1], body.at("head"), NECK_RADIUS * body.height)
                parts.append(_Part("neck", points, triangles, chain, chest, head))
        radius = HEAD_RADIUS * body.height
        end = body.bone_end(head)
        direction = (end - body.at("head")) if end is not None else body.up
        centre = body.at("head") + 0.8 * radius * direction / np.linalg.norm(direction)
        points, triangles = capsule(centre, centre, radius)
        parts.append(_Part("head", points, triangles, [(head, body.at("head"), centre)]))
    return parts


def _covered(body: _Body, parts: list[_Part]) -> set[int]:
    """Joints the role parts already show: their chains, the hip joints under the pelvis, and what
    hangs below the hands and feet (fingers, toes)."""
    covered = {j for part in parts for j, _, _ in part.chain}
    if any(p.name == "pelvis" for p in parts):  # CMU's LHipJoint: from the hips to the thigh
        covered.update(body.parent(body.joint(f"{s}_upper_leg")) for s in ("left", "right"))
    for role in ("left_hand", "right_hand", "left_foot", "right_foot"):
        if body.has(role) and any(p.name == role for p in parts):
            covered.update(body.descendants(body.joint(role)))
    if body.has("head"):
        covered.update(body.descendants(body.joint("head")))
    if body.has("ball"):
        covered.add(body.joint("ball"))
    return covered


def build_mannequin(skeleton: Skeleton, roles: dict | None = None, name: str = "Mannequin") -> SkinnedMesh:
    """The skinned mannequin of `skeleton`'s rest pose (roles: `core.roles.detect_roles` when None)."""
    body = _Body(skeleton, detect_roles(skeleton) if roles is None else roles)
    parts = []
    for side in ("left", "right"):
        parts += [p for p in (_limb(body, side, "upper_leg", "lower_leg", "thigh"),
                              _limb(body, side, "lower_leg", "foot", "shin"),
                              _foot(body, side),
                              _limb(body, side, "upper_arm", "forearm", "upper_arm"),
                              _limb(body, side, "forearm", "hand", "forearm"),
                              _hand(body, side)) if p is not None]
    parts += _trunk(body)
    covered = _covered(body, parts)
    for j in range(len(skeleton)):
        end = body.bone_end(j)
        if j in covered or end is None:
            continue
        length = float(np.linalg.norm(end - body.rest[j]))
        radius = min(OTHER_BONE_RADIUS * length, OTHER_BONE_MAX_RADIUS * body.height)
        points, triangles = capsule(body.rest[j], end, radius)
        children = skeleton.children(j)
        parts.append(_Part(skeleton.names[j], points, triangles, [(j, body.rest[j], end)], body.parent(j),
                           children[0] if len(children) == 1 else None))
    return _merge(parts, name)


def _merge(parts: list[_Part], name: str) -> SkinnedMesh:
    points, triangles, indices, weights, spans = [], [], [], [], {}
    start = 0
    for part in parts:
        idx, w = chain_weights(part.points, part.chain, part.before, part.after)
        points.append(part.points)
        triangles.append(part.triangles + start)
        indices.append(idx)
        weights.append(w)
        spans[part.name] = (start, start + len(part.points))
        start += len(part.points)
    triangles = np.concatenate(triangles)
    return SkinnedMesh(name, np.concatenate(points), np.full(len(triangles), 3), triangles.ravel(),
                       np.concatenate(indices), np.concatenate(weights), spans)


__all__ = ["build_mannequin", "capsule", "rounded_box", "chain_weights", "LIMB_RADIUS"]
