"""Local motion phases (Starke et al. 2020) from binary contact signals, fitted for all frames at once.

Pipeline per contact bone (reference numbers in `PhaseOptions`, see reference/lmp.md section 2):
 1. A bone whose contact signal is constant over the clip gets phase 0 and amplitude 0 (and a note).
 2. Local normalisation: (c - mean) / std over +-0.5 s (std 0 -> 1).
 3. Zero-phase low-pass: 2nd-order Butterworth at 4 Hz, forward and backward (scipy's filtfilt,
    see `signal.filtfilt`); |values| < 1e-3 -> 0. This is y, the "filtered" signal.
 4. Fit window W (frames) per frame: the length of the contact-state run containing the frame,
    times the fraction of non-zero y within +-that length, Gaussian-smoothed over +-1 s (30 frames at
    30 Hz), at least 0.1 s. The fit at frame i uses the samples i - W .. i + W (cut at the clip ends):
    about one period for a 50 % duty cycle.
 5. Fit f(t) = A sin(2 pi (F t - S)) + B, t in seconds relative to frame i, with the bounds
    A in [0, max y - min y], F in [0.25, 4] Hz, S in [-0.5, 0.5], B in [min y, max y] (per bone),
    minimising  E_i = mean_window (y - f)^2 + lambda * sum_k w_k mean_window (f - g_k)^2 / sum_k w_k,
    where g_k are the curves already fitted at the neighbouring frames i +- k, k = 1 .. pad - 1, and
    w_k = (1 - k / pad)^2 (pad = 1/6 s, lambda = 1). This is the squared form of "RMSE + continuity
    penalty": a sum of squares, the form a least-squares solver (ours and scipy's) minimises.
 6. Phase phi = (F t - S) mod 1 at t = 0, i.e. (-S) mod 1. Amplitude = A Gaussian-smoothed over one
    period (+-half a period, sigma = radius / 3) times the bone's maximum speed within the window.
 7. Post-filter: sin(2 pi phi), cos(2 pi phi) and the amplitude each low-passed again (4 Hz,
    zero-phase); phi = atan2 of the filtered pair, amplitude >= 0.
 8. Phase vector: amplitude * (sin 2 pi phi, cos 2 pi phi).

The fitter (step 5) replaces the reference's per-frame evolutionary search (50 individuals x 50
iterations per frame) by an exact, vectorised variable-projection least-squares fit:

- For a fixed frequency the model is LINEAR in (a, c, B): f = a sin(wt) + c cos(wt) + B, with
  A = |(a, c)| and S = atan2(-c, a) / 2 pi. The A bound is the disc |(a, c)| <= A_max, the B bound an
  interval, and S is periodic, so its bound [-0.5, 0.5] is just the representation. The bounded
  linear problem is a convex quadratic: B is eliminated (Schur complement), the 2x2 disc-constrained
  quadratic is solved in closed form through its eigenvectors plus a few Newton steps on the secular
  equation |x(mu)| = A_max (More-Sorensen), and when the optimal B leaves [min, max] it is fixed at
  the bound and the disc problem solved again. This gives the exact bounded optimum over (A, S, B)
  for one F: the profile SSE(F). The 4-parameter fit becomes a 1-D search over F.
- Pass 1 (no continuity term): SSE(F) on a log-spaced grid of 96 frequencies in [0.25, 4] Hz for all
  frames and bones at once. The window sums (sum sin^2, sum y sin, ...) come from running sums of
  the signal times the global-time basis, O(frames) per frequency whatever the window lengths. Then
  the 3 best local minima of each frame's grid profile (long windows have narrow, nearly tied
  basins) are refined by a batched golden-section search (20 steps) between their grid neighbours,
  on windows gathered into padded (problems x samples) arrays. There the window sums need no
  trigonometry per sample: the samples are uniform in time, so the basis sums are Dirichlet kernels
  in closed form and sum_j y_j exp(i w t_j) is a polynomial in exp(i w / fps) (Horner's rule).
- Pass 2 (continuity): sum_k w_k (f - g_k)^2 = (sum w_k) (f - g_bar)^2 + const, with g_bar the weighted
  mean of the neighbours' pass-1 curves on the window. So E_i = (1 + lambda) mean (f - z)^2 + const
  with the target z = (y + lambda g_bar) / (1 + lambda): the same bounded sinusoid fit on a modified
  signal, exactly. It searches the whole grid again (the 3 best local minima) plus the frame's
  pass-1 frequency (+-one grid step), golden section on each, the best kept: E_i is never worse than
  that of the pass-1 curve. `continuity_passes` > 1 repeats pass 2 against the previous pass (a
  Jacobi iteration). The reference fits frame after frame against the previous frames only; here
  the neighbours on both sides are used, from pass 1.
- Checked against per-frame scipy least_squares (multi-start) on the same objective: never worse
  than 1e-9 on any tested frame, often better (benchmarks/bench_phases.py, tests/test_phases.py).
No Python loop runs over frames: loops run over grid frequencies, search steps, neighbour offsets,
window samples (Horner) and chunks of problems, each step a numpy operation over many frames and
bones at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import CourtsideError
from .signal import butter_lowpass, filtfilt, gaussian_smooth, moving_window_mean_std

TWO_PI = 2.0 * math.pi
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0
_CHUNK = 1 << 19  # elements (problems x window samples) per gathered chunk


@dataclass(frozen=True)
class PhaseOptions:
    """The method's numbers. Defaults: the reference (lmp.md section 2) where it gives them."""

    normalise_window_s: float = 0.5  # local normalisation over +-0.5 s
    filter_order: int = 2  # Butterworth order of the zero-phase low-pass (steps 3 and 7)
    cutoff_hz: float = 4.0
    zero_below: float = 1e-3  # |filtered| below this -> 0
    window_smoothing_s: float = 1.0  # Gaussian smoothing of the fit window, +-30 frames at 30 Hz
    min_window_s: float = 0.1  # smallest fit half-window (so 4 parameters meet enough samples)
    min_frequency: float = 0.25  # Hz
    max_frequency: float = 4.0  # Hz
    frequency_grid: int = 96  # log-spaced grid of the frequency search (4.4 % steps)
    refine_steps: int = 20  # golden-section steps after the grid
    refine_candidates: int = 3  # best local minima of the grid profile refined (near-ties of long windows)
    continuity_pad_s: float = 1.0 / 6.0  # neighbours i +- 1 .. pad - 1, weights (1 - k / pad)^2
    continuity_weight: float = 1.0  # lambda
    continuity_passes: int = 1


