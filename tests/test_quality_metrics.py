"""The evaluation metrics (core/evaluation/metrics.py) against analytic cases."""
import math

import numpy as np
import pytest
from conftest import copy_clips

from addon.core.analysis import analyze_clip
from addon.core.evaluation import metrics
from addon.core.evaluation.motion import motion_from_analysis, posture_measures
from addon.core.library import load_clip

FPS = 30.0


def test_skating_of_a_planted_foot_sliding_at_a_known_speed():
    frames, speed = 60, 0.4
    t = np.arange(frames) / FPS
    feet = np.zeros((frames, 2, 3))
    feet[:, 0, 0] = speed * t  # the left foot slides on its floor; the right one stays put
    heights = np.full((frames, 2), 0.03)  # a toe joint 3 cm above the sole: its own floor
    assert metrics.skating(feet, heights, FPS) == pytest.approx(speed, rel=1e-9)
    # Lifted 5 cm above its own floor (twice H = 2.5 cm) for the second half, it does not skate there.
    heights[30:, 0] = 0.03 + 0.05
    assert metrics.skating(feet, heights, FPS) == pytest.approx(speed * 29 / 59, rel=1e-9)


def test_penetration_and_float():
    heights = np.array([[-0.02, 0.0], [0.0, 0.05], [0.04, 0.0]])
    assert metrics.penetration(heights) == pytest.approx(0.02 / 6)
    planted = np.array([[True, False], [False, True], [True, False]])
    rest = np.array([0.01, 0.01])
    # planted heights -0.02, 0.05, 0.04 above a rest of 0.01: 0, 0.04, 0.03 -> mean 0.07 / 3
    assert metrics.planted_float(heights, planted, rest) == pytest.approx(0.07 / 3)
    assert metrics.planted_heights(heights, planted) == pytest.approx([0.01, 0.05])


def test_jerk_of_a_cubic_track_is_six_times_its_coefficient():
    t = np.arange(40) / FPS
    positions = np.zeros((40, 1, 3))
    positions[:, 0, 2] = 2.5 * t ** 3  # d3/dt3 = 15 m/s^3, exact for finite differences of a cubic
    assert metrics.jerk(positions, FPS) == pytest.approx(np.full((37, 1), 15.0), rel=1e-6)


def test_bone_length_variation():
    frames = 10
    positions = np.zeros((frames, 2, 3))
    positions[:, 1, 0] = 1.0
    assert metrics.bone_length_variation(positions, [-1, 0]) == 0.0
    positions[5, 1, 0] = 1.1  # lengths 1.0 x 9 and 1.1: ptp 0.1 over a mean of 1.01
    assert metrics.bone_length_variation(positions, [-1, 0]) == pytest.approx(0.1 / 1.01)


def test_capsule_point_inside_and_outside():
    a = np.array([[[0.0, 0.0, 0.0]]])
    b = np.array([[[0.0, 0.0, 1.0]]])
    assert metrics.segment_distance(np.array([0.3, 0.0, 0.5]), a[0, 0], b[0, 0]) == pytest.approx(0.3)
    assert metrics.segment_distance(np.array([0.0, 0.4, 1.3]), a[0, 0], b[0, 0]) == pytest.approx(0.5)  # past the end
    points = np.array([[0.1, 0.0, 0.5], [0.2, 0.0, 0.5], [0.0, 0.0, -0.05], [0.0, 0.0, -0.2]])
    inside = metrics.inside_capsules(points, np.repeat(a, 4, axis=0), np.repeat(b, 4, axis=0), 0.15)
    assert inside.tolist() == [True, False, True, False]


def test_hand_gap_and_contact_events():
    ball = np.array([[0.0, 0.0, 1.0]])
    palms = np.array([[[0.5, 0.0, 1.0], [0.0, 0.3, 1.0]]])
    assert metrics.hand_gap(ball, palms, 0.12) == pytest.approx([0.18])
    on, off = metrics.events(np.array([0, 1, 1, 0, 0, 1, 1, 1, 0], dtype=bool))
    assert on.tolist() == [1, 5] and off.tolist() == [2, 7]


