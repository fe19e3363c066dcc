"""Clock alignment from motion: the magnitudes of two segments' angular rates, correlated.

Where the two segments move together (the whole arm swung with the elbow still), their rates'
magnitudes rise and fall together, whatever each sensor's mounting. The lag between them is
found over the whole overlap first (coarse), then in windows of ``WINDOW_S`` along the
reference, each to a fraction of a sample; windows that match well (``MIN_CORRELATION``) and
move enough (``MIN_RATE_STD``) give one (time, lag) point each, and a robust line through them
gives the offset and the drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrack.timesync.lag import best_lag, full_lag

#: the common grid of the rates' magnitudes, Hz
GRID_HZ = 200.0
#: coarse search grid, Hz
COARSE_HZ = 20.0
#: window length, s, and how far each window's lag may stray from the coarse one, s
WINDOW_S = 20.0
SEARCH_S = 0.5
#: a window counts where its match's correlation is at least this ...
MIN_CORRELATION = 0.8
#: ... and both segments move: the spread of |w| in it at least this, rad/s
MIN_RATE_STD = 0.15
#: at least this many windows, spanning at least this long, s
MIN_WINDOWS = 3
MIN_SPAN_S = 30.0


@dataclass
class MotionLags:
    """Each usable window's centre (s on the reference clock, from the epoch), the file's lag
    there (s: t_file - t_ref), and its correlation."""

    t_s: np.ndarray
    lag_s: np.ndarray
    correlation: np.ndarray
    windows: int  # windows tried


def _on(grid, t_s, magnitude):
    return np.interp(grid, t_s, magnitude, left=np.nan, right=np.nan)


def motion_lags(t_ref: np.ndarray, gyro_ref: np.ndarray, t_file: np.ndarray, gyro_file: np.ndarray) -> MotionLags:
    """The lags of ``file`` against ``ref`` (times in s from the reference's epoch, each on its own clock)."""
    mag_ref, mag_file = np.linalg.norm(gyro_ref, axis=1), np.linalg.norm(gyro_file, axis=1)
    # coarse: over the whole overlap, on a coarse grid
    step = 1.0 / COARSE_HZ
    ga = np.arange(t_ref[0], t_ref[-1], step)
    gb = np.arange(t_file[0], t_file[-1], step)
    if len(ga) < 10 or len(gb) < 10:
        return MotionLags(np.zeros(0), np.zeros(0), np.zeros(0), 0)
    coarse = full_lag(_on(ga, t_ref, mag_ref), _on(gb, t_file, mag_file)) * step + gb[0] - ga[0]
    # fine: window by window, about the coarse lag (refined as the windows go, for the drift)
    step = 1.0 / GRID_HZ
    n = int(round(WINDOW_S / step))
    margin = int(round(SEARCH_S / step))
    centres, lags, corrs = [], [], []
    starts = np.arange(t_ref[0], t_ref[-1] - WINDOW_S, WINDOW_S / 2)
    expected = coarse
    for start in starts:
        grid = start + np.arange(n) * step
        a = _on(grid, t_ref, mag_ref)
        wide = start + expected + (np.arange(n + 2 * margin) - margin) * step
        b = _on(wide, t_file, mag_file)
        if not (np.isfinite(a).all() and np.isfinite(b).all()):
            continue
        if a.std() < MIN_RATE_STD or b[margin:-margin].std() < MIN_RATE_STD:
            continue
        lag, corr = best_lag(a, b, margin)
        if not np.isfinite(lag) or corr < MIN_CORRELATION or abs(lag) >= margin - 1:
            continue
        centres.append(start + WINDOW_S / 2)
        lags.append(expected + lag * step)
        corrs.append(corr)
        expected = lags[-1]
    return MotionLags(np.asarray(centres), np.asarray(lags), np.asarray(corrs), len(starts))


def window_weights(correlation: np.ndarray) -> np.ndarray:
    """How much each window's lag counts in the fit: its match's signal-to-noise, r^2 / (1 - r^2)."""
    r2 = np.clip(correlation, 0, 0.9999) ** 2
    return r2 / (1 - r2)


def robust_line(t: np.ndarray, y: np.ndarray, rounds: int = 3) -> np.ndarray:
    """Which points a line through them keeps: those within 3 robust spreads (and 0.2 ms) of it,
    refitted ``rounds`` times."""
    keep = np.ones(len(t), bool)
    for _ in range(rounds):
        if keep.sum() < 2:
            break
        coef = np.polyfit(t[keep], y[keep], 1)
        r = y - np.polyval(coef, t)
        spread = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        keep = np.abs(r) <= max(3 * spread, 2e-4)
    return keep
