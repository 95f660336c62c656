"""Signal processing for the motion engine, in pure numpy (Blender ships without scipy).

- `butter_lowpass`: digital Butterworth low-pass, bilinear transform with pre-warping; the same
  coefficients as `scipy.signal.butter(order, cutoff, fs=fps)`.
- `lfilter`, `lfilter_zi`, `filtfilt`: the direct form II transposed IIR filter and scipy's
  zero-phase forward-backward filter with its defaults (padtype 'odd', padlen 3 * max(len(a), len(b)),
  initial conditions from `lfilter_zi` scaled by the first sample of each pass).
- `gaussian_smooth`, `moving_window_mean_std`: edge-truncated, renormalised moving windows.

Everything works along one axis and is vectorised over all the others (many channels at once).

How `lfilter` avoids a Python loop over samples, exactly: the filter is the linear state-space
system z[n+1] = P z[n] + q x[n], y[n] = z0[n] + b0 x[n]. Cut the signal into blocks of L samples.
Inside a block the output is (impulse-response Toeplitz matrix) @ (block input) plus (observability
matrix) @ (state at the block start), and the state at the next block start is P^L z + Q @ x. So the
forced responses of all blocks are one batched matrix product, and only the m-dimensional states
(m = filter order) are carried block to block: N / L tiny steps instead of N. This is the same
linear map as the sample recursion (differences are float rounding, ~1e-15 relative).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .errors import CourtsideError


class SignalLengthError(CourtsideError, ValueError):
    """A signal too short for the requested filter (both a CourtsideError and a ValueError)."""


# --------------------------------------------------------------------------- Butterworth design
def butter_lowpass(order: int, cutoff_hz: float, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of a digital Butterworth low-pass of `order` with -3 dB at `cutoff_hz`, sampled at `fps`.

    Analog prototype poles exp(i*pi*(2k + order - 1) / (2 order)) on the left half circle, pre-warped
    cutoff 2 fs tan(pi fc / fs), bilinear transform s = 2 fs (z - 1) / (z + 1): the N zeros land at
    z = -1 and the gain is set so that the filter is exact scipy.signal.butter(order, cutoff_hz, fs=fps).
    """
    order = int(order)
    if order < 1:
        raise ValueError(f"Butterworth order must be at least 1, got {order}")
    fps = float(fps)
    cutoff_hz = float(cutoff_hz)
    nyquist = fps / 2.0
    if not (0.0 < cutoff_hz < nyquist):
        raise CourtsideError(f"low-pass cutoff {cutoff_hz:g} Hz must lie between 0 and the Nyquist "
                             f"frequency {nyquist:g} Hz of {fps:g} fps")
    # scipy normalises to fs = 2 (Wn = cutoff / nyquist) and pre-warps there.
    wn = cutoff_hz / nyquist
    fs = 2.0
    warped = 2.0 * fs * math.tan(math.pi * wn / fs)
    k = np.arange(-order + 1, order, 2)
    poles = -np.exp(1j * np.pi * k / (2 * order)) * warped  # analog prototype scaled to `warped`
    gain = warped ** order
    fs2 = 2.0 * fs
    zpoles = (fs2 + poles) / (fs2 - poles)
    zgain = gain * np.real(1.0 / np.prod(fs2 - poles))
    b = zgain * _binomial_row(order)  # poly of `order` zeros at z = -1
    a = np.real(np.poly(zpoles))
    return b.astype(float), a.astype(float)


def _binomial_row(n: int) -> np.ndarray:
    return np.array([math.comb(n, i) for i in range(n + 1)], dtype=float)


# --------------------------------------------------------------------------- IIR filtering
def _normalise_ba(b, a) -> tuple[np.ndarray, np.ndarray]:
    b = np.atleast_1d(np.asarray(b, dtype=float))
    a = np.atleast_1d(np.asarray(a, dtype=float))
    if b.ndim != 1 or a.ndim != 1 or len(b) == 0 or len(a) == 0:
        raise ValueError("filter coefficients b and a must be non-empty 1-D sequences")
    if a[0] == 0.0:
        raise ValueError("the leading denominator coefficient a[0] must not be zero")
    n = max(len(a), len(b))
    b = np.concatenate([b, np.zeros(n - len(b))]) / a[0]
    a = np.concatenate([a, np.zeros(n - len(a))]) / a[0]
    return b, a


