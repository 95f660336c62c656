"""The mannequin (core.mannequin) and linear-blend skinning (core.skinning), against analytic shapes
and rigid motions."""
import numpy as np
import pytest

from addon.core import quat
from addon.core.library import load_clip
from addon.core.mannequin import LIMB_RADIUS, build_mannequin, capsule, chain_weights, rounded_box
from addon.core.skeleton import Skeleton, forward_kinematics
from addon.core.skinning import MAX_INFLUENCES, SkinnedMesh, linear_blend_skinning, strongest_influences

RNG = np.random.default_rng(14)


def closed_and_outward(triangles: np.ndarray, points: np.ndarray) -> float:
    """Assert every edge is shared by exactly two triangles in opposite directions (a closed,
    consistently oriented surface) and V - E + F = 2 per component; return the signed volume."""
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed), "an edge is used twice in one direction"
    reverse = {tuple(e) for e in directed[:, ::-1]}
    assert all(tuple(e) in reverse for e in directed), "an edge has no opposite: the surface is open"
    edges = len(directed) // 2
    used = len(np.unique(triangles))
    assert used == len(points)
    a, b, c = points[triangles[:, 0]], points[triangles[:, 1]], points[triangles[:, 2]]
    assert np.linalg.norm(np.cross(b - a, c - a), axis=1).min() > 1e-12, "a degenerate triangle"
    return used - edges + len(triangles), float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def distance_to_segment(p, a, b):
    t = np.clip((p - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


@pytest.fixture(scope="module")
def cmu_skeleton(cmu):
    return load_clip(cmu / "06_02.bvh").skeleton


def test_capsule_points_lie_at_its_radius_and_it_is_closed():
    a, b, r = np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.2, -0.1]), 0.07
    points, triangles = capsule(a, b, r)
    assert np.abs(distance_to_segment(points, a, b) - r).max() < 1e-12
    euler, volume = closed_and_outward(triangles, points)
    assert euler == 2
    exact = np.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * np.pi * r ** 3
    assert 0.9 * exact < volume < exact  # inscribed polygons: a little less, never more


def test_a_capsule_of_no_length_is_a_sphere():
    centre = np.array([1.0, 2.0, 3.0])
    points, triangles = capsule(centre, centre, 0.1)
    assert np.abs(np.linalg.norm(points - centre, axis=1) - 0.1).max() < 1e-12
    euler, volume = closed_and_outward(triangles, points)
    assert euler == 2 and 0.9 < volume / (4.0 / 3.0 * np.pi * 1e-3) < 1.0


def test_rounded_box_points_lie_at_the_rounding_from_the_inner_box():
    axes = quat.to_matrix(quat.normalize(RNG.normal(size=4)))  # a right-handed rotation
    centre, half, r = np.array([0.5, -1.0, 2.0]), np.array([0.1, 0.05, 0.2]), 0.03
    points, triangles = rounded_box(centre, axes, half, r)
    local = (points - centre) @ axes.T
    outside = local - np.clip(local, -half, half)
    assert np.abs(np.linalg.norm(outside, axis=1) - r).max() < 1e-12
    euler, volume = closed_and_outward(triangles, points)
    assert euler == 2
    w, d, h = 2 * half
    exact = w * d * h + 2 * r * (w * d + d * h + h * w) + np.pi * r * r * (w + d + h) + 4.0 / 3.0 * np.pi * r ** 3
    assert 0.97 * exact < volume < exact


def test_chain_weights_blend_half_and_half_at_the_joint():
    a, b, c = np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 2.0])
    chain = [(3, a, b), (5, b, c)]
    points = np.array([[0.1, 0.0, 0.0], [0.1, 0.0, 0.5], [0.1, 0.0, 1.0], [0.1, 0.0, 1.5], [0.1, 0.0, 2.0]])
    indices, weights = chain_weights(points, chain, before=1, after=None)
    dense = np.zeros((len(points), 6))
    np.add.at(dense, (np.arange(len(points))[:, None], indices), weights)
    np.testing.assert_allclose(dense[:, [1, 3, 5]], [[0.5, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.5, 0.5],
                                                      [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]], atol=1e-12)


