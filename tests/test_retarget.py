"""Retargeting onto other humanoids (core.retarget), against analytic cases: the source's own
skeleton, A-pose arms and bone rolls, other chain counts, other proportions, planted feet, a held ball."""
from dataclasses import replace

import numpy as np
import pytest

from addon.core import quat
from addon.core.bonespace import pose_basis
from addon.core.errors import CourtsideError
from addon.core.retarget import CONTACT_ON, retarget
from addon.core.retarget_map import auto_map
from addon.core.skeleton import Skeleton

from retarget_rigs import MIXAMO, TARGETS, biped_rig, blender_rig, humanoid, rolled_rest, tall_foot_rig, unreal_rig

LIMB_BONES = [(f"{side}_{a}", f"{side}_{b}") for side in ("left", "right")
              for a, b in (("upper_arm", "forearm"), ("forearm", "hand"), ("upper_leg", "lower_leg"),
                           ("lower_leg", "foot"), ("foot", "toe"))]
FEET = np.array([a.endswith("_foot") for a, _ in LIMB_BONES])  # the feet keep their soles' turn, not direction


@pytest.fixture(scope="module")
def showcase():
    """Five seconds of the showcase performance from the default network: contacts and a ball."""
    from addon.core.bundle import load_bundle
    from addon.core.control_curves import load_control_preset
    from addon.core.presets import shipped_folder
    from addon.core.runtime.rig import skeleton_for_bundle
    from addon.core.synthesis import synthesize

    bundle = load_bundle(shipped_folder("models") / "default.npz")
    return synthesize(bundle, load_control_preset("showcase"), 5.0, None, skeleton_for_bundle(bundle)).take


def _directions(positions, bone_map, pairs):
    return np.stack([positions[:, bone_map.chains[b][0]] - positions[:, bone_map.chains[a][0]] for a, b in pairs],
                    axis=1)


def _angle_deg(u, v):
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1)))


def _limb_error_deg(source_take, result):
    src_pos = source_take.world()[1]
    dst_pos = result.take.world()[1]
    src_map = {c: [source_take.skeleton.index(b) for b in v] for c, v in result.source_map.chains.items()}
    dst_map = {c: [result.take.skeleton.index(b) for b in v] for c, v in result.target_map.chains.items()}
    u = np.stack([src_pos[:, src_map[b][0]] - src_pos[:, src_map[a][0]] for a, b in LIMB_BONES], axis=1)
    v = np.stack([dst_pos[:, dst_map[b][0]] - dst_pos[:, dst_map[a][0]] for a, b in LIMB_BONES], axis=1)
    return _angle_deg(u, v)


def test_own_skeleton_gives_the_source_back(showcase):
    out = retarget(showcase, showcase.skeleton)
    assert out.leg_ratio == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(quat.angle_between(out.take.rotations, showcase.rotations), 0.0, atol=1e-7)
    np.testing.assert_allclose(out.take.world()[1], showcase.world()[1], atol=1e-9)
    np.testing.assert_allclose(out.take.ball, showcase.ball, atol=1e-12)


def test_a_pose_and_rolled_bones_give_the_source_directions(showcase):
    """Mixamo-named, arms 45 degrees down at rest, every bone rolled: the pose keyed in the rolled
    bones' own frames (core.bonespace, Blender's convention) and read back through Blender's matrix
    chain points every limb bone the source's way."""
    target = humanoid(MIXAMO, 3, 1, arm_down_deg=45.0)
    out = retarget(showcase, target, foot_ik=False, hand_ik=False)
    rest_rot, rest_head = rolled_rest(target), target.rest_positions()
    basis_rot, basis_loc = pose_basis(target.parents, out.take.rotations, out.take.translations, rest_rot, rest_head)
    # Blender: M_j = M_parent (Rest_parent^-1 Rest_j) Basis_j, armature space.
    frames, joints = basis_rot.shape[:2]
    m_rot, m_pos = np.empty_like(basis_rot), np.empty_like(basis_loc)
    for j, p in enumerate(target.parents):
        rot, pos = rest_rot[j], rest_head[j]
        if p >= 0:
            rot = quat.multiply(quat.conjugate(rest_rot[p]), rest_rot[j])
            pos = quat.rotate(quat.conjugate(rest_rot[p]), rest_head[j] - rest_head[p])
            pos = m_pos[:, p] + quat.rotate(m_rot[:, p], pos)
            rot = quat.multiply(m_rot[:, p], rot)
        m_pos[:, j] = pos + quat.rotate(rot, basis_loc[:, j])
        m_rot[:, j] = quat.multiply(rot, basis_rot[:, j])
    np.testing.assert_allclose(m_pos, out.take.world()[1], atol=1e-9)
    src = _directions(showcase.world()[1], _index_map(showcase.skeleton, out.source_map), LIMB_BONES)
    dst = _directions(m_pos, _index_map(target, out.target_map), LIMB_BONES)
    error = _angle_deg(src, dst)
    assert error[:, ~FEET].max() < 1e-6
    # The feet turn from their rest as the source's (their soles tilt as the source's): their bones point the
    # source's way up to the difference of the rest feet, here the network skeleton's rounding of CMU's rest.
    assert error[:, FEET].max() < 1e-3


