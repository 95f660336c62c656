"""Ball reconstruction on CMU clips: ballistic flights, hand contact, floor, unsolved ranges."""
import numpy as np
import pytest

from addon.core.ballsolve import FINGER_REACH_M, BallSettings, solve_ball
from addon.core.contacts import body_points
from addon.core.library import load_clip

DRIBBLE_CLIPS = ["06_02", "06_06", "06_08", "06_12", "06_14", "06_15"]


@pytest.fixture(scope="module")
def solved(cmu):
    out = {}
    for name in DRIBBLE_CLIPS + ["06_01"]:
        clip = load_clip(cmu / f"{name}.bvh")
        points = body_points(clip)
        out[name] = (clip, points, solve_ball(points, clip.fps))
    return out


def flight_segments(sol, fps):
    """Frame ranges between bounces of every flight (each must be one gravity parabola)."""
    for release, end, *bounces in sol.flights:
        cuts = [release + 1] + [int(np.ceil(b)) for b in bounces] + [end]
        for lo, hi in zip(cuts, cuts[1:]):
            # A bounce frame may hold the floor-clamped value; keep strictly inside each arc.
            frames = np.arange(lo + 1, hi - 1)
            if len(frames) >= 4:
                yield frames


@pytest.mark.parametrize("name", DRIBBLE_CLIPS)
def test_flights_are_gravity_parabolas(solved, name):
    clip, points, sol = solved[name]
    g = BallSettings().gravity
    assert sol.flights, "no flight found"
    worst = 0.0
    for frames in flight_segments(sol, clip.fps):
        t = frames / clip.fps
        z = sol.positions[frames, 2] + 0.5 * g * t ** 2  # remove gravity: must be linear in t
        coef = np.polyfit(t, z, 1)
        worst = max(worst, np.abs(np.polyval(coef, t) - z).max())
        for axis in (0, 1):  # horizontal motion: constant velocity
            c = np.polyfit(t, sol.positions[frames, axis], 1)
            worst = max(worst, np.abs(np.polyval(c, t) - sol.positions[frames, axis]).max())
    assert worst < 0.01, f"ballistic residual {worst * 100:.2f} cm"


@pytest.mark.parametrize("name", DRIBBLE_CLIPS)
def test_ball_touches_the_hand_at_contact_and_stays_above_floor(solved, name):
    clip, points, sol = solved[name]
    r = BallSettings().radius
    gap = np.linalg.norm(points.palms - sol.positions[:, None], axis=-1) - r  # (F, 2)
    one = sol.holder >= 0
    held_by = np.where(sol.holder == 2, np.minimum(gap[:, 0], gap[:, 1]), gap[np.arange(clip.frames),
                                                                                 np.clip(sol.holder, 0, 1)])
    assert one.sum() > 0.2 * clip.frames
    # Past a push's speed peak the ball rolls off the fingertips: up to a finger's length from the palm,
    # only in the frames just before its release.
    rolling = np.zeros(clip.frames, dtype=bool)
    for frame, kind, _ in sol.events:
        while kind == "release" and frame > 0 and sol.holder[frame] >= 0 and held_by[frame] >= 0.02:
            rolling[frame] = True
            frame -= 1
    assert np.abs(held_by[one & ~rolling]).max() < 0.02
    assert held_by[rolling].max(initial=0.0) <= FINGER_REACH_M + 1e-9
    assert rolling.sum() <= 0.1 * clip.fps * sum(kind == "release" for _, kind, _ in sol.events)
    for _, kind, _ in sol.events:
        assert kind in ("catch", "release", "hold", "shot", "pick", "carry")
    known = ~np.isnan(sol.positions[:, 2])
    assert (points.height(sol.positions[known]) >= r - 1e-9).all()


def test_dribbles_on_06_02_match_the_hand_strokes(solved):
    clip, points, sol = solved["06_02"]
    releases = [f for f, kind, hand in sol.events if kind == "release"]
    assert len(releases) == 5 and all(hand == "right" for _, kind, hand in sol.events if kind == "release")
    assert sol.unsolved == []
    bounces = [b for _, _, *bs in sol.flights for b in bs]
    assert len(bounces) >= 5


def test_shot_on_06_14_leaves_with_the_hands_velocity(solved):
    """The flight starts from the hands' own release velocity (no rim target) and is reported
    unsolved once it would meet a rim the clip does not show."""
    clip, points, sol = solved["06_14"]
    shots = [f for f, kind, _ in sol.events if kind == "shot"]
    assert len(shots) == 1
    release = shots[0]
    lo = release - 6
    t = np.arange(lo, release + 1) / clip.fps
    hands = np.polyfit(t, sol.positions[lo:release + 1], 1)[0]  # the held ball's velocity at release
    flight = sol.positions[release + 1:release + 4]
    leaving = (flight[1] - flight[0]) * clip.fps
    g = BallSettings().gravity
    np.testing.assert_allclose(leaving[:2], hands[:2], atol=0.05)
    assert abs(leaving[2] - (hands[2] - g * 2.5 / clip.fps)) < 0.1
    assert sol.unsolved and sol.unsolved[-1][1] == clip.frames - 1
    assert any("rim" in n for n in sol.notes)


def test_walk_without_ball_is_reported_unsolved(solved):
    clip, _, sol = solved["06_01"]
    assert sol.unsolved == [[0, clip.frames - 1]]
    assert np.isnan(sol.positions).all() and sol.solved_fraction == 0.0
