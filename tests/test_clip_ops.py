"""Units, T-pose, resampling and mirroring on real CMU clips and analytic cases."""
from dataclasses import replace

import numpy as np
import pytest

from addon.core import quat
from addon.core.bvh import format_bvh, read_bvh
from addon.core.clip import clip_from_bvh
from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.mirror import mirror_clip
from addon.core.retime import picked_frames, resample
from addon.core.tpose import detect_tpose, held_pose_ends, trim_held_pose
from addon.core.units import detect_unit_scale


def test_cmu_unit_and_height(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    assert clip.unit_name == "cmu" and clip.unit_scale == pytest.approx(0.0254 / 0.45)
    assert 1.45 < clip.height() < 1.9
    # Root height in metres: hips about 0.9 m above the floor while dribbling.
    assert 0.7 < np.median(clip.root_positions[:, 2]) < 1.1


@pytest.mark.parametrize("unit,scale", [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254)])
def test_unit_detection_of_rescaled_file(cmu, tmp_path, unit, scale):
    bvh = read_bvh(cmu / "06_02.bvh")
    to_unit = (0.0254 / 0.45) / scale
    motion = bvh.motion[:5].copy()
    motion[:, :3] *= to_unit
    path = tmp_path / f"in_{unit}.bvh"
    path.write_text(format_bvh(bvh.names, bvh.parents, bvh.offsets * to_unit, bvh.channels, motion,
                               bvh.frame_time, bvh.tails * to_unit))
    clip = load_clip(path, remove_tpose=False)
    assert clip.unit_name == unit and clip.unit_scale == pytest.approx(scale)
    ref = load_clip(cmu / "06_02.bvh", remove_tpose=False)
    np.testing.assert_allclose(clip.world_positions(), ref.world_positions()[:5], atol=1e-5)


def test_unit_detection_fallback_for_implausible_heights():
    scale, name = detect_unit_scale(3.0e5)  # no known unit makes this a human
    assert name == "auto" and 3.0e5 * scale == pytest.approx(1.75)


def test_every_cmu_file_has_its_tpose_at_frame_zero(cmu):
    for path in sorted(cmu.glob("*.bvh")):
        raw = load_clip(path, remove_tpose=False)
        assert detect_tpose(raw) == 0, path.name
        clip = load_clip(path)
        assert clip.tpose_frame == 0 and clip.frames == raw.frames - 1
        # The motion itself has no T-pose left to find.
        assert detect_tpose(clip) is None, path.name


def test_a_pose_held_at_the_end_of_a_take_is_trimmed(cmu):
    """CMU 06_02 ends with 81 frames of one pose (the export held the take's last frame). Trimming keeps
    the first held frame; an analytic clip with short repeats (under 0.1 s) keeps them all."""
    clip = load_clip(cmu / "06_02.bvh")
    assert held_pose_ends(clip) == (0, 81)
    trimmed = trim_held_pose(clip)
    assert trimmed.frames == clip.frames - 81
    np.testing.assert_array_equal(trimmed.rotations[-1], clip.rotations[-1])
    assert held_pose_ends(trimmed) == (0, 0)
    moving = load_clip(cmu / "06_05.bvh")
    assert held_pose_ends(moving) == (0, 0) and trim_held_pose(moving) is moving
    # 4 leading repeats at 120 fps (under 12 frames) are motion that paused; 20 are a hold
    for repeats, expected in ((4, 0), (20, 20)):
        rot = np.concatenate([np.repeat(moving.rotations[:1], repeats, axis=0), moving.rotations])
        tra = np.concatenate([np.repeat(moving.translations[:1], repeats, axis=0), moving.translations])
        padded = replace(moving, rotations=rot, translations=tra, ball=None)
        assert held_pose_ends(padded) == (expected, 0)
        if expected:
            np.testing.assert_array_equal(trim_held_pose(padded).rotations, moving.rotations)
    still = replace(moving, rotations=np.repeat(moving.rotations[:1], 50, axis=0),
                    translations=np.repeat(moving.translations[:1], 50, axis=0), ball=None)
    assert held_pose_ends(still) == (0, 0) and trim_held_pose(still) is still  # one pose: kept, not emptied


