"""Local phase fitting on all CMU clips at 30 Hz: the vectorised fitter vs per-frame scipy least squares.

Both fit the SAME model, windows, bounds and continuity term (addon.core.phases, steps 4 and 5):
pass 1 fits f(t) = A sin(2 pi (F t - S)) + B per frame with the bounds A in [0, max-min],
F in [0.25, 4] Hz, S in [-0.5, 0.5], B in [min, max]; pass 2 adds the continuity penalty against
the neighbouring frames' pass-1 curves, weights (1 - k/pad)^2. The reference runs
scipy.optimize.least_squares (trf, analytic Jacobian) frame by frame, multi-start: a warm start from
the previous frame plus 4 frequencies (0.5, 1, 2, 3.5 Hz) initialised by linear least squares; pass 2
starts from the frame's own pass-1 curve and from the previous frame's pass-2 curve.

Contacts: feet = toe height < floor + 0.1 m and toe speed < 1 m/s (floor: 5th percentile of the toe
heights), runs shorter than 0.1 s removed; hands (no ball on CMU) = the hand below its +-0.5 s local
mean height, a proxy with the dribble's rhythm. 4 bones per clip.

Two scipy baselines: "one-start" (the fair, cheap one: one least_squares call per frame and pass,
scipy's default tolerances, warm-started from the previous frame) always, and with --multi-start
the strict one above (5 starts in pass 1, 2 in pass 2, tolerances 1e-10, ~6 min idle). Each runs
idle and then under --load busy-loop processes the benchmark starts itself (benchmarks/cpu_load.py),
the ratio always against the baseline timed in the same condition of the same run.

Run: python benchmarks/bench_phases.py [--clips 06_02 06_03] [--fps 30] [--multi-start] [--load 2]
     [--same-problems]
Prints numbers only; nothing is asserted.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from addon.core.library import load_clip  # noqa: E402
from addon.core.phases import CurveParams, evaluate, fit_curves, finish, prepare  # noqa: E402
from addon.core.retime import resample  # noqa: E402
from addon.core.signal import moving_window_mean_std  # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))
from cpu_load import conditions, cpu_load, machine_load  # noqa: E402

CMU = REPO.parent / "shared" / "data" / "cmu"
BONES = ("left_toe", "right_toe", "left_hand", "right_hand")


# --------------------------------------------------------------------------- contacts
def remove_short_runs(state: np.ndarray, min_len: int) -> np.ndarray:
    """Flip runs shorter than min_len (shortest first) so blips of a frame or two disappear."""
    state = state.astype(bool).copy()
    for b in range(state.shape[1]):
        x = state[:, b]
        while True:
            edges = np.flatnonzero(np.diff(x.astype(int))) + 1
            starts = np.concatenate([[0], edges])
            ends = np.concatenate([edges, [len(x)]])
            lengths = ends - starts
            inner = [(lengths[k], k) for k in range(len(starts)) if lengths[k] < min_len and 0 < k < len(starts) - 1]
            if not inner:
                break
            _, k = min(inner)
            x[starts[k]:ends[k]] = ~x[starts[k]]
        state[:, b] = x
    return state


def clip_contacts(clip):
    """(contacts (F, 4), speeds (F, 4), names): feet from height and speed, hands from a height proxy."""
    pos = clip.world_positions()
    fps = clip.fps
    joints = [clip.skeleton.index(clip.roles[name]) for name in BONES]
    p = pos[:, joints]  # (F, 4, 3)
    speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps
    feet = p[:, :2, 2]
    floor = np.percentile(feet, 5)
    foot = (feet - floor < 0.1) & (speed[:, :2] < 1.0)
    hands = p[:, 2:, 2]
    mean, _ = moving_window_mean_std(hands, int(round(0.5 * fps)), axis=0)
    hand = hands < mean
    contacts = remove_short_runs(np.concatenate([foot, hand], axis=1), max(2, int(round(0.1 * fps))))
    return contacts.astype(float), speed, list(BONES)


# --------------------------------------------------------------------------- reference fitter
def _model(theta, t):
    amp, freq, shift, off = theta
    arg = TWO_PI * (freq * t - shift)
    return amp * np.sin(arg) + off, arg


TWO_PI = 2.0 * math.pi


def _jac_rows(theta, t, arg):
    amp, freq, _, _ = theta
    s, c = np.sin(arg), np.cos(arg)
    return np.stack([s, amp * c * TWO_PI * t, -amp * c * TWO_PI, np.ones_like(t)], axis=1)


def _linear_init(y, t, freq, bounds):
    """(A, F, S, B) from the unconstrained linear fit at `freq`, clipped into the bounds."""
    w = TWO_PI * freq * t
    design = np.stack([np.sin(w), np.cos(w), np.ones_like(t)], axis=1)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    a, c, off = coef
    amp = min(math.hypot(a, c), bounds[1][0])
    shift = math.atan2(-c, a) / TWO_PI
    return _clip_theta(np.array([amp, freq, shift, off]), bounds)


def _clip_theta(theta, bounds):
    lo, hi = bounds
    theta = theta.copy()
    theta[2] = (theta[2] + 0.5) % 1.0 - 0.5
    span = hi - lo
    return np.clip(theta, lo + 1e-9 * span, hi - 1e-9 * span)


def _shift_start(theta, frames_later, fps, bounds):
    """A neighbour's curve re-expressed around a frame `frames_later` frames after it."""
    theta = np.array(theta, dtype=float)
    theta[2] = theta[2] - theta[1] * frames_later / fps
    return _clip_theta(theta, bounds)


