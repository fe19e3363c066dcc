"""The magnetometer delay's compiled steps (:mod:`armtrack.fusion.magnetic`): the residuals of
dm/dt + w(t - lag) x m at every trial lag, and the best lag of their running sum.

The causal estimate is a recursion along the recording, as the filter is: each point adds its
clipped squares to the sums over the lags, and the estimate after it is their refined minimum.
Compiled, a point costs its arithmetic, and a point's rate means are mostly its predecessor's;
as array operations over lags x points, each of some twenty passes wrote an array larger than
the cache, the turning test read the whole recording for the points of its first half, and the
running minimum took gathers over every point (BROAD's trial 02, 53,240 samples: the causal
estimate 2.8 ms of the forward call's 17 ms, against 1.0 ms compiled). The operations are the
array form's, in its order: the causal delays are the same to the bit; the offline sum over the
points, now in order rather than numpy's pairwise, moves the delay by about 1e-16 s.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from armtrack.kernel_cache import refresh

#: rate means kept between points: more than the lags (a power of two: the index is a mask)
RING = 32


@njit(cache=True, nogil=True, error_model="numpy")  # nogil: fuse filters segments on both cores
def turning_rows(w, r0, r1, min_rate, skip, stride, limit):
    """The rows r0..r1-1 of the rates w (n, 3) rad/s that turn faster than ``min_rate``: every
    ``stride``-th of them after the first ``skip``, at most ``limit``. Returns (rows, how many
    turned); once ``limit`` rows are taken the count stops (a caller that needs no more rows
    needs no count)."""
    out = np.empty(max(0, min(limit, (r1 - r0 + stride - 1) // stride)), np.int64)
    taken = 0
    seen = 0
    threshold = min_rate * min_rate
    for j in range(r0, r1):
        if taken >= limit:
            break
        if (w[j, 0] * w[j, 0] + w[j, 1] * w[j, 1]) + w[j, 2] * w[j, 2] > threshold:
            if seen >= skip and (seen - skip) % stride == 0:
                out[taken] = j
                taken += 1
            seen += 1
    return out[:taken], seen


@njit(cache=True, nogil=True, error_model="numpy")
def lag_residuals(w, m, rows, first_lag, dt, out):
    """out[i, p] = |dm/dt + w(t - lag_i) x m| at row rows[p] of w and m (n, 3), lag_i = first_lag
    + i samples (out is (lags, points)), with centred 5-sample means of w and m and the slope of
    m's five samples; every row read, rows[p] - lag_i +- 2 and rows[p] +- 2, must exist. rows
    increase: a point's rate means are mostly its predecessor's, kept in a ring of RING."""
    lags = out.shape[0]
    six_dt = 6.0 * dt
    ring = np.empty((RING, 3))
    have_lo = have_hi = -(1 << 62)  # the samples whose rate means the ring holds, [lo, hi)
    for p in range(rows.shape[0]):
        r = rows[p]
        lo, hi = r - (first_lag + lags - 1), r - first_lag + 1  # the samples its lags read
        start = have_hi if have_lo <= lo < have_hi else lo
        for a in range(start, hi):
            q = a % RING
            ring[q, 0] = ((((w[a - 2, 0] + w[a - 1, 0]) + w[a, 0]) + w[a + 1, 0]) + w[a + 2, 0]) / 5
            ring[q, 1] = ((((w[a - 2, 1] + w[a - 1, 1]) + w[a, 1]) + w[a + 1, 1]) + w[a + 2, 1]) / 5
            ring[q, 2] = ((((w[a - 2, 2] + w[a - 1, 2]) + w[a, 2]) + w[a + 1, 2]) + w[a + 2, 2]) / 5
        have_lo, have_hi = max(lo, hi - RING), hi
        mx = ((((m[r - 2, 0] + m[r - 1, 0]) + m[r, 0]) + m[r + 1, 0]) + m[r + 2, 0]) / 5
        my = ((((m[r - 2, 1] + m[r - 1, 1]) + m[r, 1]) + m[r + 1, 1]) + m[r + 2, 1]) / 5
        mz = ((((m[r - 2, 2] + m[r - 1, 2]) + m[r, 2]) + m[r + 1, 2]) + m[r + 2, 2]) / 5
        dmx = (((m[r + 2, 0] + m[r + 1, 0]) - m[r - 1, 0]) - m[r - 2, 0]) / six_dt
        dmy = (((m[r + 2, 1] + m[r + 1, 1]) - m[r - 1, 1]) - m[r - 2, 1]) / six_dt
        dmz = (((m[r + 2, 2] + m[r + 1, 2]) - m[r - 1, 2]) - m[r - 2, 2]) / six_dt
        for i in range(lags):
            q = (r - (first_lag + i)) % RING
            wx, wy, wz = ring[q, 0], ring[q, 1], ring[q, 2]
            cx = ((wy * mz) + dmx) - wz * my
            cy = ((wz * mx) + dmy) - wx * mz
            cz = ((wx * my) + dmz) - wy * mx
            out[i, p] = np.sqrt(((cx * cx) + cy * cy) + cz * cz)


@njit(cache=True, inline="always", error_model="numpy")
def _best_lag(total, column, first_lag):
    """The lag of least total[:, column], refined by a parabola through it and its neighbours; >= 0."""
    lags = total.shape[0]
    i = 0
    for j in range(1, lags):
        if total[j, column] < total[i, column]:
            i = j
    ic = min(max(i, 1), lags - 2)
    a, b, c = total[ic - 1, column], total[ic, column], total[ic + 1, column]
    den = a - 2 * b + c
    off = 0.0
    if 0 < i < lags - 1 and den > 0:
        off = 0.5 * (a - c) / den
    return max(0.0, (first_lag + i) + off)


@njit(cache=True, nogil=True, error_model="numpy")
def best_lags(total, first_lag):
    """The refined best lag (samples, >= 0) of each column of ``total`` (lags, k)."""
    out = np.empty(total.shape[1])
    for p in range(total.shape[1]):
        out[p] = _best_lag(total, p, first_lag)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def running_best_lags(residual, scale, running, first_lag):
    """The causal estimate over points: each point's residuals (a column of ``residual``
    (lags, k)) scaled by ``scale``, squared and clipped at 9 (a disturbance or a glitch weighs no
    more), added to ``running`` (lags,), the sums over the points before (updated in place); the
    refined best lag (samples) after each point (k,). A point with a NaN residual at any lag (a
    reading missing about it) adds nothing: it tells no lag from another. ``residual`` is
    overwritten with the running sums."""
    lags, k = residual.shape
    for p in range(k):
        whole = True
        for i in range(lags):
            whole = whole and not np.isnan(residual[i, p])
        for i in range(lags):
            if whole:
                r = residual[i, p] / scale
                running[i] += min(r * r, 9.0)
            residual[i, p] = running[i]
    return best_lags(residual, first_lag)


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