def _index_map(skeleton, bone_map):
    from addon.core.retarget_map import BoneMap

    return BoneMap(bone_map.name, {c: [skeleton.index(b) for b in v] for c, v in bone_map.chains.items()})


def _no_neck_rig():
    from retarget_rigs import BLENDER

    return humanoid(BLENDER, 2, 0)


@pytest.mark.parametrize("rig", [biped_rig, unreal_rig, blender_rig, _no_neck_rig])
def test_other_chain_counts_keep_limbs_head_and_chest(showcase, rig):
    """1 spine + 1 neck (collapse), 5 + 2 (spread), 3 + 2, 2 + none against the source's 3 + 2: the limbs
    still point the source's way, and the top of the spine turns as the source's top does."""
    target = rig()
    out = retarget(showcase, target, foot_ik=False, hand_ik=False)
    error = _limb_error_deg(showcase, out)
    assert error[:, ~FEET].max() < 1e-6 and error[:, FEET].max() < 1e-3
    w_src = showcase.world()[0]
    w_dst = out.take.world()[0]
    top_s = showcase.skeleton.index(out.source_map.chains["spine"][-1])
    top_t = target.index(out.target_map.chains["spine"][-1])
    # Relative to the first frame (the rest alignment of the chains differs by a fixed rotation).
    rel_s = quat.multiply(w_src[:, top_s], quat.conjugate(w_src[:1, top_s]))
    rel_t = quat.multiply(w_dst[:, top_t], quat.conjugate(w_dst[:1, top_t]))
    assert np.degrees(quat.angle_between(rel_s, rel_t)).max() < 1.0


def test_scaled_target_hips_height_ratio_is_the_leg_ratio(showcase):
    out = retarget(showcase, blender_rig())
    src_legs = retarget(showcase, showcase.skeleton).leg_ratio
    assert src_legs == pytest.approx(1.0)
    assert out.leg_ratio == pytest.approx(1.2 * 1.1, rel=1e-6)  # a 1.2 times larger body, legs 10 % longer
    # The hips' height, at the top of the legs (the upper legs' midpoint; the floor is z = 0).
    top_s = showcase.world()[1][:, [showcase.skeleton.index(n) for n in ("LeftUpLeg", "RightUpLeg")]].mean(axis=1)
    top_t = out.take.world()[1][:, [out.take.skeleton.index(n) for n in ("thigh.L", "thigh.R")]].mean(axis=1)
    np.testing.assert_allclose(top_t[:, 2] / top_s[:, 2], out.leg_ratio, rtol=1e-9)


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_planted_feet_and_held_ball_after_ik(showcase, name):
    target = TARGETS[name]()
    out = retarget(showcase, target)
    pos = out.take.world()[1]
    for k, side in enumerate(("left", "right")):
        planted = showcase.contacts[:, k] > CONTACT_ON
        assert planted.sum() > 10
        toe = target.index(out.target_map.chains[f"{side}_toe"][0])
        tip = pos[:, toe] + quat.rotate(out.take.world()[0][:, toe], target.tails[toe])
        assert np.linalg.norm(tip[planted] - out.foot_goals[planted, k], axis=-1).max() < 0.02
    held = ~np.isnan(out.palm_goals[..., 0])
    assert held.any()
    # The ball sits where it sat on the source's palm (the IK's reach, or the ball moved onto the palm).
    ball = np.broadcast_to(out.take.ball[:, None], out.palms.shape)
    one_hand = held.sum(axis=1) == 1
    on_palm = np.linalg.norm(ball - out.palms - out.ball_offsets, axis=-1)[held & one_hand[:, None]]
    assert on_palm.max() < 0.03