def test_cmu_mannequin_parts_weights_and_size(cmu_skeleton):
    mesh = build_mannequin(cmu_skeleton)
    expected_parts = {f"{s}_{p}" for s in ("left", "right")
                      for p in ("thigh", "shin", "foot", "upper_arm", "forearm", "hand", "clavicle")}
    assert set(mesh.parts) == expected_parts | {"pelvis", "torso", "neck", "head"}  # no stray capsules
    assert 1_000 < len(mesh.points) < 8_000 and set(mesh.face_counts.tolist()) == {3}
    assert mesh.influences == MAX_INFLUENCES
    np.testing.assert_allclose(mesh.joint_weights.sum(axis=1), 1.0, atol=1e-12)
    assert (mesh.joint_weights >= 0).all() and ((mesh.joint_weights > 0).sum(axis=1) <= MAX_INFLUENCES).all()
    assert mesh.joint_indices.min() >= 0 and mesh.joint_indices.max() < len(cmu_skeleton)
    triangles = mesh.face_indices.reshape(-1, 3)
    euler, volume = closed_and_outward(triangles, mesh.points)
    assert euler == 2 * len(mesh.parts) and volume > 0  # one closed surface per part
    # The thigh: a capsule around hip -> knee at its role's radius; weighted to the thigh, and to
    # the shin only near the knee.
    rest = cmu_skeleton.rest_positions()
    hip, knee = rest[cmu_skeleton.index("LeftUpLeg")], rest[cmu_skeleton.index("LeftLeg")]
    first, end = mesh.parts["left_thigh"]
    radius = LIMB_RADIUS["upper_leg"] * np.linalg.norm(knee - hip)
    assert np.abs(distance_to_segment(mesh.points[first:end], hip, knee) - radius).max() < 1e-12
    owners = {cmu_skeleton.names[j] for j in np.unique(mesh.joint_indices[first:end][mesh.joint_weights[first:end] > 0])}
    assert owners == {"LHipJoint", "LeftUpLeg", "LeftLeg"}
    # The head sits above the neck, the feet reach the floor of the rest pose.
    head = mesh.points[slice(*mesh.parts["head"])]
    assert head[:, 2].max() > rest[cmu_skeleton.index("Head"), 2] + 0.1
    foot = mesh.points[slice(*mesh.parts["left_foot"])]
    toe_end = rest[cmu_skeleton.index("LeftToeBase")] + cmu_skeleton.tails[cmu_skeleton.index("LeftToeBase")]
    assert abs(foot[:, 2].min() - toe_end[2]) < 1e-9


def pose_of(skeleton, rotations):
    translations = np.broadcast_to(skeleton.offsets, rotations.shape[:-1] + (3,))
    return forward_kinematics(skeleton.parents, rotations, translations)


def test_skinning_the_rest_pose_gives_the_rest_mesh(cmu_skeleton):
    mesh = build_mannequin(cmu_skeleton)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (len(cmu_skeleton), 1))
    rot, pos = pose_of(cmu_skeleton, identity)
    skinned = linear_blend_skinning(mesh, identity, cmu_skeleton.rest_positions(), rot, pos)
    assert np.abs(skinned - mesh.points).max() < 1e-12


def test_skinning_follows_rigid_motion_and_one_bone(cmu_skeleton):
    mesh = build_mannequin(cmu_skeleton)
    joints = len(cmu_skeleton)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (joints, 1))
    rest = cmu_skeleton.rest_positions()
    # The whole body turned and moved: every point moves rigidly.
    turn = quat.normalize(RNG.normal(size=4))
    rotations = identity.copy()
    rotations[0] = turn
    rot, pos = pose_of(cmu_skeleton, rotations)
    pos = pos + np.array([1.0, 2.0, 0.5])
    skinned = linear_blend_skinning(mesh, identity, rest, rot, pos)
    assert np.abs(skinned - (quat.rotate(turn, mesh.points) + [1.0, 2.0, 0.5])).max() < 1e-12
    # The left elbow bent: the hand box turns rigidly about the elbow, the head does not move.
    elbow = cmu_skeleton.index("LeftForeArm")
    bend = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(60.0))
    rotations = identity.copy()
    rotations[elbow] = bend
    rot, pos = pose_of(cmu_skeleton, rotations)
    skinned = linear_blend_skinning(mesh, identity, rest, rot, pos)
    hand = slice(*mesh.parts["left_hand"])
    far = mesh.joint_weights[hand, 0] == 1.0  # away from the wrist's blend
    expected = quat.rotate(bend, mesh.points[hand][far] - rest[elbow]) + rest[elbow]
    assert far.sum() > 50 and np.abs(skinned[hand][far] - expected).max() < 1e-12
    head = slice(*mesh.parts["head"])
    assert np.abs(skinned[head] - mesh.points[head]).max() < 1e-12


def test_a_skeleton_without_roles_gets_a_capsule_per_bone():
    skeleton = Skeleton(["root", "a", "b"], [-1, 0, 1], [[0, 0, 0], [0, 0, 0.5], [0.3, 0, 0]],
                        [[np.nan] * 3, [np.nan] * 3, [0.2, 0, 0]])
    mesh = build_mannequin(skeleton)
    assert set(mesh.parts) == {"root", "a", "b"}
    np.testing.assert_allclose(mesh.joint_weights.sum(axis=1), 1.0)
    euler, _ = closed_and_outward(mesh.face_indices.reshape(-1, 3), mesh.points)
    assert euler == 6


