"""Ball reconstruction on analytic hands and on real tracked-ball mocap (../shared/data/ballplay).

The analytic cases have known answers (palm normal, held-ball centre, two-hand sphere); the ballplay
rows guard what benchmarks/bench_ball.py measured (docs/ball.md), not the issue's targets where they
are not met yet."""
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core.ballsolve import BallSettings, _Solver, solve_ball
from addon.core.contacts import (HELD_ALONG_KNUCKLES, HELD_TOWARD_THUMB, PAD_THICKNESS_M, body_points_from_positions,
                                 palm_frames)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_ball  # noqa: E402

R = BallSettings().radius


def test_palm_normal_and_held_centre_of_a_flat_right_hand():
    """Right hand palm down, fingers along +x: index base at +y (thumb side), pinky at -y."""
    wrist = np.array([[0.0, 0.0, 1.0]])
    index, pinky = wrist + [0.09, 0.03, 0.0], wrist + [0.09, -0.03, 0.0]
    palm, normal = palm_frames(wrist, index, pinky, left=False, ball_radius=R)
    np.testing.assert_allclose(normal, [[0, 0, -1]], atol=1e-12)
    centre = palm + R * normal
    expected = wrist + [0.09 * HELD_ALONG_KNUCKLES, 0.09 * HELD_TOWARD_THUMB, -(R + PAD_THICKNESS_M)]
    np.testing.assert_allclose(centre, expected, atol=1e-12)
    # the mirrored left hand: index at -y; its normal points down too
    _, left_normal = palm_frames(wrist * [1, -1, 1], index * [1, -1, 1], pinky * [1, -1, 1], left=True, ball_radius=R)
    np.testing.assert_allclose(left_normal, [[0, 0, -1]], atol=1e-12)


def _two_hands(apart: float, frames=60):
    """Positions of a tiny skeleton: palms facing each other across x, the ball between them."""
    names = ["Pelvis", "L_Toe", "R_Toe", "L_Wrist", "L_Index1", "L_Pinky1", "R_Wrist", "R_Index1", "R_Pinky1"]
    parents = [-1, 0, 0, 0, 3, 3, 0, 6, 6]
    P = np.zeros((frames, len(names), 3))
    P[:, 0] = [0, 0, 1.0]
    P[:, 1] = [0, 0.1, 0.0]
    P[:, 2] = [0, -0.1, 0.0]
    half = apart / 2
    # right hand at -x, palm facing +x (normal +x): fingers up (+z), index toward +y
    P[:, 6] = [-half, 0, 1.0]
    P[:, 7] = [-half, 0.03, 1.09]
    P[:, 8] = [-half, -0.03, 1.09]
    # left hand at +x, palm facing -x, mirrored
    P[:, 3] = [half, 0, 1.0]
    P[:, 4] = [half, 0.03, 1.09]
    P[:, 5] = [half, -0.03, 1.09]
    return P, names, parents


def test_two_hand_hold_is_a_sphere_test():
    """Palms 2 (radius + pads) apart touch one sphere: a hold whose centre is midway; far apart: none."""
    P, names, parents = _two_hands(2 * (R + PAD_THICKNESS_M))
    points = body_points_from_positions(P, names, parents, 60.0)
    sv = _Solver(points, 60.0, BallSettings())
    assert sv.holds() == [[0, 59]]
    centre = sv.hold_ball(np.arange(60))
    np.testing.assert_allclose(centre[:, 0], 0.0, atol=1e-9)
    gaps = np.linalg.norm(points.palms - centre[:, None], axis=-1) - R
    assert np.abs(gaps).max() < 1e-6  # the sphere touches both palms
    P, names, parents = _two_hands(0.6)
    assert _Solver(body_points_from_positions(P, names, parents, 60.0), 60.0, BallSettings()).holds() == []