def test_resample_120_to_30_with_frame_shifts(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    for shift in range(4):
        v = resample(clip, 30.0, shift)
        assert v.fps == 30.0 and v.name.startswith("06_02@30hz")
        np.testing.assert_array_equal(v.rotations, clip.rotations[shift::4])
        np.testing.assert_array_equal(picked_frames(clip, 30.0, shift), np.arange(clip.frames)[shift::4])


def test_picked_frames_need_a_rate_that_divides_the_clips(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    with pytest.raises(CourtsideError, match=r"06_02.bvh: clip rate 120.0 Hz is not a whole multiple of 50.0 Hz"):
        picked_frames(clip, 50.0)


def test_resample_non_integer_ratio_interpolates(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    out = resample(clip, 50.0)  # 2.4 source frames per output frame
    t = 2.4 * 3  # output frame 3 sits between source frames 7 and 8
    expected_root = clip.root_positions[7] * 0.8 + clip.root_positions[8] * 0.2
    np.testing.assert_allclose(out.root_positions[3], expected_root, atol=1e-12)
    half = quat.slerp(clip.rotations[7], clip.rotations[8], 0.2)
    assert quat.angle_between(out.rotations[3], half).max() < 1e-9
    assert out.frames == int(np.floor((clip.frames - 1) / 2.4)) + 1 and t == pytest.approx(7.2)


def test_mirror_twice_is_identity_and_left_follows_reflected_right(cmu):
    clip = load_clip(cmu / "06_02.bvh")
    mirrored = mirror_clip(clip)
    assert mirrored.name == "06_02_mirror" and mirrored.mirrored
    names = clip.skeleton.names
    world = clip.world_positions()
    mworld = mirrored.world_positions()
    left, right = names.index("LeftFoot"), names.index("RightFoot")
    reflected_right = world[:, right] * np.array([-1.0, 1.0, 1.0])  # CMU: lateral axis is X
    np.testing.assert_allclose(mworld[:, left], reflected_right, atol=1e-9)
    back = mirror_clip(mirrored)
    assert back.name == "06_02" and not back.mirrored
    np.testing.assert_allclose(back.rotations, clip.rotations, atol=1e-15)
    np.testing.assert_allclose(back.translations, clip.translations, atol=1e-15)
    np.testing.assert_allclose(back.skeleton.offsets, clip.skeleton.offsets, atol=1e-15)


def test_mirror_without_pairs_is_a_clear_error(cmu):
    from addon.core.errors import CourtsideError

    clip = load_clip(cmu / "06_02.bvh")
    with pytest.raises(CourtsideError, match="no left/right joint pairs"):
        mirror_clip(clip, pairs=[])


def test_z_up_file_is_taken_as_is(cmu, tmp_path):
    bvh = read_bvh(cmu / "06_02.bvh")
    turn = lambda v: np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)  # noqa: E731  Y up -> Z up
    motion = np.zeros((3, bvh.motion.shape[1]))
    motion[:, :3] = turn(bvh.motion[1:4, :3])  # root translation only, no rotations
    path = tmp_path / "z_up.bvh"
    path.write_text(format_bvh(bvh.names, bvh.parents, turn(bvh.offsets), bvh.channels, motion, bvh.frame_time,
                               turn(bvh.tails)))
    z_clip = load_clip(path, remove_tpose=False)
    y_clip = clip_from_bvh(bvh)
    scale = y_clip.unit_scale
    assert z_clip.unit_scale == pytest.approx(scale)
    expected = (y_clip.skeleton.rest_positions() - y_clip.skeleton.offsets[0])[None] + motion[:, None, :3] * scale
    np.testing.assert_allclose(z_clip.world_positions(), expected, atol=1e-9)
