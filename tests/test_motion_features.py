"""Ball velocity features next to a gap of the ball track: differences inside the known runs only."""
import numpy as np

from addon.core.motion_features import RootFrames, ball_features, dribble_pivot, known_gradient

FPS = 30.0


def _track(frames=40):
    """A ball moving at a constant (0.6, -0.3, 2.0) m/s from (0.3, 0.2, 0.4) m, near a still root."""
    t = np.arange(frames) / FPS
    return np.array([0.3, 0.2, 0.4]) + t[:, None] * np.array([0.6, -0.3, 2.0])


def test_known_gradient_matches_numpy_inside_runs_and_is_one_sided_at_their_ends():
    rng = np.random.default_rng(3)
    values = rng.normal(size=(30, 3)).cumsum(axis=0)
    known = np.ones(30, dtype=bool)
    known[[10, 11, 12, 20, 22]] = False  # runs 0-9, 13-19, 21 (alone), 23-29
    got = known_gradient(values, known)
    for lo, hi in ((0, 10), (13, 20), (23, 30)):
        np.testing.assert_allclose(got[lo:hi], np.gradient(values[lo:hi], axis=0))
    np.testing.assert_allclose(got[9], values[9] - values[8])  # the run's end: one-sided
    np.testing.assert_allclose(got[13], values[14] - values[13])
    assert not got[[10, 11, 12, 20, 21, 22]].any()  # unknown, and known alone: no velocity
    np.testing.assert_allclose(known_gradient(values, np.ones(30, bool)), np.gradient(values, axis=0))


def test_ball_velocity_beside_a_gap_is_the_balls_own():
    """Every known frame of a constant-velocity ball, including the two beside the gap, has that
    velocity (differencing against the gap's placeholder gave 10-35 m/s there in the CMU clips)."""
    ball = _track()
    ball[15:22] = np.nan
    frames = len(ball)
    root = RootFrames(position=np.zeros((frames, 3)), facing=np.tile([1.0, 0.0], (frames, 1)))
    now = np.arange(frames)
    rows = ball_features(root, ball, FPS, now[:, None], now)[:, 0]  # (F, 7): w, w * position, w * velocity
    known = np.isfinite(ball).all(axis=1)
    w = rows[:, 0]
    assert (w[known] > 0).all() and not w[~known].any()
    np.testing.assert_allclose(rows[known, 4:7] / w[known, None], np.tile([0.6, -0.3, 2.0], (known.sum(), 1)),
                               atol=1e-9)


def test_dribble_pivot_height_rate_beside_a_gap_stays_the_balls():
    ball = _track()
    ball[15:22] = np.nan
    frames = len(ball)
    root = RootFrames(position=np.zeros((frames, 3)), facing=np.tile([1.0, 0.0], (frames, 1)))
    _, momentum = dribble_pivot(root, ball, lambda p: np.zeros(p.shape[:-1]), FPS, smooth_s=0.0)
    known = np.isfinite(ball).all(axis=1)
    np.testing.assert_allclose(momentum[known, 2], 2.0, atol=1e-9)  # |vertical speed| 2 m/s
    assert not momentum[~known, 2].any()
