"""The lag between two signals on one time grid, to a fraction of the grid's step."""

from __future__ import annotations

import numpy as np


def best_lag(a: np.ndarray, b: np.ndarray, max_lag: int) -> tuple[float, float]:
    """The lag (in grid steps, fractional) at which ``b`` best matches ``a``, and that match's
    correlation coefficient: ``b[i + lag] ~ a[i]``. ``b`` holds ``max_lag`` more samples than
    ``a`` on each side (``len(b) == len(a) + 2 * max_lag``); lags from -max_lag to +max_lag."""
    n = len(a)
    a0 = a - a.mean()
    na = np.sqrt(a0 @ a0)
    if na == 0 or len(b) != n + 2 * max_lag:
        return np.nan, 0.0
    windows = np.lib.stride_tricks.sliding_window_view(b, n)  # (2 max_lag + 1, n), a view
    dots = windows @ a0
    sums = windows.sum(axis=1)
    sq = np.einsum("ij,ij->i", windows, windows)
    nb = np.sqrt(np.maximum(sq - sums * sums / n, 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(nb > 0, dots / (na * nb), -1.0)
    k = int(np.argmax(corr))
    return k - max_lag + peak_offset(corr, k), float(corr[k])


def peak_offset(y: np.ndarray, k: int) -> float:
    """Where a parabola through ``y[k]`` (a peak) and its two neighbours peaks, in steps from k
    (within +-0.5; 0 at an end or where the three do not bend down)."""
    if not 0 < k < len(y) - 1:
        return 0.0
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    den = y0 - 2 * y1 + y2
    return float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5)) if den < 0 else 0.0


def full_lag(a: np.ndarray, b: np.ndarray) -> int:
    """The whole-sample lag of the cross-correlation's peak over every overlap (FFT):
    ``b[i + lag] ~ a[i]``, lag from -(len(a) - 1) to len(b) - 1."""
    a0 = a - a.mean()
    b0 = b - b.mean()
    size = 1 << int(np.ceil(np.log2(len(a) + len(b))))
    xc = np.fft.irfft(np.fft.rfft(b0, size) * np.conj(np.fft.rfft(a0, size)), size)
    # overlap-normalized: a lag with little overlap must not win on a few large products
    lags = np.r_[np.arange(len(b)), np.arange(-(len(a) - 1), 0)]
    values = np.r_[xc[:len(b)], xc[size - (len(a) - 1):]]
    overlap = np.minimum(len(a), len(b) - lags) - np.maximum(0, -lags)
    score = np.where(overlap > min(len(a), len(b)) // 4, values / np.maximum(overlap, 1), -np.inf)
    return int(lags[np.argmax(score)])