def lfilter_zi(b, a) -> np.ndarray:
    """Steady-state initial delays of `lfilter` for a unit step input (scipy.signal.lfilter_zi)."""
    b, a = _normalise_ba(b, a)
    m = len(a) - 1
    if m == 0:
        return np.zeros(0)
    companion = np.zeros((m, m))
    companion[0] = -a[1:]
    companion[1:, :-1] = np.eye(m - 1)
    i_minus_a = np.eye(m) - companion.T
    rhs = b[1:] - a[1:] * b[0]
    return np.linalg.solve(i_minus_a, rhs)


def _state_space(b: np.ndarray, a: np.ndarray):
    """DF-II-T as z[n+1] = P z[n] + q x[n], y[n] = z[n][0] + d x[n]."""
    m = len(a) - 1
    p = np.zeros((m, m))
    p[:, 0] = -a[1:]
    p[np.arange(m - 1), np.arange(1, m)] = 1.0
    q = b[1:] - a[1:] * b[0]
    return p, q, b[0]


def _block_matrices(p, q, d, length):
    """Observability O (L, m), Toeplitz T (L, L), block state map P^L, input-to-state Q (m, L)."""
    m = len(q)
    obs = np.zeros((length, m))  # row k: first row of P^k (output seen from the start state)
    powers_q = np.zeros((length, m))  # row k: P^k q
    impulse = np.zeros(length)  # h[0] = d, h[k] = (P^(k-1) q)[0]
    impulse[0] = d
    power = np.eye(m)
    vec = q.copy()
    for k in range(length):
        obs[k] = power[0]
        powers_q[k] = vec
        if k + 1 < length:
            impulse[k + 1] = vec[0]
        power = power @ p
        vec = p @ vec
    idx = np.arange(length)
    lag = idx[:, None] - idx[None, :]
    toeplitz = np.where(lag >= 0, impulse[np.clip(lag, 0, None)], 0.0)
    state_in = powers_q[::-1].T  # column j: P^(L-1-j) q
    return obs, toeplitz, power, state_in


_BLOCK = 128


@functools.lru_cache(maxsize=64)
def _cached_blocks(b: tuple, a: tuple, length: int):
    p, q, d = _state_space(np.array(b), np.array(a))
    mats = _block_matrices(p, q, d, length)
    for mat in mats:
        mat.setflags(write=False)
    return mats