@dataclass
class PhaseProblem:
    """Steps 1 to 4 done: what the sinusoid fit needs (shared with the benchmark's reference fitter)."""

    fps: float
    options: PhaseOptions
    bone_names: list
    contacts: np.ndarray  # (F, B) bool
    speeds: np.ndarray  # (F, B)
    active: np.ndarray  # (B,) bool: the contact signal changes
    filtered: np.ndarray  # (F, B) normalised low-passed signal y (0 for constant bones)
    window: np.ndarray  # (F, B) fit half-window W in frames (float; the fit uses round(W))
    half: np.ndarray  # (F, B) int, round(W)
    amp_max: np.ndarray  # (B,) A bound: max y - min y
    offset_lo: np.ndarray  # (B,) B bounds
    offset_hi: np.ndarray
    pad: int  # continuity pad in frames
    notes: list = field(default_factory=list)

    @property
    def frames(self) -> int:
        return self.filtered.shape[0]

    def window_bounds(self):
        """(lo, hi) per frame and bone: the fit uses samples lo .. hi - 1."""
        i = np.arange(self.frames)[:, None]
        return np.clip(i - self.half, 0, self.frames), np.clip(i + self.half + 1, 0, self.frames)

    def continuity_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Neighbour offsets k = +-1 .. +-(pad - 1) and their weights (1 - |k| / pad)^2."""
        k = np.arange(1, max(self.pad, 1))
        offsets = np.concatenate([-k[::-1], k])
        return offsets, (1.0 - np.abs(offsets) / self.pad) ** 2


@dataclass
class CurveParams:
    """Fitted f(t) = amplitude sin(2 pi (frequency t - shift)) + offset per frame and bone, t local."""

    amplitude: np.ndarray
    frequency: np.ndarray
    shift: np.ndarray
    offset: np.ndarray

    @property
    def sin_coef(self) -> np.ndarray:  # a in a sin(wt) + c cos(wt) + B
        return self.amplitude * np.cos(TWO_PI * self.shift)

    @property
    def cos_coef(self) -> np.ndarray:
        return -self.amplitude * np.sin(TWO_PI * self.shift)

    @property
    def phase(self) -> np.ndarray:
        return np.mod(-self.shift, 1.0)

    def copy(self) -> "CurveParams":
        return CurveParams(self.amplitude.copy(), self.frequency.copy(), self.shift.copy(), self.offset.copy())

    @classmethod
    def from_linear(cls, a, c, frequency, offset) -> "CurveParams":
        shift = np.arctan2(-c, a) / TWO_PI
        shift = np.where(shift >= 0.5, shift - 1.0, shift)
        return cls(np.hypot(a, c), frequency, shift, offset)


@dataclass
class PhaseResult:
    phase: np.ndarray  # (F, B) in [0, 1)
    amplitude: np.ndarray  # (F, B) >= 0
    frequency: np.ndarray  # (F, B) Hz (0 for constant bones)
    vectors: np.ndarray  # (F, B, 2) amplitude * (sin 2 pi phase, cos 2 pi phase)
    filtered: np.ndarray  # (F, B) normalised low-passed contact signal
    window: np.ndarray  # (F, B) fit half-window W in frames (fit over frames i - W .. i + W)
    fit_rmse: np.ndarray  # (B,) mean over frames of the RMSE inside the window (0 for constant bones)
    notes: list = field(default_factory=list)
    bone_names: list = field(default_factory=list)
    fps: float = 30.0
    params: CurveParams | None = None  # the fitted curves (full (F, B) arrays)


# =========================================================================== steps 1 to 4
def min_frames(fps: float, options: PhaseOptions | None = None) -> int:
    """Shortest clip the pipeline accepts: the normalisation window and the filter padding must fit."""
    options = options or PhaseOptions()
    padlen = 3 * (options.filter_order + 1)
    return max(padlen + 1, 2 * int(round(options.normalise_window_s * fps)) + 1)


def prepare(contacts, fps: float, speeds=None, bone_names=None, options: PhaseOptions | None = None,
            name: str | None = None) -> PhaseProblem:
    """Validate the input and run steps 1 to 4 (normalise, low-pass, fit windows, bounds)."""
    options = options or PhaseOptions()
    where = f"{name}: " if name else ""
    fps = float(fps)
    if not math.isfinite(fps) or fps <= 0:
        raise CourtsideError(f"{where}frame rate must be positive, got {fps}")
    c = np.asarray(contacts, dtype=float)
    if c.ndim == 1:
        c = c[:, None]
    if c.ndim != 2:
        raise CourtsideError(f"{where}contacts must be a (frames, bones) array, got shape {c.shape}")
    frames, bones = c.shape
    names = list(bone_names) if bone_names is not None else [f"bone {b}" for b in range(bones)]
    if len(names) != bones:
        raise CourtsideError(f"{where}{len(names)} bone names for {bones} contact signals")
    bad = ~np.isfinite(c)
    if bad.any():
        f_bad, b_bad = np.argwhere(bad)[0]
        raise CourtsideError(f"{where}contact signal of {names[b_bad]} is not finite (NaN/inf) at frame {f_bad} "
                             f"({int(bad.sum())} values); fill or remove those frames before fitting phases")
    if speeds is None:
        v = np.ones_like(c)
    else:
        v = np.asarray(speeds, dtype=float)
        if v.ndim == 1:
            v = v[:, None]
        if v.shape != c.shape:
            raise CourtsideError(f"{where}speeds have shape {v.shape}, contacts {c.shape}: they must match")
        bad = ~np.isfinite(v)
        if bad.any():
            f_bad, b_bad = np.argwhere(bad)[0]
            raise CourtsideError(f"{where}speed of {names[b_bad]} is not finite (NaN/inf) at frame {f_bad} "
                                 f"({int(bad.sum())} values)")
        if (v < 0).any():
            raise CourtsideError(f"{where}speeds must be >= 0 (they are magnitudes in m/s)")
    need = min_frames(fps, options)
    if frames < need:
        raise CourtsideError(f"{where}clip has {frames} frames; local phases need at least {need} frames "
                             f"({need / fps:.2f} s at {fps:g} fps: the +-{options.normalise_window_s:g} s "
                             f"normalisation window and the low-pass padding of "
                             f"{3 * (options.filter_order + 1)} frames)")
    b_coef, a_coef = butter_lowpass(options.filter_order, options.cutoff_hz, fps)

    state = c > 0.5  # binary contact state ("block function")
    active = state.any(axis=0) & ~state.all(axis=0)
    notes = []
    for b in np.flatnonzero(~active):
        kind = "always in contact" if state[0, b] else "never in contact"
        notes.append(f"{names[b]}: contact signal is constant ({kind}); phase 0, amplitude 0")

    # 2. local normalisation (+-0.5 s), 3. zero-phase low-pass, small values -> 0
    half_norm = int(round(options.normalise_window_s * fps))
    x = state.astype(float)
    mean, std = moving_window_mean_std(x, half_norm, axis=0)
    normalised = (x - mean) / std
    y = filtfilt(b_coef, a_coef, normalised, axis=0)
    y[np.abs(y) < options.zero_below] = 0.0
    y[:, ~active] = 0.0

    # 4. fit windows
    run = _run_lengths(state)
    nonzero = np.concatenate([np.zeros((1, bones)), np.cumsum(y != 0, axis=0)])
    i = np.arange(frames)[:, None]
    lo = np.clip(i - run, 0, frames)
    hi = np.clip(i + run + 1, 0, frames)
    count = np.take_along_axis(nonzero, hi, 0) - np.take_along_axis(nonzero, lo, 0)
    window = run * count / (hi - lo)
    window = gaussian_smooth(window, int(round(options.window_smoothing_s * fps)), axis=0)
    min_half = max(2, int(round(options.min_window_s * fps)))
    window = np.clip(window, min_half, frames - 1)
    window[:, ~active] = 0.0
    half = np.rint(window).astype(int)

    y_lo = np.where(active, y.min(axis=0), 0.0)
    y_hi = np.where(active, y.max(axis=0), 0.0)
    pad = max(int(round(options.continuity_pad_s * fps)), 1)
    return PhaseProblem(fps=fps, options=options, bone_names=names, contacts=state, speeds=v, active=active,
                        filtered=y, window=window, half=half, amp_max=y_hi - y_lo, offset_lo=y_lo,
                        offset_hi=y_hi, pad=pad, notes=notes)


def _run_lengths(state: np.ndarray) -> np.ndarray:
    """(F, B) length of the run of equal values containing each frame."""
    frames, bones = state.shape
    out = np.empty((frames, bones), dtype=int)
    for b in range(bones):
        change = np.concatenate([[0], np.cumsum(state[1:, b] != state[:-1, b])])
        out[:, b] = np.bincount(change)[change]
    return out


# =========================================================================== the bounded linear fit
def _tr2(h11, h12, h22, g1, g2, radius):
    """argmin x'Hx - 2 g'x subject to |x| <= radius, H symmetric positive semi-definite 2x2 (batched).

    Returns (x1, x2, value of x'Hx - 2 g'x). The common case (H well conditioned, the unconstrained
    minimiser H^-1 g inside the disc) is solved directly; the rest through the eigenvectors of H and
    Newton steps on the secular equation 1/|x(mu)| = 1/radius, x(mu) = (H + mu I)^-1 g."""
    radius = np.broadcast_to(radius, np.shape(h11))
    det = h11 * h22 - h12 * h12
    scale = h11 + h22
    with np.errstate(divide="ignore", invalid="ignore"):
        x1 = (h22 * g1 - h12 * g2) / det
        x2 = (h11 * g2 - h12 * g1) / det
    inside = (det > 1e-12 * scale * scale) & (x1 * x1 + x2 * x2 <= radius * radius)
    value = -(g1 * x1 + g2 * x2)
    need = ~inside
    if not need.any():
        return x1, x2, value
    x1, x2, value = x1.copy(), x2.copy(), value.copy()
    x1[need], x2[need], value[need] = _tr2_eigen(h11[need], h12[need], h22[need], g1[need], g2[need], radius[need])
    return x1, x2, value


def _tr2_eigen(h11, h12, h22, g1, g2, radius):
    half_diff = 0.5 * (h11 - h22)
    spread = np.hypot(half_diff, h12)
    mid = 0.5 * (h11 + h22)
    lam1 = np.maximum(mid + spread, 0.0)
    lam2 = np.maximum(mid - spread, 0.0)
    theta = 0.5 * np.arctan2(h12, half_diff)
    ct, st = np.cos(theta), np.sin(theta)
    gam1 = ct * g1 + st * g2
    gam2 = -st * g1 + ct * g2
    gscale = np.abs(gam1) + np.abs(gam2)
    zero1 = np.abs(gam1) <= 1e-13 * gscale
    zero2 = np.abs(gam2) <= 1e-13 * gscale
    lscale = lam1 + 1e-300
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = np.where(zero1, 0.0, gam1 / lam1)
        u2 = np.where(zero2, 0.0, gam2 / lam2)
        sing = (~zero1 & (lam1 <= 1e-14 * lscale)) | (~zero2 & (lam2 <= 1e-14 * lscale))
    inside = ~sing & (u1 * u1 + u2 * u2 <= radius * radius)
    need = ~inside
    if need.any():
        g1n, g2n, l1n, l2n, rn = gam1[need], gam2[need], lam1[need], lam2[need], radius[need]
        g1n = np.where(zero1[need], 0.0, g1n)
        g2n = np.where(zero2[need], 0.0, g2n)
        rsafe = np.maximum(rn, 1e-300)
        # Start left of the root (h <= 0 there); h is concave and increasing: Newton does not overshoot.
        mu = np.maximum(np.maximum(np.abs(g1n) / rsafe - l1n, np.abs(g2n) / rsafe - l2n), 0.0)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for _ in range(12):
                d1, d2 = l1n + mu, l2n + mu
                t1 = np.where(g1n == 0, 0.0, g1n * g1n / (d1 * d1))
                t2 = np.where(g2n == 0, 0.0, g2n * g2n / (d2 * d2))
                psi = t1 + t2
                dpsi = -2.0 * (np.where(g1n == 0, 0.0, t1 / d1) + np.where(g2n == 0, 0.0, t2 / d2))
                h = 1.0 / np.sqrt(psi) - 1.0 / rsafe
                dh = -0.5 * psi ** -1.5 * dpsi
                step = np.where((psi > 0) & (dh > 0), h / dh, 0.0)
                mu = np.maximum(mu - np.nan_to_num(step), 0.0)
            d1, d2 = l1n + mu, l2n + mu
            v1 = np.where(g1n == 0, 0.0, g1n / d1)
            v2 = np.where(g2n == 0, 0.0, g2n / d2)
        norm = np.hypot(v1, v2)
        shrink = np.where(norm > rn, rn / np.maximum(norm, 1e-300), 1.0)  # rounding guard
        u1[need] = np.nan_to_num(v1 * shrink)
        u2[need] = np.nan_to_num(v2 * shrink)
    value = lam1 * u1 * u1 + lam2 * u2 * u2 - 2.0 * (gam1 * u1 + gam2 * u2)
    return ct * u1 - st * u2, st * u1 + ct * u2, value


def _profile_solve(ss, sc, cc, s1, c1, n, ys, yc, y1, yy, amax, blo, bhi):
    """Exact bounded least squares of y ~ a s + c c + B from the window sums (batched).

    Bounds |(a, c)| <= amax, blo <= B <= bhi. All inputs broadcast together. Returns (a, c, B, sse)."""
    ss, sc, cc, s1, c1, n, ys, yc, y1, yy, amax, blo, bhi = np.broadcast_arrays(
        ss, sc, cc, s1, c1, n, ys, yc, y1, yy, amax, blo, bhi)
    inv_n = 1.0 / n
    h11 = ss - s1 * s1 * inv_n
    h12 = sc - s1 * c1 * inv_n
    h22 = cc - c1 * c1 * inv_n
    g1 = ys - y1 * s1 * inv_n
    g2 = yc - y1 * c1 * inv_n
    a, c, value = _tr2(h11, h12, h22, g1, g2, amax)
    off = (y1 - s1 * a - c1 * c) * inv_n
    sse = yy - y1 * y1 * inv_n + value
    out = (off < blo) | (off > bhi)
    if out.any():
        beta = np.clip(off[out], blo[out], bhi[out])
        s1o, c1o = s1[out], c1[out]
        ao, co, vo = _tr2(ss[out], sc[out], cc[out], ys[out] - beta * s1o, yc[out] - beta * c1o,
                          amax[out])
        a, c, off, sse = a.copy(), c.copy(), off.copy(), sse.copy()
        a[out], c[out], off[out] = ao, co, beta
        sse[out] = yy[out] - 2.0 * beta * y1[out] + beta * beta * n[out] + vo
    return a, c, off, np.maximum(sse, 0.0)


# =========================================================================== gathered windows
class _Chunk:
    """A set of (frame, bone) fit problems with their windows gathered into padded arrays."""

    def __init__(self, problem: PhaseProblem, frame, bone, lo, count, bone_index):
        self.frame, self.bone, self.count = frame, bone, count.astype(float)
        width = int(count.max())
        offs = np.arange(width)
        j = lo[:, None] + offs
        self.mask = offs[None, :] < count[:, None]
        j = np.where(self.mask, j, lo[:, None])
        self.samples = j
        self.maskf = self.mask.astype(float)
        self.y = problem.filtered[j, bone_index[bone][:, None]] * self.maskf
        self.t = (j - frame[:, None]) / problem.fps
        self.t0 = (lo - frame) / problem.fps
        self.fps = problem.fps
        col = bone_index[bone]
        self.col = col
        self.amax = problem.amp_max[col]
        self.blo = problem.offset_lo[col]
        self.bhi = problem.offset_hi[col]
        self.set_target(self.y)

    def set_target(self, z):
        self.z = z
        self.z1 = z.sum(1)
        self.zz = np.einsum("ij,ij->i", z, z)
        self._zt = np.ascontiguousarray(z.T)  # (samples, problems) for the Horner sums
        counts = self.count.astype(int)
        if np.all(np.diff(counts) >= 0):  # rows past a window's end are zeros: skip those problems
            self._first_reaching = np.searchsorted(counts, np.arange(len(self._zt)), side="right")
        else:
            self._first_reaching = np.zeros(len(self._zt), dtype=int)

    def sums(self, freq):
        """Window sums of sin^2, sin cos, cos^2, sin, cos, z sin, z cos at per-problem frequencies.

        `freq` has shape (problems,) or (candidates, problems). The window samples are uniform in time
        (theta_j = theta_0 + delta j), so the basis sums are Dirichlet kernels in closed form and
        sum_j z_j exp(i theta_j) is a polynomial in exp(i delta), evaluated by Horner's rule: no
        trigonometric function per sample."""
        delta = TWO_PI * freq / self.fps
        sd = np.sin(delta)
        sh = np.sin(0.5 * delta)
        if np.abs(sd).min() < 1e-4 or np.abs(sh).min() < 1e-4:  # near Nyquist: direct sums
            return self._direct_sums(freq)
        theta0 = TWO_PI * freq * self.t0
        n = self.count
        e0 = np.exp(1j * theta0)
        k1 = np.exp(0.5j * delta * (n - 1)) * (np.sin(0.5 * n * delta) / sh)
        k2 = np.exp(1j * delta * (n - 1)) * (np.sin(n * delta) / sd)
        e1 = e0 * k1
        e2 = e0 * e0 * k2
        ss = 0.5 * (n - e2.real)
        cc = 0.5 * (n + e2.real)
        sc = 0.5 * e2.imag
        step = np.exp(1j * delta)
        zt = self._zt
        acc = np.zeros(np.shape(delta), dtype=complex)
        first = self._first_reaching  # row j only touches problems first[j]: (sorted by window length)
        for j in range(len(zt) - 1, -1, -1):
            p = first[j]
            part = acc[..., p:]
            part *= step[..., p:]
            part += zt[j, p:]
        acc *= e0
        return ss, sc, cc, e1.imag, e1.real, acc.imag, acc.real

    def _direct_sums(self, freq):
        freq = np.asarray(freq)
        if freq.ndim == 2:
            parts = [self._direct_sums(f) for f in freq]
            return tuple(np.stack(v) for v in zip(*parts))
        arg = TWO_PI * freq[:, None] * self.t
        s = np.sin(arg)
        s *= self.maskf
        c = np.cos(arg)
        c *= self.maskf
        ss = np.einsum("ij,ij->i", s, s)
        z = self.z
        return (ss, np.einsum("ij,ij->i", s, c), self.count - ss, s.sum(1), c.sum(1),
                np.einsum("ij,ij->i", z, s), np.einsum("ij,ij->i", z, c))

    def grid_minima(self, grid, m: int, block_elements: int = 1 << 18):
        """The m best local minima of the SSE over the candidate frequencies `grid` (streamed in
        batches): (grid indices, SSE values), each (m, problems)."""
        count = len(self.frame)
        per = max(1, block_elements // max(count, 1))
        top = _TopMinima((count,), m)
        for k0 in range(0, len(grid), per):
            block = grid[k0:k0 + per]
            top.push(self.sse(np.broadcast_to(block[:, None], (len(block), count))))
        return top.result()

    def solve(self, freq):
        ss, sc, cc, s1, c1, zs, zc = self.sums(freq)
        return _profile_solve(ss, sc, cc, s1, c1, self.count, zs, zc, self.z1, self.zz, self.amax, self.blo,
                              self.bhi)

    def sse(self, freq):
        return self.solve(freq)[3]

    def curve(self, amp, freq, shift, off, lag=0.0):
        """Curve values on the window samples, for curves centred `lag` seconds after this frame."""
        arg = TWO_PI * (freq[:, None] * (self.t - lag) - shift[:, None])
        out = np.sin(arg)
        out *= amp[:, None]
        out += off[:, None]
        return out


def _iter_chunks(problem: PhaseProblem, budget: int = _CHUNK):
    """Yield (flat indices, _Chunk) over all active (frame, bone) problems, grouped by window length."""
    cols = np.flatnonzero(problem.active)
    if len(cols) == 0:
        return
    bone_index = cols  # chunk.bone indexes into cols
    lo, hi = problem.window_bounds()
    lo, hi = lo[:, cols], hi[:, cols]
    count = (hi - lo).ravel()
    lo_flat = lo.ravel()
    frames = np.repeat(np.arange(problem.frames), len(cols))
    bones = np.tile(np.arange(len(cols)), problem.frames)
    order = np.argsort(count, kind="stable")
    sorted_count = count[order]
    start, total = 0, len(order)
    while start < total:
        end = min(total, start + max(1, budget // max(1, sorted_count[start])))
        while end - start > 1 and (end - start) * sorted_count[end - 1] > budget:
            end = start + max(1, budget // sorted_count[end - 1])
        idx = order[start:end]
        yield idx, _Chunk(problem, frames[idx], bones[idx], lo_flat[idx], count[idx], bone_index)
        start = end


class _TopMinima:
    """Streams a grid profile (one frequency after another) and keeps, per problem, the `m` lowest
    local minima (value <= both grid neighbours): no (frequencies x problems) array is kept."""

    def __init__(self, shape, m: int):
        self.vals = np.full((m,) + tuple(shape), np.inf)
        self.ks = np.zeros((m,) + tuple(shape), dtype=int)
        self.before = np.full(shape, np.inf)  # value at k - 2
        self.last = None  # value at k - 1
        self.k = 0

    def _offer(self, val, k):
        worst = np.argmax(self.vals, axis=0)[None]
        worst_val = np.take_along_axis(self.vals, worst, 0)[0]
        replace = val < worst_val
        if replace.any():
            worst_k = np.take_along_axis(self.ks, worst, 0)[0]
            np.put_along_axis(self.vals, worst, np.where(replace, val, worst_val)[None], 0)
            np.put_along_axis(self.ks, worst, np.where(replace, k, worst_k)[None], 0)

    def push(self, rows):
        for v in rows:
            if self.last is not None:
                is_min = (self.last <= self.before) & (self.last <= v)
                self._offer(np.where(is_min, self.last, np.inf), self.k - 1)
                self.before = self.last
            self.last = v
            self.k += 1

    def result(self):
        """(grid indices, values), each (m, ...), best first; missing minima repeat the best."""
        if self.last is not None:
            self._offer(np.where(self.last <= self.before, self.last, np.inf), self.k - 1)
            self.last = None
        order = np.argsort(self.vals, axis=0, kind="stable")
        vals = np.take_along_axis(self.vals, order, 0)
        ks = np.take_along_axis(self.ks, order, 0)
        missing = ~np.isfinite(vals)
        ks = np.where(missing, ks[:1], ks)
        vals = np.where(missing, vals[:1], vals)
        return ks, vals


def _golden(fun, lo, hi, steps, best_x, best_f):
    """Batched golden-section minimisation of fun on [lo, hi], keeping the best point seen."""
    x1 = hi - _INV_PHI * (hi - lo)
    x2 = lo + _INV_PHI * (hi - lo)
    f1, f2 = fun(x1), fun(x2)
    for x, f in ((x1, f1), (x2, f2)):
        better = f < best_f
        best_x, best_f = np.where(better, x, best_x), np.where(better, f, best_f)
    for _ in range(steps):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        new = np.where(left, hi - _INV_PHI * (hi - lo), lo + _INV_PHI * (hi - lo))
        fn = fun(new)
        x1, x2 = np.where(left, new, x2), np.where(left, x1, new)
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        better = fn < best_f
        best_x, best_f = np.where(better, new, best_x), np.where(better, fn, best_f)
    return best_x, best_f


# =========================================================================== pass 1: grid + refine
def frequency_grid(options: PhaseOptions) -> np.ndarray:
    """Candidate frequencies of the grid search, log-spaced over [min_frequency, max_frequency]."""
    return np.geomspace(options.min_frequency, options.max_frequency, options.frequency_grid)


def _grid_minima(problem: PhaseProblem, grid: np.ndarray, m: int, block_elements: int = 1 << 18):
    """The m best local minima over the grid of the SSE per (frame, active bone), from running sums:
    (grid indices, values), each (m, F, active bones).

    Window sums of the data times the global-time basis sin(w tau), cos(w tau) come from running
    sums: O(frames) per frequency, whatever the window lengths (the SSE does not depend on where
    t = 0 is, so the global time basis gives the same profile as the local one)."""
    cols = np.flatnonzero(problem.active)
    y = problem.filtered[:, cols]
    frames, bones = y.shape
    lo, hi = problem.window_bounds()
    lo, hi = lo[:, cols], hi[:, cols]
    n = (hi - lo).astype(float)

    def window_sum(values):  # (K, F, Bc) or (K, F, 1) -> window sums (K, F, Bc)
        cs = np.zeros((values.shape[0], frames + 1, values.shape[2]))
        np.cumsum(values, axis=1, out=cs[:, 1:])
        if values.shape[2] == 1:
            cs = cs[:, :, 0]
            return cs[:, hi] - cs[:, lo]
        return (np.take_along_axis(cs, np.broadcast_to(hi, (len(cs),) + hi.shape), 1)
                - np.take_along_axis(cs, np.broadcast_to(lo, (len(cs),) + lo.shape), 1))

    y1 = window_sum(y[None])[0]
    yy = window_sum((y * y)[None])[0]
    tau = np.arange(frames) / problem.fps
    amax, blo, bhi = problem.amp_max[cols], problem.offset_lo[cols], problem.offset_hi[cols]
    top = _TopMinima(y.shape, m)
    per = max(1, block_elements // max(y.size, 1))
    for k0 in range(0, len(grid), per):
        block = grid[k0:k0 + per]
        arg = TWO_PI * block[:, None, None] * tau[None, :, None]  # (K, F, 1)
        s, c = np.sin(arg), np.cos(arg)
        ss = window_sum(s * s)
        top.push(_profile_solve(ss, window_sum(s * c), n - ss, window_sum(s), window_sum(c), n,
                                window_sum(y * s), window_sum(y * c), y1, yy, amax, blo, bhi)[3])
    return top.result()


def _refine(chunk: _Chunk, grid: np.ndarray, ks: np.ndarray, vals: np.ndarray, steps: int, start=None,
            ratio: float = 1.05):
    """Golden-section refinement around grid minima `ks` (candidates, N) with SSE `vals` between
    their grid neighbours (and around `start` frequencies, if given, in [start / ratio, start *
    ratio]); returns the best frequency found per problem."""
    k_count = len(grid)
    x0 = grid[ks]
    lo = grid[np.maximum(ks - 1, 0)]
    hi = grid[np.minimum(ks + 1, k_count - 1)]
    f0 = vals
    if start is not None:
        x0 = np.vstack([x0, start[None]])
        lo = np.vstack([lo, np.maximum(start / ratio, grid[0])[None]])
        hi = np.vstack([hi, np.minimum(start * ratio, grid[-1])[None]])
        f0 = np.vstack([f0, chunk.sse(start)[None]])
    x, f = _golden(chunk.sse, lo, hi, steps, x0, f0)
    pick = np.argmin(f, axis=0)
    return x[pick, np.arange(x.shape[1])]


def _empty_params(shape) -> CurveParams:
    return CurveParams(np.zeros(shape), np.zeros(shape), np.zeros(shape), np.zeros(shape))


def _store(params: CurveParams, chunk: _Chunk, cols, a, c, freq, off):
    cp = CurveParams.from_linear(a, c, freq, off)
    f, b = chunk.frame, cols[chunk.bone]
    params.amplitude[f, b] = cp.amplitude
    params.frequency[f, b] = cp.frequency
    params.shift[f, b] = cp.shift
    params.offset[f, b] = cp.offset


def fit_pass1(problem: PhaseProblem) -> CurveParams:
    """Bounded sinusoid fit per frame without the continuity term (grid, then golden section)."""
    opts = problem.options
    params = _empty_params(problem.filtered.shape)
    cols = np.flatnonzero(problem.active)
    if len(cols) == 0:
        return params
    grid = frequency_grid(opts)
    ks, vals = _grid_minima(problem, grid, opts.refine_candidates)
    ks, vals = ks.reshape(len(ks), -1), vals.reshape(len(vals), -1)
    for idx, chunk in _iter_chunks(problem):
        freq = _refine(chunk, grid, ks[:, idx], vals[:, idx], opts.refine_steps)
        a, c, off, _ = chunk.solve(freq)
        _store(params, chunk, cols, a, c, freq, off)
    return params


# =========================================================================== pass 2: continuity
def _neighbour_mean(problem: PhaseProblem, chunk: _Chunk, ref: CurveParams, cols):
    """Weighted mean g_bar of the neighbours' curves on the chunk's windows, and the weight sum."""
    offsets, weights = problem.continuity_weights()
    acc = np.zeros_like(chunk.y)
    wsum = np.zeros(len(chunk.frame))
    for k, w in zip(offsets, weights):
        m = chunk.frame + k
        valid = (m >= 0) & (m < problem.frames)
        if not valid.any():
            continue
        mc = np.clip(m, 0, problem.frames - 1)
        b = cols[chunk.bone]
        g = chunk.curve(ref.amplitude[mc, b], ref.frequency[mc, b], ref.shift[mc, b], ref.offset[mc, b],
                        lag=k / problem.fps)
        wv = w * valid
        acc += wv[:, None] * g
        wsum += wv
    with np.errstate(invalid="ignore", divide="ignore"):
        gbar = np.where(wsum[:, None] > 0, acc / wsum[:, None], 0.0) * chunk.maskf
    return gbar, wsum


def fit_continuity(problem: PhaseProblem, ref: CurveParams, start: CurveParams | None = None) -> CurveParams:
    """The fit with the continuity term against the reference curves `ref` (usually pass 1).

    Minimises mean (y - f)^2 + lambda sum_k w_k mean (f - g_k)^2 / sum_k w_k as the bounded fit of
    z = (y + lambda g_bar) / (1 + lambda): the whole frequency grid plus the start frequency, then
    golden section around the best; never returns a worse objective than `start` (default ref)."""
    opts = problem.options
    start = ref if start is None else start
    params = start.copy()
    cols = np.flatnonzero(problem.active)
    lam = float(opts.continuity_weight)
    if len(cols) == 0 or lam <= 0 or problem.pad <= 1:
        return params
    grid = frequency_grid(opts)
    ratio = grid[1] / grid[0] if len(grid) > 1 else 1.05
    for idx, chunk in _iter_chunks(problem):
        f, b = chunk.frame, cols[chunk.bone]
        gbar, wsum = _neighbour_mean(problem, chunk, ref, cols)
        lam_eff = np.where(wsum > 0, lam, 0.0)
        chunk.set_target((chunk.y + lam_eff[:, None] * gbar) / (1.0 + lam_eff[:, None]))
        ks, vals = chunk.grid_minima(grid, opts.refine_candidates)
        freq = _refine(chunk, grid, ks, vals, opts.refine_steps, start=start.frequency[f, b], ratio=ratio)
        a, c, off, _ = chunk.solve(freq)
        _store(params, chunk, cols, a, c, freq, off)
    return params


def fit_curves(problem: PhaseProblem) -> tuple[CurveParams, CurveParams]:
    """(pass-1 curves, final curves with the continuity term)."""
    first = fit_pass1(problem)
    final = first
    for _ in range(max(problem.options.continuity_passes, 0)):
        final = fit_continuity(problem, final)
    return first, final


def evaluate(problem: PhaseProblem, params: CurveParams, ref: CurveParams | None = None):
    """(data RMSE, objective) per frame and bone for `params`; the objective includes the continuity
    term against `ref` when given (mean (y - f)^2 + lambda * weighted mean (f - g_k)^2)."""
    rmse = np.zeros(problem.filtered.shape)
    objective = np.zeros(problem.filtered.shape)
    cols = np.flatnonzero(problem.active)
    lam = float(problem.options.continuity_weight)
    offsets, weights = problem.continuity_weights()
    for idx, chunk in _iter_chunks(problem):
        f, b = chunk.frame, cols[chunk.bone]
        fit = chunk.curve(params.amplitude[f, b], params.frequency[f, b], params.shift[f, b], params.offset[f, b])
        mse = (((chunk.y - fit) * chunk.maskf) ** 2).sum(1) / chunk.count
        rmse[f, b] = np.sqrt(mse)
        penalty = np.zeros_like(mse)
        if ref is not None and lam > 0 and problem.pad > 1:
            wsum = np.zeros_like(mse)
            for k, w in zip(offsets, weights):
                m = f + k
                valid = (m >= 0) & (m < problem.frames)
                mc = np.clip(m, 0, problem.frames - 1)
                g = chunk.curve(ref.amplitude[mc, b], ref.frequency[mc, b], ref.shift[mc, b], ref.offset[mc, b],
                                lag=k / problem.fps)
                penalty += w * valid * (((fit - g) * chunk.maskf) ** 2).sum(1) / chunk.count
                wsum += w * valid
            penalty = np.where(wsum > 0, lam * penalty / np.maximum(wsum, 1e-300), 0.0)
        objective[f, b] = mse + penalty
    return rmse, objective


# =========================================================================== steps 6 to 8
def _window_max(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max(x[lo:hi]) per frame and column (sparse table, O(F log F))."""
    frames = x.shape[0]
    table = [x]
    span = 1
    while 2 * span <= frames:
        prev = table[-1]
        nxt = prev.copy()
        nxt[: frames - span] = np.maximum(prev[: frames - span], prev[span:])
        table.append(nxt)
        span *= 2
    table = np.stack(table)
    length = np.maximum(hi - lo, 1)
    level = np.floor(np.log2(length)).astype(int)
    cols = np.broadcast_to(np.arange(x.shape[1]), lo.shape)
    left = table[level, lo, cols]
    right = table[level, np.maximum(hi - (1 << level), lo), cols]
    return np.maximum(left, right)