def test_palms_passing_a_ball_between_them_hold_nothing():
    """A rigid ball keeps two holding palms a constant distance apart. Palms that sweep through the
    sphere test at 0.9 m/s (a crossover's low bounce) are no hold; the same sweep at 0.18 m/s is."""
    from addon.core.ballsolve import HOLD_SPAN_RATE_MAX
    for sweep_frames, is_hold in ((12, False), (60, True)):
        span = np.full(120, 0.6)
        span[30:30 + sweep_frames] = np.linspace(0.32, 0.14, sweep_frames)
        P, names, parents = _two_hands(0.6, frames=120)
        P[:, 3:6, 0] = (span / 2)[:, None]
        P[:, 6:9, 0] = (-span / 2)[:, None]
        points = body_points_from_positions(P, names, parents, 60.0)
        rate = 0.18 / (sweep_frames / 60.0)
        assert (rate > HOLD_SPAN_RATE_MAX) != is_hold
        holds = _Solver(points, 60.0, BallSettings()).holds()
        assert bool(holds) == is_hold, (sweep_frames, holds)


@pytest.fixture(scope="module")
def results():
    return [bench_ball.evaluate(c) for c in bench_ball.ballplay_clips()]


def test_every_ballplay_clip_is_solved_somewhere_and_none_refused(results):
    assert len(results) == 51
    assert all(r.refused is None for r in results)
    summary = bench_ball.summarise(results)
    assert summary.recall >= 0.92 and summary.precision >= 0.84  # measured 0.93 / 0.87 (before: 0.24 / 0.70)
    assert summary.catches[0] >= 23  # measured 24 of 58 (before the grip rules 17, first pass 7)


def test_dribbling_ball_error_and_bounces(results):
    s = bench_ball.summarise([r for r in results if r.group == "dribble"])
    # measured 0.080 / 0.165 (before rigid holds, the carrying hand's pushes, late final catches: 0.093 / 0.281)
    assert s.median <= 0.085 and s.p90 <= 0.20
    assert s.recall >= 0.90 and s.precision >= 0.90  # measured 0.93 / 0.96 (before 0.86 / 0.95)
    found, real, matched = s.bounces
    assert matched == real == 17 and s.bounce_ms <= 20  # measured 17 of 17, 9 ms (before 14)


def test_dribble_releases_roll_off_the_fingertips(results):
    """Releases matched within +-2 frames: the ball leaves a finger's length past the push's speed peak
    (at the peak itself they came a median 4 frames early)."""
    s = bench_ball.summarise([r for r in results if r.group in ("dribble", "layup", "shot")])
    assert s.recall >= 0.88 and s.releases[0] >= 14  # measured 0.89, 14 of 21 (before throws: 0.84, 13)


def test_pick_ups_and_catches_hold_the_ball(results):
    for group in ("pick", "catch", "rebound"):
        s = bench_ball.summarise([r for r in results if r.group == group])
        assert s.recall >= 0.8 and s.median <= 0.05, group  # before: recall 0.07-0.23, median 0.56-1.32 m


def test_no_catch_is_made_in_the_last_frames_of_a_clip():
    """A catch needs the hand to keep the ball a while (CONTACT_MIN_S) inside the clip: run_3 ends
    9 frames after the last bounce with the ball still in the air (the source flag agrees)."""
    from addon.core.ballsolve import CONTACT_MIN_S
    for clip in bench_ball.ballplay_clips(["run", "lrun", "back", "lleg", "turnhook"]):
        sol = solve_ball(bench_ball.points_of(clip), clip.fps)
        last = len(clip.ball) - max(int(CONTACT_MIN_S * clip.fps), 1)
        assert all(f < last for f, kind, _ in sol.events if kind == "catch"), clip.name
    clip = bench_ball.ballplay_clips(["run__013_018pickle_run_3"])[0]
    sol = solve_ball(bench_ball.points_of(clip), clip.fps)
    assert sol.holder[-1] == -1 and not clip.contact[-1]


def test_the_last_dribble_is_caught_when_the_free_bounce_passes_the_hand():
    """run2_3: the palm's release speed sends the free bounce 0.24 m past the hand that catches it
    (source flag onset at frame 70); the catch is solved like a mid-clip one (before: free bounces
    to the clip's end, 0.3-0.45 m off)."""
    clip = bench_ball.ballplay_clips(["run__013_018pickle_run2_3"])[0]
    sol = solve_ball(bench_ball.points_of(clip), clip.fps)
    onsets, _ = bench_ball.edges(clip.contact)
    catches = [f for f, kind, _ in sol.events if kind == "catch"]
    assert abs(catches[-1] - onsets[-1]) <= 4
    tail = np.arange(catches[-1], len(clip.ball))
    assert np.linalg.norm(sol.positions[tail] - clip.ball[tail], axis=1).max() < 0.15