def test_midair_reversal_counts_a_ball_turning_in_the_air_not_a_floor_bounce():
    t = np.arange(90) / FPS
    # A floor bounce at 30 Hz: the sampled low point sits above the floor but the ball moves fast.
    bounce = 0.12 + np.abs(4.0 * (t - 0.5))
    # A ball that slows to a stop at 0.4 m and rises again: a parabola with its vertex at 1.5 s.
    turn = 0.4 + 2.0 * (t - 1.5) ** 2
    far = np.full(90, 0.5)
    assert len(metrics.midair_reversals(bounce, far, FPS, 0.12, 0.15)) == 0
    hits = metrics.midair_reversals(turn, far, FPS, 0.12, 0.15)
    assert hits.tolist() == [45]
    assert len(metrics.midair_reversals(turn, np.full(90, 0.05), FPS, 0.12, 0.15)) == 0  # a hand is there
    tops = metrics.turning_points(-turn, FPS, lowest=False)
    assert tops.tolist() == [45]


def _direction(elevation_deg: float, splay_deg: float, side: int) -> np.ndarray:
    """A unit upper arm `elevation_deg` above horizontal, `splay_deg` out to its side (root frame)."""
    e, a = math.radians(elevation_deg), math.radians(splay_deg)
    return np.array([math.cos(e) * math.cos(a), side * math.cos(e) * math.sin(a), math.sin(e)])


def test_arm_angles_of_known_directions():
    arms = np.stack([_direction(10.0, 80.0, 1), _direction(-20.0, 30.0, -1)])[None]
    assert metrics.arm_elevations(arms)[0] == pytest.approx([10.0, 20.0])
    assert metrics.arm_splays(arms)[0] == pytest.approx([80.0, 30.0])
    across = np.stack([_direction(0.0, 30.0, -1), _direction(0.0, 30.0, 1)])[None]  # each arm across the chest
    assert metrics.arm_splays(across)[0] == pytest.approx([-30.0, -30.0])
    # From the T-pose direction (level, straight out): the left arm 10 up and 10 short of sideways
    # is arccos(cos 10 * cos 10) away; the right arm 20 down and 60 short, farther: the frame's value.
    assert metrics.tpose_deviation(arms)[0] == pytest.approx(math.degrees(math.acos(
        math.cos(math.radians(20.0)) * math.cos(math.radians(60.0)))))
    tpose = np.array([[[0.0, 2.0, 0.0], [0.0, -0.5, 0.0]]])
    assert metrics.tpose_deviation(tpose) == pytest.approx([0.0], abs=1e-6)


def test_tpose_needs_both_arms_level_out_to_the_sides_for_the_minimum_time():
    frames = 60
    arms = np.zeros((frames, 2, 3))
    arms[:] = [0.0, 0.0, -1.0]  # hanging down
    sideways = np.stack([_direction(10.0, 85.0, 1), _direction(-10.0, 85.0, -1)])
    held = int(math.ceil(metrics.TPOSE_MIN_S * FPS))
    arms[5:5 + held] = sideways  # exactly the minimum: flagged
    arms[30:30 + held - 1] = sideways  # one frame short: not
    mask = metrics.tpose_frames(arms, FPS)
    assert np.flatnonzero(mask).tolist() == list(range(5, 5 + held))
    # Both upper arms level but in front (a shot's set point or follow-through) or behind: not.
    for splay in (10.0, 40.0, 140.0, 170.0):
        level = np.zeros((frames, 2, 3))
        level[:] = np.stack([_direction(0.0, splay, 1), _direction(0.0, splay, -1)])
        assert not metrics.tpose_frames(level, FPS).any(), splay
    level[:] = np.stack([_direction(0.0, 50.0, 1), _direction(0.0, 130.0, -1)])
    assert metrics.tpose_frames(level, FPS).all()
    # One arm out to the side, the other hanging: not.
    one = arms.copy()
    one[:, 1] = [0.0, 0.0, -1.0]
    assert not metrics.tpose_frames(one, FPS).any()
    # Raised 30 degrees (beyond TPOSE_ARM_DEG) breaks it.
    raised = arms.copy()
    raised[10, 0] = _direction(30.0, 85.0, 1)
    assert not metrics.tpose_frames(raised, FPS)[5:5 + held].any()


