"""Standing height from the rest offsets alone: one number with or without the T-pose frame, equal to
the height measured on a straight-legged pose (the independent reference: forward kinematics of the
T-pose frame, and a hand-built skeleton whose straight height is known)."""
from __future__ import annotations

import numpy as np
import pytest

from addon.core import quat
from addon.core.library import load_clip
from addon.core.skeleton import Skeleton, forward_kinematics
from addon.core.units import leg_chains, standing_height


def pose_height(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> float:
    """Vertical extent (Z) of one pose by forward kinematics, End Sites included."""
    g_rot, g_pos = forward_kinematics(skeleton.parents, rotations[None], translations[None])
    has_tail = ~np.isnan(skeleton.tails[:, 0])
    tips = g_pos[0, has_tail] + quat.rotate(g_rot[0, has_tail], skeleton.tails[has_tail])
    z = np.concatenate([g_pos[0, :, 2], tips[:, 2]])
    return float(z.max() - z.min())


@pytest.mark.parametrize("name", ["06_02.bvh", "07_01.bvh", "09_01.bvh"])
def test_one_height_with_or_without_the_tpose_frame(cmu, name):
    without = load_clip(cmu / name, use_sidecar=False)
    kept = load_clip(cmu / name, remove_tpose=False, use_sidecar=False)
    assert without.tpose_frame == 0 and kept.tpose_frame is None
    assert without.height() == kept.height()
    # The T-pose frame stands straight-legged: measured there by forward kinematics, within 0.5 %
    # (it read 1.536 m on the frame against 1.484 m for the splayed rest pose before: 3.4 % apart).
    measured = pose_height(kept.skeleton, kept.rotations[0], kept.translations[0])
    assert without.height() == pytest.approx(measured, rel=5e-3)  # measured 0.07-0.4 %
    assert without.unit_name == "cmu"


def test_cmu_subject_6_is_1_54_m(cmu):
    assert load_clip(cmu / "06_02.bvh", use_sidecar=False).height() == pytest.approx(1.537, abs=1e-3)


def figure(splay_deg: float) -> tuple[Skeleton, float]:
    """A stick figure (Z up) with both legs turned `splay_deg` outwards at the hip; its straight height."""
    thigh, shin, foot_drop, torso, head_top, pelvis = 0.45, 0.43, 0.08, 0.5, 0.3, 0.1
    a = np.radians(splay_deg)
    names = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot",
             "RightToe", "Spine", "Head"]
    parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9]
    out = lambda side, length: [side * length * np.sin(a), 0.0, -length * np.cos(a)]  # noqa: E731
    offsets = [[0, 0, 0], [0.1, 0, -pelvis], out(1, thigh), out(1, shin), [0, 0.1, -foot_drop],
               [-0.1, 0, -pelvis], out(-1, thigh), out(-1, shin), [0, 0.1, -foot_drop], [0, 0, torso], [0, 0, 0.1]]
    tails = np.full((len(names), 3), np.nan)
    tails[names.index("Head")] = [0, 0, head_top - 0.1]
    tails[names.index("LeftToe")] = tails[names.index("RightToe")] = [0, 0.05, 0]
    return Skeleton(names, parents, offsets, tails), torso + head_top + pelvis + thigh + shin + foot_drop


def test_splayed_legs_count_straight():
    straight, height = figure(0.0)
    splayed, same_height = figure(25.0)
    assert same_height == height
    roles = {"left_upper_leg": "LeftUpLeg", "left_foot": "LeftFoot",
             "right_upper_leg": "RightUpLeg", "right_foot": "RightFoot"}
    legs = leg_chains(roles)
    assert legs == [("LeftUpLeg", "LeftFoot"), ("RightUpLeg", "RightFoot")]
    assert standing_height(straight, 2) == pytest.approx(height, abs=1e-12)  # the rest extent
    assert standing_height(straight, 2, legs) == pytest.approx(height, abs=1e-12)
    assert standing_height(splayed, 2) < height - 0.05  # the extent of a splayed rest pose is short
    assert standing_height(splayed, 2, legs) == pytest.approx(height, abs=1e-12)


def test_without_leg_roles_it_is_the_rest_extent():
    splayed, _ = figure(25.0)
    extent = standing_height(splayed, 2)
    assert standing_height(splayed, 2, []) == extent
    assert standing_height(splayed, 2, [("Spine", "LeftFoot")]) == extent  # not a chain: ignored
    assert standing_height(splayed, 2, [("Nope", "LeftFoot")]) == extent
