"""Static intervals: where a sensor module lay still, found with a moving-variance detector.

A sample is *still* when, over a centred window of ``window_s`` seconds, the standard
deviation of every gyroscope axis is at most ``gyro_std_max`` and that of every
accelerometer axis at most ``acc_std_max``. Runs of still samples at least ``min_duration_s``
long are the static intervals; ``trim_s`` is cut from both ends of each, because the window
still sees the motion around a pause there. This is the detector of Tedaldi et al. (2014,
imu_tk) with the rate check added, so that a slow, steady turn, whose specific force hardly
changes, is not taken for a pose.

The thresholds are absolute, in SI, so that a quiet sensor is not judged by the recording's own
(possibly all-moving) data. The defaults suit MEMS sensors up to the paper's (per-sample noise
of the ADXL330 at 100 Hz: 0.03 m/s^2; of the LPR530AL: 0.006 rad/s); raise them for noisier
ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.errors import ArmtrackError


@dataclass(frozen=True)
class StaticDetectorSettings:
    """Tuning of :func:`static_intervals` (see the module docstring).

    window_s: moving-window length, s.
    gyro_std_max: largest per-axis gyroscope standard deviation in the window, rad/s.
    acc_std_max: largest per-axis accelerometer standard deviation in the window, m/s^2.
    gyro_rate_max: largest |mean rate| in the window, rad/s (a pose is not a slow steady turn).
    min_duration_s: shortest static interval kept, s (after trimming).
    trim_s: cut from each end of an interval, s.
    """

    window_s: float = 0.5
    gyro_std_max: float = 0.03
    acc_std_max: float = 0.12
    gyro_rate_max: float = 0.1
    min_duration_s: float = 0.5
    trim_s: float = 0.1


@dataclass(frozen=True)
class StaticIntervals:
    """Static intervals as index ranges [start, stop) into the samples, in time order."""

    start: np.ndarray  # (k,) int
    stop: np.ndarray  # (k,) int

    def __len__(self) -> int:
        return len(self.start)

    def mask(self, n: int) -> np.ndarray:
        """(n,) bool: True inside any interval."""
        edges = np.zeros(n + 1, np.int64)
        np.add.at(edges, self.start, 1)
        np.add.at(edges, self.stop, -1)
        return np.cumsum(edges[:-1]) > 0

    def labels(self, n: int) -> np.ndarray:
        """(n,) int: the interval each sample belongs to, -1 outside."""
        out = np.full(n, -1, np.int64)
        for k, (a, b) in enumerate(zip(self.start.tolist(), self.stop.tolist())):
            out[a:b] = k
        return out


def moving_std(t_s: np.ndarray, x: np.ndarray, window_s: float) -> np.ndarray:
    """(n, k) standard deviation of each column of ``x`` (n, k) over a centred window, via cumulative sums."""
    t = np.asarray(t_s, float)
    x = np.asarray(x, float)
    x = x - x.mean(axis=0)  # keeps the cumulative sums well conditioned
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    c1 = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    c2 = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x * x, axis=0)])
    count = (hi - lo)[:, None]
    mean = (c1[hi] - c1[lo]) / count
    var = (c2[hi] - c2[lo]) / count - mean**2
    return np.sqrt(np.maximum(var, 0.0))


def moving_mean(t_s: np.ndarray, x: np.ndarray, window_s: float) -> np.ndarray:
    """(n, k) mean of each column of ``x`` over a centred window."""
    t = np.asarray(t_s, float)
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    c1 = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    return (c1[hi] - c1[lo]) / (hi - lo)[:, None]


def static_intervals(t_s: np.ndarray, gyro: np.ndarray, acc: np.ndarray, usable: np.ndarray | None = None,
                     settings: StaticDetectorSettings | None = None) -> StaticIntervals:
    """The static intervals of one module: t_s (n,) s, gyro (n, 3) rad/s, acc (n, 3) m/s^2.

    usable: (n,) bool, samples that may be part of an interval (not saturated, finite).
    """
    s = settings or StaticDetectorSettings()
    t = np.asarray(t_s, float)
    n = len(t)
    if n == 0:
        return StaticIntervals(np.zeros(0, np.int64), np.zeros(0, np.int64))
    if gyro.shape != (n, 3) or acc.shape != (n, 3):
        raise ArmtrackError("static detection needs gyro and accelerometer samples, (n, 3) each, at the same times")
    still = (moving_std(t, gyro, s.window_s).max(axis=1) <= s.gyro_std_max)
    still &= moving_std(t, acc, s.window_s).max(axis=1) <= s.acc_std_max
    still &= np.linalg.norm(moving_mean(t, gyro, s.window_s), axis=1) <= s.gyro_rate_max
    if usable is not None:
        still &= usable
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    # trim by time, then keep the long ones
    a = np.searchsorted(t, t[starts] + s.trim_s, side="left")
    b = np.searchsorted(t, t[stops - 1] - s.trim_s, side="right")
    ok = (b > a) & (t[np.maximum(b - 1, 0)] - t[np.minimum(a, n - 1)] >= s.min_duration_s)
    return StaticIntervals(a[ok].astype(np.int64), b[ok].astype(np.int64))