def test_bend_and_tilt_angles_of_known_chains():
    a, b = np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 0.5]])
    assert metrics.bend_angles(a, b, np.array([[0.0, 0.0, 0.0]])) == pytest.approx([0.0], abs=1e-6)
    assert metrics.bend_angles(a, b, np.array([[0.5, 0.0, 0.5]])) == pytest.approx([90.0])
    assert metrics.bend_angles(a, b, np.array([[0.0, 0.5, 0.5 - 0.5 * math.sqrt(3)]])) == pytest.approx([30.0])
    assert metrics.tilt_from_vertical(b, np.array([[0.5, 0.0, 1.0]])) == pytest.approx([45.0])
    assert metrics.tilt_from_vertical(b, a) == pytest.approx([0.0], abs=1e-6)


def test_crouch_collapse_from_low_hips_or_a_long_stooped_crouch():
    frames = 150
    upright, knees_straight = np.full(frames, 10.0), np.full((frames, 2), 20.0)
    hips = np.ones(frames)
    hips[[2, 3]] = [0.55, 0.5]
    low = metrics.crouch_collapse(hips, 1.0, upright, knees_straight, FPS)
    assert np.flatnonzero(low).tolist() == [2, 3]
    asked = np.zeros(frames, dtype=bool)
    asked[2] = True
    assert np.flatnonzero(metrics.crouch_collapse(hips, 1.0, upright, knees_straight, FPS, asked)).tolist() == [3]
    # A stooped crouch (trunk 50 degrees, both knees 60) held 2.5 s flags; held 1.5 s it does not.
    tilt, knees = upright.copy(), knees_straight.copy()
    tilt[0:75], knees[0:75] = 50.0, 60.0
    tilt[100:145], knees[100:145] = 50.0, 60.0
    mask = metrics.crouch_collapse(np.ones(frames), 1.0, tilt, knees, FPS)
    assert np.flatnonzero(mask).tolist() == list(range(75))
    knees[0:75, 1] = 30.0  # one knee straighter than STOOP_KNEE_DEG: not stooped
    assert not metrics.crouch_collapse(np.ones(frames), 1.0, tilt, knees, FPS).any()


def test_shot_form():
    frames = 31
    palms = np.full((frames, 2), 1.2)
    palms[25:28] = 1.8
    head = np.full(frames, 1.6)
    hips_z = np.full(frames, 0.95)
    hips_z[10:20] = 0.85
    form = metrics.shot_form(palms, head, hips_z, release=30, fps=FPS)
    assert form["hands_above_head_m"] == pytest.approx(0.2)
    assert form["knee_dip_m"] == pytest.approx(0.1)


def test_a_knee_dip_that_began_before_the_last_second_is_measured_peak_to_trough():
    # 60 frames to the release (2 s): the hips sink from 1.00 m 1.3 s before it to 0.93 m 0.6 s
    # before it, then rise into the jump; a walk's 2 cm bob before that is no part of the dip.
    t = np.arange(61) / FPS
    hips_z = np.interp(t, [0.0, 0.3, 0.5, 0.7, 1.4, 2.0], [0.98, 1.00, 0.99, 1.00, 0.93, 1.10])
    palms, head = np.full((61, 2), 1.5), np.full(61, 1.4)
    form = metrics.shot_form(palms, head, hips_z, release=60, fps=FPS)
    assert form["knee_dip_m"] == pytest.approx(0.07)
    # measured from where the hips were a second before the release (0.97 m), it would be 4 cm
    assert hips_z[30] - hips_z.min() == pytest.approx(0.04)


