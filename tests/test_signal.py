"""addon.core.signal against scipy.signal (the reference) and explicit loops."""
import numpy as np
import pytest
import scipy.signal as ss

from addon.core.errors import CourtsideError
from addon.core.signal import (SignalLengthError, butter_lowpass, filtfilt, gaussian_smooth, lfilter, lfilter_zi,
                               moving_window_mean_std)

RNG = np.random.default_rng(20200704)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("cutoff,fps", [(4.0, 30.0), (4.0, 120.0), (0.5, 120.0), (10.0, 30.0), (14.5, 30.0),
                                        (4.0, 60.0), (1.0, 24.0)])
def test_butter_equals_scipy(order, cutoff, fps):
    b, a = butter_lowpass(order, cutoff, fps)
    b_ref, a_ref = ss.butter(order, cutoff, fs=fps)
    np.testing.assert_allclose(b, b_ref, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(a, a_ref, rtol=1e-10, atol=1e-13)


def test_butter_gain_at_cutoff_is_minus_3db():
    b, a = butter_lowpass(2, 4.0, 30.0)
    w, h = ss.freqz(b, a, worN=[4.0], fs=30.0)
    assert abs(abs(h[0]) - 1 / np.sqrt(2)) < 1e-9
    assert abs(np.polyval(b, 1.0) / np.polyval(a, 1.0) - 1.0) < 1e-12  # unit DC gain


def test_butter_rejects_bad_arguments():
    with pytest.raises(CourtsideError, match="Nyquist"):
        butter_lowpass(2, 4.0, 8.0)
    with pytest.raises(CourtsideError):
        butter_lowpass(2, 0.0, 30.0)
    with pytest.raises(ValueError):
        butter_lowpass(0, 4.0, 30.0)


@pytest.mark.parametrize("n", [1, 2, 5, 127, 128, 129, 300, 1000, 2049])
def test_lfilter_equals_scipy(n):
    b, a = ss.butter(2, 4.0, fs=30.0)
    x = RNG.normal(size=(n, 3))
    np.testing.assert_allclose(lfilter(b, a, x), ss.lfilter(b, a, x, axis=0), atol=1e-12)
    zi = RNG.normal(size=(2, 3))
    y, zf = lfilter(b, a, x, zi=zi)
    y_ref, zf_ref = ss.lfilter(b, a, x, axis=0, zi=zi)
    np.testing.assert_allclose(y, y_ref, atol=1e-12)
    np.testing.assert_allclose(zf, zf_ref, atol=1e-12)


def test_lfilter_general_coefficients_and_axes():
    x = RNG.normal(size=(4, 700, 2))
    cases = [([0.2, 0.3, 0.1, 0.05], [2.0, -0.4, 0.1]),  # a[0] != 1, len(b) > len(a)
             ([1.0, -0.5], [1.0]),  # FIR
             ([0.5], [1.0, -0.9]),  # one-pole IIR
             (*ss.butter(4, 2.0, fs=120.0),)]
    for b, a in cases:
        np.testing.assert_allclose(lfilter(b, a, x, axis=1), ss.lfilter(b, a, x, axis=1), atol=1e-11)
        m = max(len(a), len(b)) - 1
        zi = RNG.normal(size=(4, m, 2))
        y, zf = lfilter(b, a, x, zi=zi, axis=1)
        y_ref, zf_ref = ss.lfilter(b, a, x, axis=1, zi=zi)
        # Poles near z = 1 (2 Hz at 120 fps, 4th order) amplify random delays ~1000x: compare relative.
        tol = 1e-11 * max(1.0, np.abs(y_ref).max())
        np.testing.assert_allclose(y, y_ref, atol=tol)
        np.testing.assert_allclose(zf, zf_ref, atol=tol)


def test_lfilter_zi_equals_scipy():
    for order in (1, 2, 3, 4):
        b, a = ss.butter(order, 4.0, fs=30.0)
        np.testing.assert_allclose(lfilter_zi(b, a), ss.lfilter_zi(b, a), atol=1e-13)
    np.testing.assert_allclose(lfilter_zi([0.2, 0.3, 0.1], [2.0, -0.4]), ss.lfilter_zi([0.2, 0.3, 0.1], [2.0, -0.4]),
                               atol=1e-13)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_filtfilt_equals_scipy_short_and_long(order):
    b, a = ss.butter(order, 4.0, fs=30.0)
    padlen = 3 * max(len(a), len(b))
    for n in (padlen + 1, padlen + 2, padlen + 7, 50, 129, 1000, 5000):
        x = RNG.normal(size=(n, 5)).cumsum(axis=0)  # a drifting signal exercises the end conditions
        np.testing.assert_allclose(filtfilt(b, a, x), ss.filtfilt(b, a, x, axis=0), atol=1e-9, rtol=1e-9)


def test_filtfilt_multichannel_any_axis_and_padtypes():
    b, a = butter_lowpass(2, 4.0, 30.0)
    x = RNG.normal(size=(3, 400, 4))
    np.testing.assert_allclose(filtfilt(b, a, x, axis=1), ss.filtfilt(b, a, x, axis=1), atol=1e-12)
    np.testing.assert_allclose(filtfilt(b, a, x, axis=-1 % 3 - 1), ss.filtfilt(b, a, x, axis=1), atol=1e-12)
    y = RNG.normal(size=(300, 2))
    for padtype in ("odd", "even", "constant", None):
        np.testing.assert_allclose(filtfilt(b, a, y, padtype=padtype), ss.filtfilt(b, a, y, axis=0, padtype=padtype),
                                   atol=1e-12)
    np.testing.assert_allclose(filtfilt(b, a, y, padlen=40), ss.filtfilt(b, a, y, axis=0, padlen=40), atol=1e-12)
    np.testing.assert_allclose(filtfilt(b, a, y[:, 0]), ss.filtfilt(b, a, y[:, 0]), atol=1e-12)


def test_filtfilt_error_for_short_signals():
    b, a = butter_lowpass(2, 4.0, 30.0)
    filtfilt(b, a, np.ones(10))  # padlen 9: 10 samples are enough
    with pytest.raises(SignalLengthError, match="needs at least 10") as info:
        filtfilt(b, a, np.ones((9, 3)))
    assert isinstance(info.value, ValueError) and isinstance(info.value, CourtsideError)


def _gaussian_reference(x, radius, sigma):
    """Explicit per-sample loop: truncated, renormalised Gaussian."""
    out = np.empty_like(x)
    n = len(x)
    for i in range(n):
        lo, hi = max(0, i - radius), min(n, i + radius + 1)
        k = np.arange(lo, hi) - i
        w = np.exp(-0.5 * (k / sigma) ** 2)
        out[i] = (w[:, None] * x[lo:hi]).sum(0) / w.sum()
    return out


def test_gaussian_smooth_against_loop():
    x = RNG.normal(size=(200, 3))
    for radius in (1, 5, 30, 250):
        np.testing.assert_allclose(gaussian_smooth(x, radius), _gaussian_reference(x, radius, radius / 3), atol=1e-12)
    np.testing.assert_allclose(gaussian_smooth(x, 7, sigma=2.0), _gaussian_reference(x, 7, 2.0), atol=1e-12)
    np.testing.assert_allclose(gaussian_smooth(x.T, 5, axis=1), _gaussian_reference(x, 5, 5 / 3).T, atol=1e-12)
    np.testing.assert_array_equal(gaussian_smooth(x, 0), x)
    np.testing.assert_allclose(gaussian_smooth(np.full((50, 2), 3.5), 20), 3.5, atol=1e-12)  # edges keep constants


def test_moving_window_mean_std_against_loop():
    x = (RNG.random((300, 4)) < 0.3).astype(float)
    x[:80, 1] = 1.0  # constant stretch: std 0 -> 1
    for h in (1, 15, 60):
        mean, std = moving_window_mean_std(x, h)
        for i in (0, 3, 79, 150, 299):
            win = x[max(0, i - h):i + h + 1]
            np.testing.assert_allclose(mean[i], win.mean(0), atol=1e-12)
            ref = win.std(0)
            np.testing.assert_allclose(std[i], np.where(ref < 1e-9, 1.0, ref), atol=1e-12)
    mean, std = moving_window_mean_std(x, 15)
    assert np.all(std[:60, 1] == 1.0)
    np.testing.assert_allclose(mean[:60, 1], 1.0, atol=1e-12)
    raw_std = moving_window_mean_std(x, 15, zero_std_to_one=False)[1]
    assert np.all(raw_std[:60, 1] == 0.0)
    # per-sample half windows, and another axis
    h = RNG.integers(0, 20, size=x.shape)
    mean, std = moving_window_mean_std(x, h)
    i, b = 123, 2
    win = x[max(0, i - h[i, b]):i + h[i, b] + 1, b]
    assert abs(mean[i, b] - win.mean()) < 1e-12
    np.testing.assert_allclose(moving_window_mean_std(x.T, 15, axis=1)[0], moving_window_mean_std(x, 15)[0].T)