def test_a_clip_starting_with_the_ball_in_the_air_is_not_forced_into_the_hand():
    clip = bench_ball.ballplay_clips(["catch__003_008pickle_catch_012"])[0]
    sol = solve_ball(bench_ball.points_of(clip), clip.fps)
    assert sol.unsolved and sol.unsolved[0][0] == 0  # before the catch: unknown, reported
    catch = sol.unsolved[0][1] + 1
    assert not clip.contact[:max(catch - 2, 0)].any()


def test_a_free_bounce_keeps_restitution_vertically_and_grip_horizontally():
    """Dropped from 1 m moving 2 m/s along x: before the bounce 2 m/s, after it 0.6 x 2 m/s; the
    vertical speed leaves the floor at 0.85 times its impact speed (analytic free fall)."""
    P, names, parents = _two_hands(0.6, frames=120)
    points = body_points_from_positions(P, names, parents, 60.0)
    sv = _Solver(points, 60.0, BallSettings())
    start = np.array([0.0, 0.0, 1.0 + R + points.floor_at(np.zeros(2))])
    sv.write_free_flight(0, start, np.array([2.0, 0.0, 0.0]), 119)
    t_hit = np.sqrt(2 * 1.0 / 9.81)
    hit = int(t_hit * 60)
    vx = np.diff(sv.pos[1:, 0]) * 60
    np.testing.assert_allclose(vx[:hit - 2], 2.0, atol=1e-9)
    np.testing.assert_allclose(vx[hit + 2:hit + 20], 2.0 * BallSettings().bounce_grip, atol=1e-9)
    up = sv.pos[hit + 2:hit + 4, 2]
    v_up = (up[1] - up[0]) * 60 + 9.81 * (hit + 2.5 - t_hit * 60) / 60  # back to the bounce instant
    assert abs(v_up - 0.85 * 9.81 * t_hit) < 0.02


@pytest.mark.parametrize("name", ["shot_style1", "layup"])
def test_a_throw_leaves_at_the_fingertips_flick_and_its_flight_is_reported_unsolved(name):
    """The release is found within 4 frames (60 fps) of the source flag's last end; the flight is known only
    THROW_KNOWN_S past it (the hands cannot tell how fast it left), then unsolved with a note; the
    layup's gather (a one-hand carry after the catch) is no dribble."""
    from addon.core.ballsolve import THROW_KNOWN_S
    clip = bench_ball.ballplay_clips([name])[0]
    sol = solve_ball(bench_ball.points_of(clip), clip.fps)
    shots = [f for f, kind, _ in sol.events if kind == "shot"]
    assert len(shots) == 1
    _, ends = bench_ball.edges(clip.contact)
    assert abs(shots[0] - ends[-1]) <= 4  # measured: shot 1 frame, layup 4 frames late
    known = shots[0] + int(THROW_KNOWN_S * clip.fps)
    assert sol.holder[shots[0] + 1:known + 1].tolist() == [-1] * (known - shots[0])
    assert (sol.holder[known + 1:] == -2).all() and any("shot's flight is unknown" in n for n in sol.notes)
    releases = [f for f, kind, _ in sol.events if kind == "release"]
    assert all(f < shots[0] - 30 for f in releases)  # dribbles before the gather only


def test_a_resting_ball_is_in_no_hand_until_the_grip_lifts_it():
    """Pick-up: the ball rests until the palms stop going down on it (the lowest point of the held
    ball before it rises); reaching hands do not have it yet, so no hand contact there."""
    clip = bench_ball.ballplay_clips(["pick_40__001_007pickle_pick_000"])[0]
    points = bench_ball.points_of(clip)
    sol = solve_ball(points, clip.fps)
    lift = next(f for f, kind, _ in sol.events if kind == "pick")
    assert sol.resting[:lift].all() and not sol.resting[lift:].any()
    onset = int(np.argmax(clip.contact))
    assert abs(lift - onset) <= 4  # measured 2 frames before the source flag (was 10 before the grip rule)
    r = bench_ball.evaluate(clip)
    assert r.catches == (1, 1)