def _toe_tips(take, bone_map):
    rot, pos = take.world()
    joints = [take.skeleton.index(bone_map.chains[f"{side}_toe"][0]) for side in ("left", "right")]
    return np.stack([pos[:, j] + quat.rotate(rot[:, j], take.skeleton.tails[j]) for j in joints], axis=1)


def _soles(take, bone_map):
    """(F, 2, 3) heel, ball, toe tip (F, 2, 3, 3) of each foot: the heel under the ankle and the ball under the
    toe joint at the rest pose's sole height (the lowest of ankle, toe joint and toe tip), turned with the bones."""
    sk, (rot, pos) = take.skeleton, take.world()
    rest = sk.rest_positions()
    out = []
    for side in ("left", "right"):
        ankle, toe = (sk.index(bone_map.chains[f"{side}_{p}"][0]) for p in ("foot", "toe"))
        sole = min(rest[ankle, 2], rest[toe, 2], rest[toe, 2] + sk.tails[toe, 2])
        points = [(ankle, [0.0, 0.0, sole - rest[ankle, 2]]), (toe, [0.0, 0.0, sole - rest[toe, 2]]), (toe, sk.tails[toe])]
        out.append(np.stack([pos[:, j] + quat.rotate(rot[:, j], np.broadcast_to(o, (take.frames, 3))) for j, o in points],
                            axis=1))
    return np.stack(out, axis=1)


def test_a_taller_foot_keeps_its_sole_and_skates_no_more_than_the_source(showcase):
    """Ankles 4 cm higher above the toes (Rigify's metarig's foot shape): the foot turns from its rest as the
    source's does (its sole, flat at rest, as the source's, not its bone's direction); where the source's foot
    is near the floor the toe tip is the source's, scaled, so it skates as the source (before: 0.30 against
    0.13 m/s, the pins popping 3.8 cm at every contact and the heels 3 cm under the floor); no pops."""
    from addon.core.runtime.metrics import foot_skating

    target = tall_foot_rig()
    out = retarget(showcase, target)
    ratio = out.leg_ratio
    assert ratio == pytest.approx(0.957, abs=1e-3)  # the shins 4 cm shorter
    src_tips, dst_tips = _toe_tips(showcase, out.source_map), _toe_tips(out.take, out.target_map)
    skating = foot_skating(src_tips, showcase.fps)
    assert foot_skating(dst_tips / ratio, showcase.fps) <= skating + 0.01
    # The soles turn as the source's (the floor's normal turned as each foot turned from its rest).
    feet = [[sk.index(m.chains[f"{s}_foot"][0]) for s in ("left", "right")]
            for sk, m in ((showcase.skeleton, out.source_map), (target, out.target_map))]
    up = np.broadcast_to([0.0, 0.0, 1.0], (showcase.frames, 2, 3))
    normals = [quat.rotate(take.world()[0][:, f], up) for take, f in ((showcase, feet[0]), (out.take, feet[1]))]
    np.testing.assert_allclose(normals[1], normals[0], atol=1e-12)
    # Where the source's toe tip is in the skating band (2.5 cm), the target's is the source's scaled about the
    # start on the floor under the hips.
    hips = showcase.skeleton.index(out.source_map.chains["hips"][0])
    origin = np.array([*showcase.world()[1][0, hips, :2], 0.0])
    expected = origin + ratio * (src_tips - origin)
    near = src_tips[..., 2] < 0.025
    assert near.sum() > 100
    np.testing.assert_allclose(dst_tips[near], expected[near], atol=1e-6)
    # The soles stay on the floor (before: 3 cm under it): the lowest sole point is below the floor only where
    # the source's is, and where the foot end follows the source's, the sole is the source's scaled (within 2 mm:
    # this foot keeps the source's size, 4 % more than the scaled one, along its 20 cm).
    src_low = ratio * _soles(showcase, out.source_map)[..., 2].min(axis=-1)
    dst_low = _soles(out.take, out.target_map)[..., 2].min(axis=-1)
    assert dst_low.min() > min(src_low.min(), 0.0) - 1e-3
    follows = out.foot_weights == 1.0
    assert follows.mean() > 0.5
    assert np.abs(dst_low - src_low)[follows].max() < 2e-3
    # No pops: the target's toe tips (at the source's size) leave the source's by less than 1 cm a frame.
    step = np.linalg.norm(np.diff(dst_tips / ratio - (expected / ratio), axis=0), axis=-1)
    assert step.max() < 0.01