def test_strongest_influences_keep_the_largest_and_renormalise():
    indices = np.array([[0, 1, 2, 3, 4, 5], [2, 0, 0, 0, 0, 0]])
    weights = np.array([[0.1, 0.3, 0.05, 0.2, 0.25, 0.1], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    idx, w = strongest_influences(indices, weights)
    assert idx[0].tolist() == [1, 4, 3, 0] and np.allclose(w[0], np.array([0.3, 0.25, 0.2, 0.1]) / 0.85)
    assert idx[1, 0] == 2 and w[1].tolist() == [1.0, 0.0, 0.0, 0.0]  # no weight: all on the first
    with pytest.raises(ValueError):
        SkinnedMesh("bad", np.zeros((2, 3)), [3], [0, 1, 1], np.zeros((2, 4)), np.zeros((2, 3)))


def mixamo_a_pose() -> Skeleton:
    """A Mixamo-named rig in metres, arms 45 degrees down (A-pose), three spine bones."""
    down = np.array([np.cos(np.radians(45.0)), 0.0, -np.sin(np.radians(45.0))])
    joints = [("Hips", None, [0, 0, 1.0]), ("Spine", "Hips", [0, 0, 0.1]), ("Spine1", "Spine", [0, 0, 0.12]),
              ("Spine2", "Spine1", [0, 0, 0.12]), ("Neck", "Spine2", [0, 0, 0.15]), ("Head", "Neck", [0, 0, 0.1])]
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        arm = down * [x, 1, 1]
        joints += [(f"{side}Shoulder", "Spine2", [0.05 * x, 0, 0.1]), (f"{side}Arm", f"{side}Shoulder", [0.13 * x, 0, 0]),
                   (f"{side}ForeArm", f"{side}Arm", 0.28 * arm), (f"{side}Hand", f"{side}ForeArm", 0.25 * arm),
                   (f"{side}HandIndex1", f"{side}Hand", 0.09 * arm),
                   (f"{side}UpLeg", "Hips", [0.09 * x, 0, -0.06]), (f"{side}Leg", f"{side}UpLeg", [0, 0, -0.44]),
                   (f"{side}Foot", f"{side}Leg", [0, 0, -0.42]), (f"{side}ToeBase", f"{side}Foot", [0, -0.13, -0.06])]
    names = [f"mixamorig:{n}" for n, _, _ in joints]
    parents = [-1 if p is None else names.index(f"mixamorig:{p}") for _, p, _ in joints]
    tails = np.full((len(joints), 3), np.nan)
    tails[names.index("mixamorig:Head")] = [0, 0, 0.2]
    for side in ("Left", "Right"):
        tails[names.index(f"mixamorig:{side}ToeBase")] = [0, -0.07, 0]
    return Skeleton(names, parents, [o for _, _, o in joints], tails)


def test_a_mixamo_a_pose_rig_gets_the_same_parts_and_a_hand_along_its_arm():
    skeleton = mixamo_a_pose()
    mesh = build_mannequin(skeleton)
    assert {"torso", "pelvis", "neck", "head", "left_hand", "right_foot", "left_clavicle"} <= set(mesh.parts)
    assert not set(mesh.parts) & set(skeleton.names)  # no stray capsules: every bone has its part
    np.testing.assert_allclose(mesh.joint_weights.sum(axis=1), 1.0, atol=1e-12)
    # The torso is weighted along the three spine bones (and the hips at its bottom).
    torso = slice(*mesh.parts["torso"])
    owners = {skeleton.names[j] for j in np.unique(mesh.joint_indices[torso][mesh.joint_weights[torso] > 0])}
    assert owners == {"mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"}
    # The hand box points down the arm, 45 degrees below level.
    rest = skeleton.rest_positions()
    wrist = rest[skeleton.index("mixamorig:LeftHand")]
    hand = mesh.points[slice(*mesh.parts["left_hand"])]
    tip = hand[np.argmax(np.linalg.norm(hand - wrist, axis=1))] - wrist
    assert np.degrees(np.arccos(-tip[2] / np.linalg.norm(tip[[0, 2]]))) == pytest.approx(45.0, abs=12.0)
    # The soles stand on the rest pose's floor (the toe ends).
    assert mesh.points[:, 2].min() == pytest.approx(rest[skeleton.index("mixamorig:LeftToeBase"), 2], abs=1e-9)