def lfilter(b, a, x, zi=None, axis: int = 0):
    """IIR filter along `axis` (direct form II transposed), like scipy.signal.lfilter.

    Returns y, or (y, zf) when initial delays `zi` are given (shape of x with `axis` of length
    max(len(a), len(b)) - 1; anything that broadcasts to it is accepted).
    """
    b, a = _normalise_ba(b, a)
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        raise ValueError("lfilter needs at least a 1-D signal")
    axis = axis % x.ndim
    xm = np.moveaxis(x, axis, 0)
    shape = xm.shape
    n = shape[0]
    flat = xm.reshape(n, -1)
    channels = flat.shape[1]
    m = len(a) - 1
    if zi is not None:
        zi_arr = np.asarray(zi, dtype=float)
        zshape = list(x.shape)
        zshape[axis] = m
        if zi_arr.ndim == 1 and x.ndim > 1 and len(zi_arr) == m:  # one delay vector for every channel
            zi_arr = zi_arr.reshape([m if k == axis else 1 for k in range(x.ndim)])
        try:
            zi_full = np.broadcast_to(zi_arr, zshape)
        except ValueError:
            raise ValueError(f"zi has shape {zi_arr.shape}; lfilter needs {tuple(zshape)} "
                             f"(the signal's shape with axis {axis} of length {m})") from None
        state = np.moveaxis(zi_full, axis, 0).reshape(m, channels).copy()
    else:
        state = np.zeros((m, channels))
    if m == 0:
        y = b[0] * flat
    elif n == 0:
        y = flat.copy()
    else:
        p, q, _ = _state_space(b, a)
        length = min(_BLOCK, n)
        obs, toeplitz, p_block, q_block = _cached_blocks(tuple(b), tuple(a), length)
        full = n // length
        y = np.empty_like(flat)
        if full:
            # (L, blocks * channels): every block's zero-state response in one matrix product.
            blocks = flat[: full * length].reshape(full, length, channels).transpose(1, 0, 2)
            blocks = blocks.reshape(length, full * channels)
            forced = toeplitz @ blocks
            drive = (q_block @ blocks).reshape(m, full, channels)  # their contribution to the next state
            starts = np.empty((m, full, channels))
            for k in range(full):
                starts[:, k] = state
                state = p_block @ state + drive[:, k]
            out = forced + obs @ starts.reshape(m, full * channels)
            y[: full * length] = out.reshape(length, full, channels).transpose(1, 0, 2).reshape(-1, channels)
        rest = n - full * length
        if rest:
            xr = flat[full * length:]
            y[full * length:] = toeplitz[:rest, :rest] @ xr + obs[:rest] @ state
            # state after `rest` samples: P^rest z + sum_j P^(rest-1-j) q x_j
            state = np.linalg.matrix_power(p, rest) @ state + q_block[:, length - rest:] @ xr
    y = np.moveaxis(y.reshape(shape), 0, axis)
    if zi is None:
        return y
    zf = np.moveaxis(state.reshape((m,) + shape[1:]), 0, axis)
    return y, zf


def filtfilt(b, a, x, axis: int = 0, padtype: str | None = "odd", padlen: int | None = None):
    """Zero-phase forward-backward filter, equal to scipy.signal.filtfilt(b, a, x, axis=axis) (method 'pad').

    The signal is extended by `padlen` samples at both ends (odd reflection by default), filtered
    forward with initial delays lfilter_zi * first sample, then backward likewise, and cut back.
    """
    b_n, a_n = _normalise_ba(b, a)
    x = np.asarray(x, dtype=float)
    axis = axis % x.ndim
    ntaps = max(len(np.atleast_1d(a)), len(np.atleast_1d(b)))
    if padtype not in ("odd", "even", "constant", None):
        raise ValueError(f"unknown padtype {padtype!r} (odd, even, constant or None)")
    if padtype is None:
        padlen = 0
    edge = 3 * ntaps if padlen is None else int(padlen)
    n = x.shape[axis]
    if n <= edge:
        raise SignalLengthError(f"the signal has {n} samples along axis {axis}; zero-phase filtering with "
                                f"padlen {edge} needs at least {edge + 1}")
    xm = np.moveaxis(x, axis, 0)
    if edge > 0:
        first, last = xm[:1], xm[-1:]
        left = xm[edge:0:-1]
        right = xm[-2:-(edge + 2):-1]
        if padtype == "odd":
            ext = np.concatenate([2 * first - left, xm, 2 * last - right])
        elif padtype == "even":
            ext = np.concatenate([left, xm, right])
        else:
            ext = np.concatenate([np.repeat(first, edge, 0), xm, np.repeat(last, edge, 0)])
    else:
        ext = xm
    zi = lfilter_zi(b_n, a_n)
    zshape = (len(zi),) + (1,) * (ext.ndim - 1)
    zi = zi.reshape(zshape)
    y, _ = lfilter(b_n, a_n, ext, zi=zi * ext[:1], axis=0)
    y, _ = lfilter(b_n, a_n, y[::-1], zi=zi * y[-1:], axis=0)
    y = y[::-1]
    if edge > 0:
        y = y[edge:-edge]
    return np.moveaxis(np.ascontiguousarray(y), 0, axis)


# --------------------------------------------------------------------------- moving windows
def gaussian_kernel(radius: int, sigma: float | None = None) -> np.ndarray:
    """Unnormalised Gaussian weights at offsets -radius..radius (sigma defaults to radius / 3)."""
    radius = int(radius)
    if radius <= 0:
        return np.ones(1)
    sigma = radius / 3.0 if sigma is None else float(sigma)
    k = np.arange(-radius, radius + 1, dtype=float)
    return np.exp(-0.5 * (k / sigma) ** 2)


