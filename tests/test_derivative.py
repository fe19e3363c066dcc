"""The Savitzky-Golay derivative that the lever-arm terms take (armtrack.fusion.derivative), against
scipy.signal's savgol_filter (the peer it stands in for, numpy alone, so that fuse does not wait a
second for scipy.signal's import): the same values to the bit, whole or cut into blocks anyhow."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import savgol_filter

from armtrack.fusion.derivative import DerivativeStream, nominal_interval, savgol_window
from armtrack.fusion.lever_arm import angular_acceleration


def _rates(n: int, dt: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt + rng.normal(0.0, dt * 1e-3, n)  # jitter: the nominal interval is a median
    s = np.arange(n)[:, None] * dt
    x = np.sin(2.0 * np.pi * s * np.array([0.7, 1.9, 3.1])) * 4.0 + rng.normal(0.0, 0.05, (n, 3))
    return np.sort(t), x


@pytest.mark.parametrize("window_s, polyorder, dt", [(0.16, 3, 0.005), (0.16, 4, 0.01), (0.03, 3, 0.0025),
                                                     (0.1, 2, 1 / 128)])
def test_whole_recording_is_savgol_filter(window_s, polyorder, dt):
    t, x = _rates(2000, dt, seed=1)
    window, d = savgol_window(t, window_s, polyorder)
    assert d == nominal_interval(t)
    want = savgol_filter(x, window, polyorder, deriv=1, delta=d, axis=0)
    got = angular_acceleration(t, x, window_s, polyorder)
    assert np.array_equal(got, want)  # to the bit: its convolution's and its edge fits' sums


def test_any_blocks_give_the_same_bits():
    t, x = _rates(3000, 0.005, seed=2)
    whole = angular_acceleration(t, x)
    rng = np.random.default_rng(3)
    for sizes in ([1] * 40 + [3000], [257] * 12, [17, 2, 1000, 31, 5], list(rng.integers(1, 400, 30))):
        d = DerivativeStream(0.16, 3)
        ends = np.minimum(np.cumsum(sizes), len(t))
        parts = [d.push(t[a:b], x[a:b]) for a, b in zip(np.r_[0, ends[:-1]], ends)]
        if ends[-1] < len(t):
            parts.append(d.push(t[ends[-1]:], x[ends[-1]:]))
        got = np.concatenate(parts + [d.finish()])
        assert np.array_equal(got, whole), sizes


def test_the_window_is_odd():
    # an even polyorder's least window (polyorder + 2) would put the derivative between two samples
    t = np.arange(300) * 0.005
    assert [savgol_window(t, w, p)[0] for w, p in ((0.005, 4), (0.005, 3), (0.16, 3), (0.16, 4), (0.02, 2))] == [
        7, 5, 33, 33, 5]


def test_short_recordings():
    # shorter than the window: the plain gradient; one sample: no rate change
    t, x = _rates(20, 0.005, seed=4)
    assert np.array_equal(angular_acceleration(t, x), np.gradient(x, t, axis=0))
    assert np.array_equal(angular_acceleration(t[:1], x[:1]), np.zeros((1, 3)))
    # just a window: both edge fits, no whole window between them
    window, _ = savgol_window(t, 0.16, 3)
    t, x = _rates(window, 0.005, seed=5)
    d = nominal_interval(t)
    assert np.array_equal(angular_acceleration(t, x), savgol_filter(x, window, 3, deriv=1, delta=d, axis=0))


def test_fuse_does_not_import_scipy_signal():
    # scipy.signal's import takes about a second, the GIL held: fuse's filters waited for it
    code = ("import sys, numpy as np; from armtrack.fusion.lever_arm import angular_acceleration; "
            "angular_acceleration(np.arange(600) * 0.005, np.ones((600, 3))); "
            "print('scipy.signal' in sys.modules, 'scipy.ndimage' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_derivative_at_chosen_samples_is_scipys_savgol_derivative_there():
    from scipy.signal import savgol_filter

    from armtrack.fusion.derivative import derivative_at, savgol_window

    rng = np.random.default_rng(5)
    t = np.arange(500) * 0.005
    x = np.cumsum(rng.normal(size=(500, 3)), axis=0)
    window, dt = savgol_window(t, 0.1, 3)
    index = np.array([window // 2, 100, 257, 499 - window // 2])
    np.testing.assert_allclose(derivative_at(t, x, index, 0.1, 3),
                               savgol_filter(x, window, 3, deriv=1, delta=dt, axis=0)[index], rtol=1e-12, atol=1e-9)