def reference_fit(problem, given_first: CurveParams | None = None, one_start: bool = False):
    """Per-frame scipy least_squares, pass 1 then pass 2 with the continuity term.

    With `given_first`, pass 1 is skipped and pass 2 runs against those curves (to compare the two
    optimisers on exactly the same pass-2 problems). With `one_start` (the fair, cheap baseline):
    one least_squares call per frame and pass, at scipy's default tolerances and evaluation limit,
    pass 1 from the previous frame's curve (the first frame: the linear fit at 1 Hz), pass 2 from
    the frame's own pass-1 curve."""
    fps = problem.fps
    frames = problem.frames
    lo_all, hi_all = problem.window_bounds()
    offsets, weights = problem.continuity_weights()
    lam = problem.options.continuity_weight
    shape = problem.filtered.shape
    first = CurveParams(*(np.zeros(shape) for _ in range(4)))
    final = CurveParams(*(np.zeros(shape) for _ in range(4)))
    starts_f = (0.5, 1.0, 2.0, 3.5)
    opts = dict(method="trf", x_scale="jac", ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=200)
    if one_start:
        opts = dict(method="trf", x_scale="jac")  # scipy's defaults: tolerances 1e-8, its own limit
    for b in np.flatnonzero(problem.active):
        y_all = problem.filtered[:, b]
        bounds = (np.array([0.0, problem.options.min_frequency, -0.5, problem.offset_lo[b]]),
                  np.array([problem.amp_max[b], problem.options.max_frequency, 0.5, problem.offset_hi[b]]))
        thetas1 = np.zeros((frames, 4))
        if given_first is not None:
            thetas1 = np.stack([given_first.amplitude[:, b], given_first.frequency[:, b], given_first.shift[:, b],
                                given_first.offset[:, b]], axis=1)
        for i in range(frames if given_first is None else 0):
            lo, hi = lo_all[i, b], hi_all[i, b]
            t = (np.arange(lo, hi) - i) / fps
            y = y_all[lo:hi]
            scale = 1.0 / math.sqrt(len(t))

            def res(theta):
                return (_model(theta, t)[0] - y) * scale

            def jac(theta):
                return _jac_rows(theta, t, _model(theta, t)[1]) * scale

            if one_start:
                starts = [_shift_start(thetas1[i - 1], 1, fps, bounds) if i > 0 else
                          _linear_init(y, t, 1.0, bounds)]
            else:
                starts = [_linear_init(y, t, f0, bounds) for f0 in starts_f]
                if i > 0:
                    starts.append(_shift_start(thetas1[i - 1], 1, fps, bounds))
            best = None
            for x0 in starts:
                r = least_squares(res, x0, jac=jac, bounds=bounds, **opts)
                if best is None or r.cost < best.cost:
                    best = r
            thetas1[i] = best.x
        thetas2 = np.zeros((frames, 4))
        for i in range(frames):
            lo, hi = lo_all[i, b], hi_all[i, b]
            t = (np.arange(lo, hi) - i) / fps
            y = y_all[lo:hi]
            n = len(t)
            nb = [(k, w) for k, w in zip(offsets, weights) if 0 <= i + k < frames]
            wsum = sum(w for _, w in nb)
            # neighbour curves on this window, in this frame's local time
            g = [(_model(thetas1[i + k], t - k / fps)[0], math.sqrt(lam * w / wsum / n)) for k, w in nb] if wsum else []
            scale = 1.0 / math.sqrt(n)

            def res(theta):
                f = _model(theta, t)[0]
                return np.concatenate([(f - y) * scale] + [(f - gk) * sk for gk, sk in g])

            def jac(theta):
                rows = _jac_rows(theta, t, _model(theta, t)[1])
                return np.concatenate([rows * scale] + [rows * sk for _, sk in g])

            starts = [_clip_theta(thetas1[i], bounds)]
            if i > 0 and not one_start:
                starts.append(_shift_start(thetas2[i - 1], 1, fps, bounds))
            best = None
            for x0 in starts:
                r = least_squares(res, x0, jac=jac, bounds=bounds, **opts)
                if best is None or r.cost < best.cost:
                    best = r
            thetas2[i] = best.x
        for params, th in ((first, thetas1), (final, thetas2)):
            params.amplitude[:, b], params.frequency[:, b], params.shift[:, b], params.offset[:, b] = th.T
    return first, final