def gaussian_smooth(x, radius: int, axis: int = 0, sigma: float | None = None) -> np.ndarray:
    """Gaussian moving average over +-`radius` samples (sigma = radius / 3 unless given).

    Edges: the kernel is cut to the samples that exist and renormalised, so a constant stays exactly
    constant and nothing is padded in.
    """
    x = np.asarray(x, dtype=float)
    radius = int(round(radius))
    if radius <= 0 or x.shape[axis] == 0:
        return x.copy()
    xm = np.moveaxis(x, axis, 0)
    n = xm.shape[0]
    weights = gaussian_kernel(radius, sigma)
    num = np.zeros_like(xm)
    den = np.zeros(n)
    for offset, w in zip(range(-radius, radius + 1), weights):
        lo, hi = max(0, -offset), min(n, n - offset)  # target rows whose source row + offset exists
        if lo >= hi:
            continue
        num[lo:hi] += w * xm[lo + offset:hi + offset]
        den[lo:hi] += w
    out = num / den.reshape((n,) + (1,) * (xm.ndim - 1))
    return np.moveaxis(out, 0, axis)


def window_bounds(n: int, half_window):
    """First and one-past-last sample of the windows i - h .. i + h cut to 0 .. n - 1."""
    i = np.arange(n)
    h = np.asarray(half_window)
    if h.ndim:
        i = i.reshape((n,) + (1,) * (h.ndim - 1))
    lo = np.clip(i - h, 0, n)
    hi = np.clip(i + h + 1, 0, n)
    return lo, hi


def moving_window_mean_std(x, half_window, axis: int = 0, zero_std_to_one: bool = True):
    """(mean, std) over the windows i - h .. i + h (cut at the ends), population std.

    `half_window` is one integer or an array of integers broadcasting against x (per sample and
    channel). With `zero_std_to_one`, windows without variation get std 1 (so (x - mean) / std is 0
    there, as the local normalisation wants); "without variation" is judged with a tolerance, since
    running sums leave ~1e-16 of rounding in place of an exact zero.
    """
    x = np.asarray(x, dtype=float)
    xm = np.moveaxis(x, axis, 0)
    n = xm.shape[0]
    h = np.asarray(half_window)
    if h.ndim:
        h = np.moveaxis(np.broadcast_to(h, x.shape), axis, 0)
    h = np.maximum(np.round(h).astype(int), 0)
    centre = xm.mean(axis=0, keepdims=True) if n else 0.0
    d = xm - centre
    zeros = np.zeros((1,) + xm.shape[1:])
    c1 = np.concatenate([zeros, np.cumsum(d, axis=0)])
    c2 = np.concatenate([zeros, np.cumsum(d * d, axis=0)])
    lo, hi = window_bounds(n, h)
    if lo.ndim == 1:
        lo, hi = (v.reshape((n,) + (1,) * (xm.ndim - 1)) for v in (lo, hi))
    lo = np.broadcast_to(lo, xm.shape)
    hi = np.broadcast_to(hi, xm.shape)
    count = (hi - lo).astype(float)
    s1 = np.take_along_axis(c1, hi, 0) - np.take_along_axis(c1, lo, 0)
    s2 = np.take_along_axis(c2, hi, 0) - np.take_along_axis(c2, lo, 0)
    mean_d = s1 / count
    var = np.maximum(s2 / count - mean_d ** 2, 0.0)
    # Running sums leave rounding of about eps * n / count * scale^2 in var where it should be 0.
    scale = np.abs(d).max(axis=0, keepdims=True) if n else np.zeros_like(var)
    tiny = var <= 1e-13 * (n / count) * scale * scale
    std = np.sqrt(var)
    if zero_std_to_one:
        std = np.where(tiny, 1.0, std)
    else:
        std = np.where(tiny, 0.0, std)
    mean = mean_d + centre
    return np.moveaxis(mean, 0, axis), np.moveaxis(std, 0, axis)