def test_step_response_of_a_first_order_lag_has_the_known_time_to_90_percent():
    tau, target = 0.2, 1.2
    frames = 150
    t = np.arange(frames) / FPS
    step = 30  # the command steps from 0 to 1.2 m/s along x at 1 s
    commanded = np.zeros((frames, 2))
    commanded[step:, 0] = target
    realised = np.zeros((frames, 2))
    realised[step:, 0] = target * (1.0 - np.exp(-(t[step:] - t[step]) / tau))
    responses = metrics.step_responses(commanded, realised, FPS)
    assert len(responses) == 1
    # 90 % at tau ln 10 = 0.46 s after the step, seen on the first frame at or past it.
    expected = math.ceil(tau * math.log(10.0) * FPS) / FPS
    # The command is at 90 % on the step's first frame (index step), measured from the frame before.
    assert responses[0]["t90"] == pytest.approx(expected, abs=1e-9)


def test_start_rises_of_a_linear_ramp_and_a_first_order_lag():
    """A ramp from standing to 1.5 m/s over 1 s: 10 % to 90 % of it is 0.8 s; a first-order lag
    (tau 0.3 s): tau ln 9 = 0.66 s, seen on whole frames. A shuffle that never gets to walking
    speed and a track that never stands are no starts."""
    still = np.zeros(30)
    ramp = np.r_[still, np.linspace(0.0, 1.5, 31)[1:], np.full(30, 1.5)]
    assert metrics.start_rises(ramp, FPS) == [pytest.approx(0.8, abs=1e-9)]
    t = np.arange(90) / FPS
    lag = np.r_[still, 1.4 * (1.0 - np.exp(-t / 0.3))]
    expected = (math.ceil(0.3 * math.log(10) * FPS) - math.ceil(0.3 * math.log(10 / 9) * FPS)) / FPS
    assert metrics.start_rises(lag, FPS) == [pytest.approx(expected, abs=1e-9)]
    assert abs(expected - 0.3 * math.log(9)) < 1.5 / FPS
    twice = np.r_[ramp, still, ramp]
    assert len(metrics.start_rises(twice, FPS)) == 2
    assert metrics.start_rises(np.r_[still, np.full(60, 0.5)], FPS) == []
    assert metrics.start_rises(np.full(90, 1.2), FPS) == []


