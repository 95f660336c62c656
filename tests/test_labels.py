"""Action labels: automatic values on CMU clips, the segment edits, and the Table 1 statistics."""
import numpy as np
import pytest

from addon.core.ballsolve import solve_ball
from addon.core.contacts import ball_contacts, body_points
from addon.core.errors import CourtsideError
from addon.core.labels import (LABELS, Segment, auto_labels, clear_label, delete_segment, format_statistics,
                               label_statistics, merge_segments, parse_segments, segments_from_values, set_label,
                               split_segment, values_from_segments)
from addon.core.library import load_clip


def labels_for(cmu, name):
    clip = load_clip(cmu / f"{name}.bvh")
    points = body_points(clip)
    sol = solve_ball(points, clip.fps)
    ball = sol.positions if sol.solved_fraction > 0 else None
    if ball is None:
        hands = np.zeros((clip.frames, 2), dtype=bool)
    else:
        known = ~np.isnan(ball).any(axis=-1)
        hands = ball_contacts(points, np.where(known[:, None], ball, 1e6))[:, :2] & known[:, None]
    return clip, auto_labels(points.root, ball, hands, clip.fps, points.floor)


def share(values, label):
    return float(np.mean(values[:, LABELS.index(label)] > 0.5))


def test_forward_dribble_is_dribble_and_move(cmu):
    _, v = labels_for(cmu, "06_02")
    assert share(v, "dribble") > 0.6 and share(v, "move") > 0.5
    assert share(v, "shoot") == 0 and share(v, "hold") == 0
    np.testing.assert_allclose(v[:, 0] + v[:, 1], 1.0)  # stand and move are complementary


def test_dribble_then_shot(cmu):
    clip, v = labels_for(cmu, "06_14")
    shoot = np.flatnonzero(v[:, LABELS.index("shoot")] > 0.5)
    assert len(shoot) > 0.3 * clip.fps  # up to a second before the release
    hold = np.flatnonzero(v[:, LABELS.index("hold")] > 0.5)
    assert np.intersect1d(hold, shoot).size > 0.2 * clip.fps  # the gather before the release is both
    assert share(v, "dribble") > 0.1


def test_walk_has_no_ball_labels(cmu):
    _, v = labels_for(cmu, "06_01")
    assert share(v, "move") > 0.8 and v[:, 2:].sum() == 0


def test_segment_edits():
    segs = [Segment("dribble", 0, 99), Segment("move", 50, 150)]
    segs = set_label(segs, "dribble", 90, 120)  # extends the overlapping dribble segment
    assert Segment("dribble", 0, 120) in segs and len(segs) == 2
    i = segs.index(Segment("dribble", 0, 120))
    segs = split_segment(segs, i, 60)
    assert Segment("dribble", 0, 59) in segs and Segment("dribble", 60, 120) in segs
    with pytest.raises(CourtsideError, match="not inside"):
        split_segment(segs, 0, 0)
    a, b = segs.index(Segment("dribble", 0, 59)), segs.index(Segment("dribble", 60, 120))
    segs = merge_segments(segs, a, b)
    assert Segment("dribble", 0, 120) in segs
    segs = clear_label(segs, "move", 100, 120)
    assert Segment("move", 50, 99) in segs and Segment("move", 121, 150) in segs
    segs = delete_segment(segs, segs.index(Segment("move", 121, 150)))
    values = values_from_segments(segs, 151)
    assert values[:121, 2].all() and not values[121:, 2].any() and values[50:100, 1].all()
    assert segments_from_values(values) == sorted(segs, key=lambda s: (s.start, LABELS.index(s.label)))


@pytest.mark.parametrize("data,problem", [
    ({"label": "dribble"}, "needs label, start and end"),
    ([{"label": "dunk", "start": 0, "end": 1}], "unknown label 'dunk'"),
    ([{"label": "hold", "start": 5, "end": 2}], "outside the clip"),
    ([{"label": "hold", "start": 0, "end": 500}], "outside the clip"),
])
def test_bad_segments_are_clear_errors(data, problem):
    with pytest.raises(CourtsideError, match=problem):
        parse_segments(data if isinstance(data, list) else [data], frames=100)


def test_statistics_table():
    a = np.zeros((300, 5))
    a[:, 1] = 1
    a[:150, 2] = 1
    b = np.zeros((60, 5))
    b[:, 0] = 1
    rows = label_statistics([(a, 30.0), (b, 30.0)])
    assert rows[0] == {"label": "total", "minutes": pytest.approx(12 / 60), "share": 1.0}
    by = {r["label"]: r for r in rows}
    assert by["move"]["share"] == pytest.approx(10 / 12) and by["dribble"]["minutes"] == pytest.approx(5 / 60)
    assert by["stand"]["share"] == pytest.approx(2 / 12)
    text = format_statistics(rows)
    assert "Dribble" in text and "41.7%" in text


def test_a_one_hand_carry_is_a_hold_and_a_bounced_touch_a_dribble():
    """Analytic: 3 s at 60 fps, standing; the right hand carries the ball 0-0.5 s (no bounce within
    1 s), then dribbles: a touch at 1.7-1.9 s between bounces at 1.6 s and 2.1 s."""
    fps, frames = 60, 180
    root = np.zeros((frames, 3))
    root[:, 2] = 1.0
    ball = np.tile([0.3, 0.0, 0.9], (frames, 1))
    t = np.arange(frames) / fps
    for bounce in (1.6, 2.1):  # V-shaped dips to the floor at 6 m/s
        near = np.abs(t - bounce) < 0.13
        ball[near, 2] = np.minimum(ball[near, 2], 0.11 + 6.0 * np.abs(t[near] - bounce))
    hands = np.zeros((frames, 2), dtype=bool)
    hands[:30, 1] = True
    hands[102:114, 1] = True
    v = auto_labels(root, ball, hands, fps)
    hold, dribble = v[:, LABELS.index("hold")] > 0.5, v[:, LABELS.index("dribble")] > 0.5
    assert hold[:30].all() and not dribble[:30].any()
    assert dribble[102:114].all() and not hold[102:114].any()