def test_foot_weight_blends_contacts_and_the_floor():
    """1 planted and near the floor, 0 high in the air, smoothsteps between (the height band, and FOOT_BLEND_S
    either side of a contact), then eased over FOOT_EASE_S: the largest within +-n frames, averaged over +-n
    (scipy's filters as the reference); never below the raw weight, and a change spread over 2n + 1 frames."""
    from scipy.ndimage import maximum_filter1d, uniform_filter1d

    from addon.core.retarget import FOOT_BLEND_S, FOOT_EASE_S, FOOT_NEAR_M, _foot_weight

    fps = 30.0
    frames = 61
    n = int(round(FOOT_EASE_S * fps / 2))

    def eased(w):
        return uniform_filter1d(maximum_filter1d(w, 2 * n + 1, mode="nearest"), 2 * n + 1, mode="nearest")

    planted = np.zeros(frames, dtype=bool)
    planted[30] = True
    high = np.full(frames, 1.0)
    weight = _foot_weight(planted, high, fps)
    blend = FOOT_BLEND_S * fps
    gap = np.abs(np.arange(frames) - 30) / blend
    x = np.clip(gap, 0.0, 1.0)
    raw = 1.0 - x * x * (3.0 - 2.0 * x)
    np.testing.assert_allclose(weight, eased(raw), atol=1e-12)
    assert (weight >= raw - 1e-12).all() and weight[30] == 1.0 and weight[0] == 0.0
    low, top = FOOT_NEAR_M
    heights = np.linspace(0.0, 0.2, frames)
    t = np.clip((heights - low) / (top - low), 0.0, 1.0)
    band = 1.0 - t * t * (3.0 - 2.0 * t)
    np.testing.assert_allclose(_foot_weight(np.zeros(frames, dtype=bool), heights, fps), eased(band), atol=1e-12)
    np.testing.assert_allclose(_foot_weight(planted, heights, fps), eased(np.maximum(raw, band)), atol=1e-12)
    # A one-frame hop out of the band (the sole 20 cm up in frame 30 only): the foot keeps following.
    hop = np.zeros(frames)
    hop[30] = 0.2
    assert _foot_weight(np.zeros(frames, dtype=bool), hop, fps).min() == 1.0


def test_bad_targets_name_what_is_missing(showcase):
    arms_only = Skeleton(["root", "LeftArm", "LeftForeArm", "LeftHand"], [-1, 0, 1, 2], [[0, 0, 1]] + [[0.3, 0, 0]] * 3)
    with pytest.raises(CourtsideError, match="left_upper_leg.*left_lower_leg.*left_foot"):
        retarget(showcase, arms_only)
    snake = Skeleton([f"seg{i}" for i in range(6)], [-1, 0, 1, 2, 3, 4], [[0.1, 0, 0]] * 6)
    with pytest.raises(CourtsideError, match="not a humanoid.*no bones for head, left_upper_arm"):
        retarget(showcase, snake)
    with pytest.raises(CourtsideError, match="other units"):
        retarget(showcase, unreal_rig(scale=100.0))  # the mannequin in centimetres
    partial = auto_map(unreal_rig())
    del partial.chains["right_hand"]
    with pytest.raises(CourtsideError, match="right_hand"):
        retarget(showcase, unreal_rig(), target_map=partial)


def _yaw(q):
    """The angle about z of pure yaw quaternions, unwrapped."""
    return np.unwrap(2.0 * np.arctan2(q[:, 3], q[:, 0]))