# --------------------------------------------------------------------------- main
def run(problems, variants, label):
    """Time our fitter and each scipy variant on every problem; returns totals and per-frame stats."""
    tot = {"ours": 0.0, "ours_full": 0.0, **{v: 0.0 for v in variants}}
    acc = {k: [] for k in ("rmse1_o", "rmse_o", "obj_o")}
    for v in variants:
        acc.update({f"rmse1_{v}": [], f"rmse_{v}": [], f"obj_{v}": [], f"objx_{v}": []})
    print(f"\n== {label}; {machine_load()}")
    print(f"{'clip':8} {'frames':>6} {'ours s':>8} " + " ".join(f"{v + ' s':>12} {'x':>6}" for v in variants)
          + "  RMSE ours " + " ".join(f"{v:>10}" for v in variants))
    for name, problem in problems:
        mask = np.broadcast_to(problem.active, problem.filtered.shape)
        t0 = time.perf_counter()
        ours1, ours = fit_curves(problem)
        t_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        finish(problem, ours)
        tot["ours_full"] += t_ours + time.perf_counter() - t0
        tot["ours"] += t_ours
        r1_o, _ = evaluate(problem, ours1)
        r_o, e_o = evaluate(problem, ours, ref=ours1)
        acc["rmse1_o"].append(r1_o[mask]), acc["rmse_o"].append(r_o[mask]), acc["obj_o"].append(e_o[mask])
        cells, rmses = [], []
        for v in variants:
            t0 = time.perf_counter()
            ref1, ref = reference_fit(problem, one_start=(v == "one-start"))
            t_ref = time.perf_counter() - t0
            tot[v] += t_ref
            r1_r, _ = evaluate(problem, ref1)
            r_r, e_r = evaluate(problem, ref, ref=ref1)
            _, e_x = evaluate(problem, ours, ref=ref1)  # ours judged against that baseline's neighbours
            acc[f"rmse1_{v}"].append(r1_r[mask]), acc[f"rmse_{v}"].append(r_r[mask])
            acc[f"obj_{v}"].append(e_r[mask]), acc[f"objx_{v}"].append(e_x[mask])
            cells.append(f"{t_ref:12.2f} {t_ref / t_ours:6.1f}")
            rmses.append(f"{r_r[mask].mean():10.4f}")
        print(f"{name:8} {problem.frames:6d} {t_ours:8.3f} " + " ".join(cells) + f"  {r_o[mask].mean():9.4f} "
              + " ".join(rmses))
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in acc.items()}
    print(f"vectorised fit (passes 1+2): {tot['ours']:.3f} s (whole pipeline incl. post-filter "
          f"{tot['ours_full']:.3f} s); mean fit RMSE pass 1 {cat['rmse1_o'].mean():.5f}, final {cat['rmse_o'].mean():.5f}")
    for v in variants:
        worse = cat["rmse1_o"] > cat[f"rmse1_{v}"] + 1e-6
        print(f"scipy {v}: {tot[v]:.2f} s -> ours {tot[v] / tot['ours']:.1f}x faster; mean fit RMSE pass 1 "
              f"{cat[f'rmse1_{v}'].mean():.5f}, final {cat[f'rmse_{v}'].mean():.5f} (ours / scipy final "
              f"{cat['rmse_o'].mean() / cat[f'rmse_{v}'].mean():.4f}); mean objective ours {cat['obj_o'].mean():.6f}, "
              f"scipy {cat[f'obj_{v}'].mean():.6f} (ours against its neighbours {cat[f'objx_{v}'].mean():.6f}); "
              f"pass-1 frames where ours is worse by > 1e-6 RMSE: {worse.mean() * 100:.2f} %")
    return tot


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clips", nargs="*", help="clip names (default: every BVH in ../shared/data/cmu)")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--skip-reference", action="store_true")
    parser.add_argument("--multi-start", action="store_true",
                        help="also the strict baseline: 5 / 2 starts per frame, tolerances 1e-10 (~6 min idle)")
    parser.add_argument("--load", type=int, default=2, help="busy-loop processes for the second run (0: idle only)")
    parser.add_argument("--same-problems", action="store_true",
                        help="also run scipy's pass 2 against OUR pass-1 curves (identical pass-2 problems)")
    args = parser.parse_args(argv)
    paths = sorted(CMU.glob("*.bvh"))
    if args.clips:
        paths = [CMU / f"{c}.bvh" for c in args.clips]
    if not paths:
        raise SystemExit(f"no CMU clips found in {CMU}")
    problems = []
    for path in paths:
        clip = resample(load_clip(path), args.fps)
        contacts, speeds, names = clip_contacts(clip)
        problems.append((path.stem, prepare(contacts, clip.fps, speeds=speeds, bone_names=names, name=path.stem)))
    frames = sum(p.frames for _, p in problems)
    print(f"clips {len(problems)}, frames {frames} at {args.fps:g} Hz, 4 bones each; numpy and scipy single-threaded "
          f"work (one least_squares per call)")
    variants = [] if args.skip_reference else ["one-start"] + (["multi-start"] if args.multi_start else [])
    totals = {}
    for cond, processes in conditions(args.load):
        with cpu_load(processes):
            label = cond if not processes else f"{cond}: {processes} busy-loop processes started by this benchmark"
            totals[cond] = run(problems, variants, label)
    print()
    for cond, tot in totals.items():
        print(f"{cond}: ours {tot['ours']:.2f} s" + "".join(f", scipy {v} {tot[v]:.1f} s ({tot[v] / tot['ours']:.1f}x)"
                                                     for v in variants))
    if args.same_problems and problems:
        objs, objs_s = [], []
        for _, problem in problems:
            mask = np.broadcast_to(problem.active, problem.filtered.shape)
            ours1, ours = fit_curves(problem)
            _, same = reference_fit(problem, given_first=ours1)
            objs.append(evaluate(problem, ours, ref=ours1)[1][mask]), objs_s.append(evaluate(problem, same, ref=ours1)[1][mask])
        d = np.concatenate(objs) - np.concatenate(objs_s)
        print(f"pass 2 on identical problems (both against our pass-1 curves): ours worse by > 1e-9 on "
              f"{(d > 1e-9).mean() * 100:.2f} % of frames (max {d.max():.2e}), better by up to {-d.min():.2e}")


if __name__ == "__main__":
    main()