def test_smooth_velocity_and_rmse():
    t = np.arange(60) / FPS
    track = np.stack([0.8 * t, -0.3 * t], axis=-1)
    assert metrics.smooth_velocity(track, FPS) == pytest.approx(np.tile([0.8, -0.3], (60, 1)))
    assert metrics.rmse(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(math.sqrt(12.5))
    assert metrics.wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_pose_diversity_is_the_spread_about_the_root_not_where_the_seeds_went():
    """Two seeds with the same body, one walked elsewhere and turned: world diversity is their
    distance apart, pose diversity 0; the same place with one arm 0.3 m off: 0.3 / 3 joints."""
    from types import SimpleNamespace

    from addon.core.evaluation.harness import Run, group_measures
    from addon.core.motion_features import RootFrames

    frames = 12
    body = np.array([[0.0, 0.0, 1.0], [0.2, 0.1, 1.4], [0.0, -0.2, 0.5]])  # (3 joints, in the root frame)
    walk = np.stack([np.linspace(0, 1, frames), np.zeros(frames), np.zeros(frames)], axis=-1)

    def motion(yaw, offset, pose):
        c, s = math.cos(yaw), math.sin(yaw)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        root = walk @ turn.T + offset
        positions = root[:, None] + (pose @ turn.T)[None]
        facing = np.tile([c, s], (frames, 1))
        return SimpleNamespace(positions=positions, frames=frames, root=RootFrames(position=root, facing=facing))

    def measures(a, b):
        runs = [Run("p", "s", k, {}, m, None, None, None) for k, m in enumerate((a, b))]
        return group_measures(runs)[("p", "s")]

    row = measures(motion(0.0, 0.0, body), motion(1.0, np.array([3.0, 4.0, 0.0]), body))
    assert row["diversity_cm"] > 100
    assert row["pose_diversity_cm"] == pytest.approx(0.0, abs=1e-9)
    arm = body.copy()
    arm[1, 2] += 0.3
    row = measures(motion(0.0, 0.0, body), motion(0.0, 0.0, arm))
    assert row["pose_diversity_cm"] == pytest.approx(100 * 0.3 / 3)
    assert row["diversity_cm"] == pytest.approx(100 * 0.3 / 3)


def test_seed_diversity_and_nearest_distances():
    a = np.zeros((10, 3, 3))
    b = a + np.array([0.3, 0.4, 0.0])  # every joint 0.5 m away
    assert metrics.seed_diversity([a, b]) == pytest.approx(0.5)
    assert metrics.seed_diversity([a, b, a]) == pytest.approx((0.5 + 0.0 + 0.5) / 3)
    rng = np.random.default_rng(0)
    query, reference = rng.normal(size=(50, 6)), rng.normal(size=(80, 6))
    brute = np.linalg.norm(query[:, None] - reference[None], axis=-1).min(axis=1)
    assert metrics.nearest_distances(query, reference, chunk=7) == pytest.approx(brute, abs=1e-9)


def test_no_cmu_clip_is_t_pose_like_or_crouch_collapsed(cmu, tmp_path):
    """The checks are calibrated beyond the mocap: every CMU clip, read and measured as synthesis
    is, passes both (docs/evaluation.md gives its margins)."""
    clips = sorted(copy_clips(cmu, tmp_path / "cmu").glob("*.bvh"))
    assert len(clips) >= 16
    for path in clips:
        measures = posture_measures(motion_from_analysis(analyze_clip(load_clip(path, use_sidecar=False))))
        assert measures["tpose_pct"] == 0, path.stem
        assert measures["crouch_pct"] == 0, path.stem
        assert measures["stooped_s"] <= metrics.STOOP_MAX_S, path.stem


def test_contact_gaps_are_the_palm_to_surface_distances_at_each_catch_and_push():
    frames, radius = 10, 0.12
    ball = np.zeros((frames, 3))
    ball[:, 0] = np.arange(frames) * 0.1  # rolls along x, 0.1 m a frame
    palms = np.zeros((frames, 2, 3))
    palms[:, 0] = ball + [0.0, 0.0, 0.2]  # the left palm 0.2 m above the ball's centre: 8 cm off its surface
    palms[:, 1] = ball + [0.0, 0.05, 0.0]  # the right palm inside it (clipped at 0)
    contact = np.zeros((frames, 2), dtype=bool)
    contact[2:5, 0] = True  # caught at 2, pushed at 4
    contact[6:, 1] = True  # caught at 6, still held at the end: no push
    palms[2, 0, 2] += 0.05  # 13 cm off at the catch
    ball[4] = np.nan  # the ball unknown at the left push: that event is not measured
    gaps = metrics.contact_gaps(palms, ball, contact, radius)
    assert gaps == pytest.approx([0.13, 0.0])
    assert len(metrics.contact_gaps(palms, ball, np.zeros((frames, 2), dtype=bool), radius)) == 0


def test_the_paired_bootstrap_interval_matches_scipy_and_the_normal_approximation():
    from scipy import stats

    rng = np.random.default_rng(5)
    a = rng.normal(2.0, 1.0, 400)
    b = a + rng.normal(0.3, 1.0, 400)  # b is a plus a shift of 0.3 with noise of sd 1
    out = metrics.paired_difference(a, b)
    d = b - a
    assert out["mean"] == pytest.approx(d.mean())
    ref = stats.bootstrap((d,), np.mean, n_resamples=10000, method="percentile", confidence_level=0.95,
                          random_state=1).confidence_interval
    assert out["low"] == pytest.approx(ref.low, abs=0.01) and out["high"] == pytest.approx(ref.high, abs=0.01)
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))  # the normal approximation: +-0.098 here
    assert out["low"] == pytest.approx(d.mean() - half, abs=0.01)
    assert out["high"] == pytest.approx(d.mean() + half, abs=0.01)
    assert out["low"] > 0  # the shift is more than the spread
    assert out["lower"] + out["higher"] == 400 and out["higher"] == int((d > 0).sum())
    # Non-finite pairs are left out; identical values differ by nothing.
    a[:10] = np.nan
    assert metrics.paired_difference(a, b)["runs"] == 390
    same = metrics.paired_difference(b, b)
    assert same["mean"] == same["low"] == same["high"] == 0.0 and same["lower"] == same["higher"] == 0