def test_root_motion_is_the_ground_projection_and_keeps_the_world(showcase):
    from addon.core.retarget import facing_yaw, with_root_motion

    rig = unreal_rig()  # with a bone beside the pelvis under the root, as Unreal's ik_foot_root
    rig = Skeleton(list(rig.names) + ["ik_foot_root"], list(rig.parents) + [rig.index("root")],
                   np.vstack([rig.offsets, np.zeros(3)]), np.vstack([rig.tails, [[0.0, 0.1, 0.0]]]))
    result = retarget(showcase, rig)
    out = result.take
    moved = with_root_motion(out, result.target_map)
    root, pelvis, beside = (out.skeleton.index(n) for n in ("root", "pelvis", "ik_foot_root"))
    body = [j for j in range(len(out.skeleton)) if j not in (root, beside)]  # the root bone itself now travels
    w_in, p_in = out.world()
    w_out, p_out = moved.world()
    np.testing.assert_allclose(p_out[:, body], p_in[:, body], atol=1e-9)
    np.testing.assert_allclose(quat.to_matrix(w_out[:, body]), quat.to_matrix(w_in[:, body]), atol=1e-12)
    # The root: on the floor under the pelvis, turned about the up axis only.
    np.testing.assert_array_equal(moved.translations[:, root, 2], 0.0)
    np.testing.assert_allclose(moved.translations[:, root, :2], p_in[:, pelvis, :2], atol=1e-12)
    np.testing.assert_allclose(moved.rotations[:, root, 1:3], 0.0, atol=1e-12)
    assert np.ptp(moved.translations[:, root, :2], axis=0).max() > 0.2
    # The pelvis keeps its height above the root and the rest of its rotation.
    np.testing.assert_allclose(moved.translations[:, pelvis, 2], p_in[:, pelvis, 2], atol=1e-12)
    # The yaw follows the body's facing, smoothed: within a few degrees, with less than half its wobble.
    yaw, facing = _yaw(moved.rotations[:, root]), facing_yaw(out, result.target_map)
    assert np.degrees(np.abs(yaw - facing).max()) < 10.0
    wobble = [np.sqrt(np.mean(np.diff(y, 2) ** 2)) for y in (yaw, facing)]
    assert wobble[0] < 0.5 * wobble[1]
    raw = with_root_motion(out, result.target_map, yaw_smoothing_s=0.0)
    np.testing.assert_allclose(_yaw(raw.rotations[:, root]), facing, atol=1e-12)
    # The bone beside the pelvis keeps its place under the root and travels with it.
    np.testing.assert_array_equal(moved.translations[:, beside], out.translations[:, beside])
    np.testing.assert_array_equal(moved.rotations[:, beside], out.rotations[:, beside])
    np.testing.assert_allclose(p_out[:, beside], p_out[:, root], atol=1e-12)
    # Another floor: the root stands on it.
    np.testing.assert_array_equal(with_root_motion(out, result.target_map, floor=0.05).translations[:, root, 2], 0.05)
    assert with_root_motion(showcase) is showcase  # the hips are the root already


def test_root_yaw_turns_with_the_body(showcase):
    """The whole take turned by a steady spin about the floor's origin: the root's yaw turns by exactly
    that spin (the smoothing passes a steady turn unchanged, to the first and last frame), its place with it."""
    from addon.core.retarget import with_root_motion

    out = retarget(showcase, unreal_rig()).take
    root = out.skeleton.index("root")
    spin = np.linspace(0.0, 3.0 * np.pi, out.frames)  # one and a half turns
    turn = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), spin)
    rotations, translations = out.rotations.copy(), out.translations.copy()
    rotations[:, root] = quat.multiply(turn, rotations[:, root])
    translations[:, root] = quat.rotate(turn, translations[:, root])
    spun = replace(out, rotations=rotations, translations=translations)
    a, b = with_root_motion(out), with_root_motion(spun)
    np.testing.assert_allclose(_yaw(b.rotations[:, root]) - _yaw(a.rotations[:, root]), spin, atol=1e-9)
    np.testing.assert_allclose(b.translations[:, root], quat.rotate(turn, a.translations[:, root]), atol=1e-9)
    body = [j for j in range(len(out.skeleton)) if j != root]
    np.testing.assert_allclose(b.world()[1][:, body], spun.world()[1][:, body], atol=1e-9)


def test_root_motion_with_a_bone_between_the_root_and_the_hips(showcase):
    """root -> offset -> pelvis: the root's child that carries the hips is compensated, the body kept."""
    from addon.core.retarget import with_root_motion

    rig = unreal_rig()
    names = [rig.names[0], "offset"] + list(rig.names[1:])
    parents = [-1, 0] + [1 if p == 0 else int(p) + 1 for p in rig.parents[1:]]
    offsets = np.vstack([rig.offsets[:1], np.zeros((1, 3)), rig.offsets[1:]])
    tails = np.vstack([rig.tails[:1], [[0.0, 0.0, 0.05]], rig.tails[1:]])
    result = retarget(showcase, Skeleton(names, parents, offsets, tails))
    moved = with_root_motion(result.take, result.target_map)
    root, pelvis = 0, names.index("pelvis")
    p_in, p_out = result.take.world()[1], moved.world()[1]
    np.testing.assert_allclose(p_out[:, 1:], p_in[:, 1:], atol=1e-9)
    np.testing.assert_array_equal(moved.translations[:, root, 2], 0.0)
    np.testing.assert_allclose(moved.translations[:, root, :2], p_in[:, pelvis, :2], atol=1e-12)
    np.testing.assert_array_equal(moved.translations[:, pelvis], result.take.translations[:, pelvis])