def _gaussian_variable(x: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Gaussian smoothing along axis 0 with a per-sample radius (sigma = radius / 3), edge-renormalised."""
    frames = x.shape[0]
    radius = np.maximum(radius.astype(int), 0)
    top = int(radius.max()) if radius.size else 0
    num = x.copy()
    den = np.ones_like(x)
    sigma = np.maximum(radius / 3.0, 1e-9)
    for k in range(1, top + 1):
        w = np.where(radius >= k, np.exp(-0.5 * (k / sigma) ** 2), 0.0)
        for sign in (-1, 1):
            src = np.arange(frames) + sign * k
            valid = ((src >= 0) & (src < frames))[:, None]
            wv = w * valid
            num += wv * x[np.clip(src, 0, frames - 1)]
            den += wv
    return num / den


def finish(problem: PhaseProblem, params: CurveParams) -> PhaseResult:
    """Steps 6 to 8: phase, amplitude, post-filter, phase vectors."""
    opts = problem.options
    fps = problem.fps
    shape = problem.filtered.shape
    active = problem.active
    phase = np.zeros(shape)
    amplitude = np.zeros(shape)
    frequency = np.where(active, params.frequency, 0.0)
    if active.any():
        cols = np.flatnonzero(active)
        amp = params.amplitude[:, cols]
        period_radius = np.rint(0.5 * fps / np.maximum(params.frequency[:, cols], 1e-9))
        amp = _gaussian_variable(amp, period_radius)
        lo, hi = problem.window_bounds()
        vmax = _window_max(problem.speeds[:, cols], lo[:, cols], hi[:, cols])
        amp = amp * vmax
        raw = params.phase[:, cols]
        b_coef, a_coef = butter_lowpass(opts.filter_order, opts.cutoff_hz, fps)
        sin_f = filtfilt(b_coef, a_coef, np.sin(TWO_PI * raw), axis=0)
        cos_f = filtfilt(b_coef, a_coef, np.cos(TWO_PI * raw), axis=0)
        phase[:, cols] = np.mod(np.arctan2(sin_f, cos_f) / TWO_PI, 1.0)
        amplitude[:, cols] = np.maximum(filtfilt(b_coef, a_coef, amp, axis=0), 0.0)
    phase = np.where(phase >= 1.0, 0.0, phase)
    vectors = amplitude[..., None] * np.stack([np.sin(TWO_PI * phase), np.cos(TWO_PI * phase)], axis=-1)
    rmse, _ = evaluate(problem, params)
    fit_rmse = np.where(active, rmse.mean(axis=0), 0.0)
    return PhaseResult(phase=phase, amplitude=amplitude, frequency=frequency, vectors=vectors,
                       filtered=problem.filtered, window=problem.window, fit_rmse=fit_rmse,
                       notes=list(problem.notes), bone_names=list(problem.bone_names), fps=fps, params=params)


def fit_local_phases(contacts, fps: float, speeds=None, bone_names=None, options: PhaseOptions | None = None,
                     name: str | None = None) -> PhaseResult:
    """Local phases of each contact bone from its binary contact signal (frames, bones).

    `speeds` (frames, bones) in m/s scale the amplitudes (None: 1). Raises CourtsideError for clips
    too short, NaN / inf input, or mismatched shapes; constant contact signals give phase 0 and
    amplitude 0 and a line in `notes`.
    """
    problem = prepare(contacts, fps, speeds=speeds, bone_names=bone_names, options=options, name=name)
    _, final = fit_curves(problem)
    return finish(problem, final)
