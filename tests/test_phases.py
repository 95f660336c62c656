"""Local motion phases: synthetic square waves with known phase, independent optimiser checks, CMU feet.

The phase convention being tested: a contact signal that is high for the first half of each
period, c(t) = 1 while frac(f0 t) < 0.5, has as fundamental (after local normalisation, which is
symmetric, and the zero-phase low-pass, which does not shift) the sine sin(2 pi frac(f0 t)); so the
fitted phase phi = (F t - S) mod 1 should equal the square wave's own phase frac(f0 t): the constant
offset between the two is 0, analytically. Sampling: sample j is in contact when the square wave's
phase at j + 1/2 frames is below 0.5 (the edges then lie between samples even when the period is
a whole number of frames; with edges on the samples the sampled runs would be centred half a
frame early), and the true phase of sample j is frac(f0 (j + 1/2) / fps).
"""
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from addon.core.errors import CourtsideError
from addon.core.library import load_clip
from addon.core.phases import (PhaseOptions, PhaseResult, evaluate, fit_continuity, fit_local_phases, fit_pass1,
                               min_frames, prepare)

REPO_ROOT = Path(__file__).resolve().parents[1]


def square_wave(f0, fps, seconds, jitter=0, seed=0):
    """(contacts, true phase, edge-interpolated phase): a duty-0.5 square wave whose edges are
    moved by random whole frames in [-jitter, jitter]; the true phase is the un-jittered one.

    The shifts come in shuffled blocks holding each value -jitter .. jitter once, so they average
    to zero over every 2 jitter + 1 edges: the jitter then moves edges at random without also moving
    the phase of the whole clip (free i.i.d. shifts would: by ~0.015 cycles at 30 fps, 2 frames)."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds * fps))
    period = fps / f0
    m = np.arange(int(2 * seconds * f0) + 4)
    edges = np.ceil(m * period / 2 - 0.5).astype(int)  # first sample of each new state
    if jitter:
        values = np.arange(-jitter, jitter + 1)
        blocks = -(-len(m) // len(values))
        edges = edges + np.concatenate([rng.permutation(values) for _ in range(blocks)])[:len(m)]
    c = np.zeros(n)
    for k in range(0, len(m) - 1, 2):
        c[max(edges[k], 0):max(edges[k + 1], 0)] = 1.0
    truth = np.mod(f0 * (np.arange(n) + 0.5) / fps, 1.0)
    # What the jittered edges alone say: phase m/2 at edge m (between samples), linear in between.
    from_edges = np.mod(np.interp(np.arange(n), edges - 0.5, m / 2.0), 1.0)
    return c, truth, from_edges


def circ(a, b):
    """Signed circular difference a - b in cycles, in [-0.5, 0.5)."""
    return (np.asarray(a) - np.asarray(b) + 0.5) % 1.0 - 0.5


def circ_mean(d):
    return np.angle(np.exp(2j * np.pi * np.asarray(d)).mean()) / (2 * np.pi)


@pytest.mark.parametrize("fps", [30.0, 120.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jittered_square_wave_1p7hz(fps, seed):
    """10 s of a 1.7 Hz square wave, edges jittered by up to 2 frames either way.

    (Over 20 seeds at 30 fps the median fitted frequency stays within 2 % on 17, within 2.4 % on all;
    the jitter moves a 17.6-frame period's edges by up to 11 %. The phase advance rate: 0.3 %.)"""
    c, truth, from_edges = square_wave(1.7, fps, 10.0, jitter=2, seed=seed)
    r = fit_local_phases(c, fps)
    core = slice(int(fps), len(c) - int(fps))  # frames away from the clip edges (1 s each side)
    freq = np.median(r.frequency[core, 0])
    assert abs(freq / 1.7 - 1) < 0.02, freq
    d = circ(r.phase[core, 0], truth[core])
    # The one constant offset (analytically 0, see the module docstring) is met, and the phase
    # advances exactly like the truth: no drift between the first and second half of the clip, and
    # the slope of the unwrapped phase is the true frequency.
    half = len(d) // 2
    assert abs(circ_mean(d)) < 0.01, circ_mean(d)
    for part in (d[:half], d[half:]):
        assert abs(circ_mean(part)) < 0.025, circ_mean(part)
    unwrapped = np.unwrap(2 * np.pi * r.phase[core, 0]) / (2 * np.pi)
    rate = np.polyfit(np.arange(len(unwrapped)) / fps, unwrapped, 1)[0]
    assert abs(rate / 1.7 - 1) < 0.005, rate
    # Per frame: within 0.02 cycles, except where the jitter itself moves the edges by more: at
    # 30 Hz, 2 frames are 0.11 cycles, and even the phase read off the jittered edges is off by
    # ~0.06 (median); the fit must then be no worse than that edge-based estimate.
    limit = max(0.02, np.median(np.abs(circ(from_edges[core], truth[core]))))
    assert np.median(np.abs(d)) < limit, (np.median(np.abs(d)), limit)
    if fps == 120.0:
        assert np.median(np.abs(d)) < 0.02 and np.percentile(np.abs(d), 95) < 0.04


@pytest.mark.parametrize("fps", [30.0, 120.0])
@pytest.mark.parametrize("f0,freq_tol", [(1.7, 0.02), (2.5, 0.02), (0.8, 0.05)])
def test_clean_square_wave_phase(fps, f0, freq_tol):
    """Without jitter the phase is right to 0.02 cycles on every frame away from the clip edges.

    0.8 Hz: the median frequency is 3-4 % high. A 0.8 Hz square wave keeps its 3rd harmonic through
    the 4 Hz low-pass and the +-0.5 s normalisation flattens it further, and a sine fitted over the
    method's one-period window (twice the contact run) to a square wave reads a higher frequency
    when the window is centred on a flat part. The phase itself stays exact.
    """
    c, truth, _ = square_wave(f0, fps, 10.0)
    r = fit_local_phases(c, fps)
    core = slice(int(fps), len(c) - int(fps))
    assert abs(np.median(r.frequency[core, 0]) / f0 - 1) < freq_tol
    d = np.abs(circ(r.phase[core, 0], truth[core]))
    assert d.max() < 0.02, d.max()


@pytest.mark.parametrize("f0", [0.8, 2.5])
def test_jittered_other_frequencies(f0):
    for fps in (30.0, 120.0):
        c, truth, from_edges = square_wave(f0, fps, 10.0, jitter=1, seed=7)
        r = fit_local_phases(c, fps)
        core = slice(int(fps), len(c) - int(fps))
        assert abs(np.median(r.frequency[core, 0]) / f0 - 1) < (0.05 if f0 < 1 else 0.02)
        d = circ(r.phase[core, 0], truth[core])
        assert abs(circ_mean(d)) < 0.02
        limit = max(0.02, np.median(np.abs(circ(from_edges[core], truth[core]))))
        assert np.median(np.abs(d)) < limit


def test_result_layout_and_ranges():
    fps = 30.0
    c1, _, _ = square_wave(1.7, fps, 6.0, jitter=1, seed=3)
    c2, _, _ = square_wave(1.1, fps, 6.0, jitter=1, seed=4)
    c = np.stack([c1, c2], axis=1)
    speeds = np.abs(np.random.default_rng(0).normal(1.0, 0.3, size=c.shape))
    r = fit_local_phases(c, fps, speeds=speeds, bone_names=["left_foot", "right_foot"])
    assert isinstance(r, PhaseResult) and r.bone_names == ["left_foot", "right_foot"] and r.notes == []
    frames = len(c)
    for name in ("phase", "amplitude", "frequency", "filtered", "window"):
        assert getattr(r, name).shape == (frames, 2), name
    assert r.vectors.shape == (frames, 2, 2) and r.fit_rmse.shape == (2,)
    assert np.all((r.phase >= 0) & (r.phase < 1)) and np.all(r.amplitude >= 0)
    np.testing.assert_allclose(r.vectors[..., 0], r.amplitude * np.sin(2 * np.pi * r.phase), atol=1e-12)
    np.testing.assert_allclose(r.vectors[..., 1], r.amplitude * np.cos(2 * np.pi * r.phase), atol=1e-12)
    p = r.params
    assert np.all((p.frequency >= 0.25 - 1e-12) & (p.frequency <= 4 + 1e-12))
    assert np.all((p.shift >= -0.5) & (p.shift <= 0.5))
    span = r.filtered.max(0) - r.filtered.min(0)
    assert np.all(p.amplitude <= span * (1 + 1e-9) + 1e-12) and np.all(p.amplitude >= 0)
    assert np.all((p.offset >= r.filtered.min(0) - 1e-12) & (p.offset <= r.filtered.max(0) + 1e-12))
    assert np.all(np.abs(r.filtered[np.abs(r.filtered) > 0]) >= 1e-3)  # small values were zeroed
    assert np.all(r.window >= 3) and np.all(r.fit_rmse > 0)
    # amplitude is linear in the speeds: twice the speed, twice the amplitude
    r2 = fit_local_phases(c, fps, speeds=2 * speeds)
    np.testing.assert_allclose(r2.amplitude, 2 * r.amplitude, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r2.phase, r.phase, atol=1e-12)


def test_constant_contacts_get_zero_phase_and_a_note():
    fps = 30.0
    c1, _, _ = square_wave(1.7, fps, 5.0, jitter=1)
    frames = len(c1)
    c = np.stack([np.ones(frames), c1, np.zeros(frames)], axis=1)
    r = fit_local_phases(c, fps, bone_names=["hand_l", "foot_l", "ball"])
    for b in (0, 2):
        assert np.all(r.phase[:, b] == 0) and np.all(r.amplitude[:, b] == 0) and np.all(r.vectors[:, b] == 0)
        assert np.all(r.filtered[:, b] == 0) and r.fit_rmse[b] == 0
    assert len(r.notes) == 2
    assert "hand_l" in r.notes[0] and "always in contact" in r.notes[0]
    assert "ball" in r.notes[1] and "never in contact" in r.notes[1]
    alone = fit_local_phases(c1, fps)  # the active bone is not affected by its constant neighbours
    np.testing.assert_allclose(r.phase[:, 1], alone.phase[:, 0], atol=1e-12)
    np.testing.assert_allclose(r.amplitude[:, 1], alone.amplitude[:, 0], atol=1e-12)
    every = fit_local_phases(np.zeros((40, 2)), fps)
    assert np.all(every.vectors == 0) and len(every.notes) == 2


def test_short_clips_are_refused_with_the_needed_length():
    assert min_frames(30.0) == 31 and min_frames(120.0) == 121
    c = np.tile([0, 0, 1, 1, 1, 0], 6)[:30].astype(float)
    with pytest.raises(CourtsideError, match="30 frames.*at least 31 frames"):
        fit_local_phases(c, 30.0, name="clip_a")
    c31 = np.tile([0, 0, 1, 1, 1, 0], 6)[:31].astype(float)
    r = fit_local_phases(c31, 30.0)
    assert r.phase.shape == (31, 1)
    with pytest.raises(CourtsideError, match="at least 121 frames"):
        fit_local_phases(np.tile([0.0, 1.0], 50), 120.0)
    with pytest.raises(CourtsideError, match="Nyquist"):
        fit_local_phases(np.tile([0.0, 1.0], 50), 8.0)


def test_nan_and_bad_shapes_are_refused():
    c, _, _ = square_wave(1.7, 30.0, 3.0)
    bad = np.stack([c, c], axis=1)
    bad[17, 1] = np.nan
    with pytest.raises(CourtsideError, match="right_foot.*frame 17"):
        fit_local_phases(bad, 30.0, bone_names=["left_foot", "right_foot"])
    speeds = np.ones((len(c), 2))
    speeds[5, 0] = np.nan
    with pytest.raises(CourtsideError, match="speed of left_foot.*frame 5"):
        fit_local_phases(np.stack([c, c], 1), 30.0, speeds=speeds, bone_names=["left_foot", "right_foot"])
    with pytest.raises(CourtsideError, match="shape"):
        fit_local_phases(np.stack([c, c], 1), 30.0, speeds=np.ones((len(c), 3)))
    with pytest.raises(CourtsideError, match=">= 0"):
        fit_local_phases(c, 30.0, speeds=-np.ones(len(c)))
    with pytest.raises(CourtsideError, match="bone names"):
        fit_local_phases(np.stack([c, c], 1), 30.0, bone_names=["only_one"])


def test_continuity_term_smooths_the_fitted_frequency():
    changes = {}
    for lam in (0.0, 1.0):
        steps = []
        for seed in range(3):
            c, _, _ = square_wave(1.7, 30.0, 10.0, jitter=2, seed=seed)
            r = fit_local_phases(c, 30.0, options=PhaseOptions(continuity_weight=lam))
            steps.append(np.std(np.diff(r.params.frequency[30:-30, 0])))
        changes[lam] = np.mean(steps)
    assert changes[1.0] < 0.85 * changes[0.0], changes


# ----------------------------------------------------------------------- the fitter vs an independent optimiser
def _model(theta, t):
    return theta[0] * np.sin(2 * np.pi * (theta[1] * t - theta[2])) + theta[3]


def _best_least_squares(residual, bounds, starts):
    best = np.inf
    for x0 in starts:
        r = least_squares(residual, x0, bounds=bounds, method="trf", ftol=1e-12, xtol=1e-12, gtol=1e-12)
        best = min(best, 2 * r.cost)
    return best


def test_vectorised_fit_is_the_bounded_least_squares_optimum():
    """Pass 1 and pass 2 objectives against scipy least_squares from 24 starts per frame, written from
    the objective's definition (the neighbours' curves as extra residuals, no reduction)."""
    rng = np.random.default_rng(11)
    fps = 30.0
    c1, _, _ = square_wave(1.3, fps, 6.0, jitter=2, seed=5)
    c2 = (rng.random(180) < 0.5).astype(float).repeat(2)[:180]  # an irregular signal too
    problem = prepare(np.stack([c1, c2], 1), fps)
    first = fit_pass1(problem)
    final = fit_continuity(problem, first)
    _, e1 = evaluate(problem, first)
    _, e2 = evaluate(problem, final, ref=first)
    lo_all, hi_all = problem.window_bounds()
    offsets, weights = problem.continuity_weights()
    lam = problem.options.continuity_weight
    for b in range(2):
        bounds = ([0.0, 0.25, -0.5, problem.offset_lo[b]], [problem.amp_max[b], 4.0, 0.5, problem.offset_hi[b]])
        mid = [0.5 * problem.amp_max[b], 0.0, 0.0, 0.5 * (problem.offset_lo[b] + problem.offset_hi[b])]
        starts = [[mid[0], f, s, mid[3]] for f in (0.3, 0.6, 1.0, 1.5, 2.2, 3.2)
                  for s in (-0.375, -0.125, 0.125, 0.375)]
        for i in rng.choice(np.arange(5, 175), size=6, replace=False):
            lo, hi = lo_all[i, b], hi_all[i, b]
            t = (np.arange(lo, hi) - i) / fps
            y = problem.filtered[lo:hi, b]
            n = len(t)

            def res1(theta):
                return (_model(theta, t) - y) / np.sqrt(n)

            ref1 = _best_least_squares(res1, bounds, starts)
            assert e1[i, b] <= ref1 + 1e-9, (i, b, e1[i, b], ref1)
            nb = [(k, w) for k, w in zip(offsets, weights) if 0 <= i + k < problem.frames]
            wsum = sum(w for _, w in nb)
            curves = []
            for k, w in nb:
                th = [first.amplitude[i + k, b], first.frequency[i + k, b], first.shift[i + k, b],
                      first.offset[i + k, b]]
                curves.append((_model(th, t - k / fps), np.sqrt(lam * w / wsum / n)))

            def res2(theta):
                f = _model(theta, t)
                return np.concatenate([(f - y) / np.sqrt(n)] + [(f - g) * s for g, s in curves])

            ref2 = _best_least_squares(res2, bounds, starts)
            assert e2[i, b] <= ref2 + 1e-9, (i, b, e2[i, b], ref2)


def test_core_runs_without_scipy():
    """Blender has no scipy: the phase engine must import and run with scipy unavailable."""
    code = textwrap.dedent("""
        import sys
        sys.modules["scipy"] = None  # any 'import scipy...' now fails
        import numpy as np
        from addon.core.phases import fit_local_phases
        c = (np.sin(2 * np.pi * 1.5 * np.arange(300) / 30.0) > 0).astype(float)
        r = fit_local_phases(c, 30.0)
        assert abs(np.median(r.frequency[30:-30, 0]) - 1.5) < 0.05
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


# ----------------------------------------------------------------------- CMU
def _remove_short_runs(state, min_len):
    state = state.copy()
    while True:
        edges = np.flatnonzero(np.diff(state.astype(int))) + 1
        starts, ends = np.concatenate([[0], edges]), np.concatenate([edges, [len(state)]])
        inner = [(e - s, s, e) for s, e in zip(starts[1:-1], ends[1:-1]) if e - s < min_len]
        if not inner:
            return state
        _, s, e = min(inner)
        state[s:e] = ~state[s]


def test_cmu_foot_phase_frequency_matches_the_steps(cmu):
    """06_02 (forward dribble, 120 fps): foot contacts from toe height and speed; the median fitted
    frequency must be within 5 % of the step frequency counted from the contact onsets (fps / median
    onset interval: the performer starts from standing, so the first stride is slower)."""
    clip = load_clip(cmu / "06_02.bvh")
    fps = clip.fps
    pos = clip.world_positions()
    toes = np.stack([pos[:, clip.skeleton.index(clip.roles[f"{side}_toe"])] for side in ("left", "right")], 1)
    speed = np.linalg.norm(np.gradient(toes, axis=0), axis=-1) * fps
    floor = np.percentile(toes[..., 2], 5)
    contact = (toes[..., 2] - floor < 0.1) & (speed < 1.0)
    contact = np.stack([_remove_short_runs(contact[:, b], int(0.1 * fps)) for b in range(2)], 1)
    r = fit_local_phases(contact.astype(float), fps, speeds=speed, bone_names=["left_toe", "right_toe"])
    assert r.notes == []
    for b in range(2):
        onsets = np.flatnonzero(np.diff(contact[:, b].astype(int)) == 1) + 1
        assert len(onsets) >= 4, onsets
        steps = fps / np.median(np.diff(onsets))
        fitted = np.median(r.frequency[onsets[0]:onsets[-1], b])
        assert 0.7 < steps < 1.3  # a walking stride, about once a second per foot
        assert abs(fitted / steps - 1) < 0.05, (b, fitted, steps)
        assert np.all(r.amplitude[onsets[0]:onsets[-1], b] >= 0) and r.amplitude[onsets[0]:onsets[-1], b].max() > 0.5
