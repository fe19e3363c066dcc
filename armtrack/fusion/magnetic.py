"""The magnetometer before it steers the heading: its delay, the reference field, and disturbances.

All vectorized over the recording (offline) or over its past (the causal variants):

- :func:`estimate_delay`: how late the magnetometer reads against the gyroscope. A constant
  field seen from a turning sensor obeys dm/dt = -w x m; the lag that fits that best is the
  sensor's delay (MEMS magnetometers filter and resample: BROAD's reads about 11 ms late).
  :func:`undelay` then turns each reading forward by the rotation over the delay,
  m(t) = exp(-w tau) m_read(t), which needs no future sample.
- :func:`field_reference`: the local field's norm and dip, as the mode of the recording (most
  of a recording is undisturbed); :func:`field_of` gives a sample's norm and dip.
- :func:`disturbed`: the samples a disturbance touched, found from both ends of the recording:
  a sample far outside the reference starts a disturbance, which then extends in both
  directions as long as the field stays outside a tighter band, plus a margin; short
  undisturbed islands inside a disturbance count as disturbed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the delays tried, in samples, the least turn rate (rad/s) of a sample that informs them, and
#: the most samples used (offline: evenly spread over those that turn; causal: every
#: DELAY_STRIDE-th of them, from the start), and the fewest that give an estimate
DELAY_RANGE = (-2, 12)
DELAY_MIN_RATE = 0.5
DELAY_POINTS = 5000
DELAY_STRIDE = 3
DELAY_MIN_POINTS = 200
LAGS = np.arange(DELAY_RANGE[0], DELAY_RANGE[1] + 1)
#: a point needs the samples from DELAY_BEFORE before it to DELAY_AFTER after it (5-sample means at every lag)
DELAY_BEFORE = DELAY_RANGE[1] + 2
DELAY_AFTER = 2 - DELAY_RANGE[0]


@dataclass(frozen=True)
class FieldReference:
    """norm: the undisturbed field's norm, in the magnetometer's unit; dip: rad (positive down)."""

    norm: float
    dip: float


def estimate_delay(t_s: np.ndarray, gyro: np.ndarray, mag: np.ndarray, causal: bool = False) -> np.ndarray | float:
    """The magnetometer's delay against the gyroscope, s (0 when the motion cannot tell).

    The residual of dm/dt + w(t - lag) x m is summed per trial lag over the samples that turn
    faster than :data:`DELAY_MIN_RATE` (a robust, clipped square; at most
    :data:`DELAY_POINTS` of them, evenly spread); the best lag, refined by a parabola, is the
    delay. ``causal``: an estimate per sample, from the samples before it (n,), as
    :class:`DelayTracker` gives it.
    """
    t = np.asarray(t_s, float)
    n = len(t)
    if causal:
        if n < 2:
            return np.zeros(n)
        tracker = DelayTracker(float(np.median(np.diff(t))))
        return tracker.delays(np.asarray(gyro, float), np.asarray(mag, float), 0, 0, n, n)
    lo, hi = DELAY_BEFORE, n - DELAY_AFTER  # the samples every lag can use
    if hi - lo < DELAY_MIN_POINTS:
        return 0.0
    dt = float(np.median(np.diff(t)))
    w = np.asarray(gyro, float)
    m = np.asarray(mag, float)
    rows = lo + np.flatnonzero(np.linalg.norm(w[lo:hi], axis=1) > DELAY_MIN_RATE)
    if len(rows) < DELAY_MIN_POINTS:
        return 0.0
    rows = rows[np.linspace(0, len(rows) - 1, min(len(rows), DELAY_POINTS)).astype(np.int64)]
    residual = _residuals(w, m, rows, dt)
    # robust: squares clipped at 3 typical residuals (a disturbance or a glitch weighs no more)
    r = residual / np.median(residual)
    cost = np.minimum(r * r, 9.0)
    return float(_refine(cost.sum(axis=1)[:, None], LAGS)[0]) * dt


def _residuals(w: np.ndarray, m: np.ndarray, rows: np.ndarray, dt: float) -> np.ndarray:
    """|dm/dt + w(t - lag) x m| (lags, points), with centred 5-sample means and slopes, at the
    points' rows of w and m (indices into them)."""
    near = (rows[:, None] - LAGS[None, :]).ravel()
    w5 = (w[near - 2] + w[near - 1] + w[near] + w[near + 1] + w[near + 2]).reshape(len(rows), len(LAGS), 3) / 5
    ms = (m[rows - 2] + m[rows - 1] + m[rows] + m[rows + 1] + m[rows + 2]) / 5
    dm = (m[rows + 2] + m[rows + 1] - m[rows - 1] - m[rows - 2]) / (6.0 * dt)  # slope of the 5 samples
    # dm + w(t - lag) x m, for every point and lag at once
    cx = dm[:, None, 0] + w5[..., 1] * ms[:, None, 2] - w5[..., 2] * ms[:, None, 1]
    cy = dm[:, None, 1] + w5[..., 2] * ms[:, None, 0] - w5[..., 0] * ms[:, None, 2]
    cz = dm[:, None, 2] + w5[..., 0] * ms[:, None, 1] - w5[..., 1] * ms[:, None, 0]
    return np.sqrt(cx * cx + cy * cy + cz * cz).T


class DelayTracker:
    """The causal estimate of the magnetometer's delay, s, fed in blocks of a recording.

    Its points are every :data:`DELAY_STRIDE`-th sample that turns faster than
    :data:`DELAY_MIN_RATE`, from the start, up to :data:`DELAY_POINTS`; each point's residuals
    over the lags are scaled by their median over the first :data:`DELAY_MIN_POINTS` points and
    clipped, and the estimate after a point is the best lag of the clipped squares summed so far
    (0 before DELAY_MIN_POINTS points). A sample takes the estimate after the last point at or
    before it. A point needs :data:`DELAY_AFTER` samples after it: so does the caller, before it
    asks for a sample's delay. Blocks give what one pass over the whole gives, to the bit.
    """

    def __init__(self, dt: float):
        self.dt = dt
        self.turning = 0  # samples seen that turn, at rows a point may use
        self.points = 0
        self.scale: float | None = None
        self.early: list[np.ndarray] = []  # the residuals of the points before the scale is known
        self.total = np.zeros(len(LAGS))  # the clipped squares summed over the points so far
        self.current = 0.0  # the estimate after the last point

    def delays(self, w: np.ndarray, m: np.ndarray, offset: int, s0: int, s1: int, end: int) -> np.ndarray:
        """The delays (s) of samples s0..s1-1 of the recording, from w and m (its rates and field),
        which hold samples offset..offset+len(w)-1: at least DELAY_BEFORE before s0 where
        there are, and DELAY_AFTER after s1 (unless the recording ends at ``end`` first)."""
        out = np.full(s1 - s0, self.current)
        if self.points >= DELAY_POINTS or s1 <= s0:
            return out
        rows = np.arange(max(s0, DELAY_BEFORE), min(s1, end - DELAY_AFTER))
        rows = rows[np.linalg.norm(w[rows - offset], axis=1) > DELAY_MIN_RATE] if len(rows) else rows
        taken = (self.turning + np.arange(len(rows))) % DELAY_STRIDE == 0
        self.turning += len(rows)
        rows = rows[taken][: DELAY_POINTS - self.points]
        if not len(rows):
            return out
        residual = _residuals(w, m, rows - offset, self.dt)  # (lags, k)
        estimates = np.zeros(len(rows))
        if self.scale is None:
            self.early.append(residual)
            have = sum(r.shape[1] for r in self.early)
            if have < DELAY_MIN_POINTS:
                self.points += len(rows)
                return out  # no estimate before DELAY_MIN_POINTS points: 0
            allr = np.concatenate(self.early, axis=1)
            self.scale = float(np.median(allr[:, :DELAY_MIN_POINTS]))
            self.early = []
            before = self.points
            residual, first = allr, before - (allr.shape[1] - len(rows))
        else:
            first = self.points
        r = residual / self.scale
        cost = np.minimum(r * r, 9.0)
        total = np.cumsum(np.concatenate([self.total[:, None], cost], axis=1), axis=1)[:, 1:]
        index = first + np.arange(cost.shape[1])  # each point's number
        est = np.where(index + 1 >= DELAY_MIN_POINTS, _refine(total, LAGS) * self.dt, 0.0)
        self.total = total[:, -1].copy()
        self.points = first + cost.shape[1]
        self.current = float(est[-1])
        estimates = est[-len(rows):]
        # each sample takes the estimate after the last point at or before it
        at = np.searchsorted(rows, np.arange(s0, s1), side="right") - 1
        return np.where(at >= 0, estimates[np.maximum(at, 0)], out)


def _refine(cost: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """The lag of least cost per column of ``cost`` (lags, k), refined by a parabola; >= 0."""
    i = np.argmin(cost, axis=0)
    cols = np.arange(cost.shape[1])
    inner = (i > 0) & (i < len(lags) - 1)
    ic = np.clip(i, 1, len(lags) - 2)
    a, b, c = cost[ic - 1, cols], cost[ic, cols], cost[ic + 1, cols]
    den = a - 2 * b + c
    off = np.where(inner & (den > 0), 0.5 * (a - c) / np.where(den > 0, den, 1.0), 0.0)
    return np.maximum(0.0, lags[i] + off)


def undelay(gyro: np.ndarray, mag: np.ndarray, delay_s) -> np.ndarray:
    """Each reading turned forward by the rotation over the delay, m + tau dm/dt to second order:
    exp(-w tau) m = m - tau w x m + tau^2 / 2 w x (w x m) (causal: it needs no later sample)."""
    delay = np.asarray(delay_s, float)
    if not np.any(delay):
        return mag
    tau = delay[:, None] if delay.ndim else delay
    w = np.asarray(gyro, float)
    m = np.asarray(mag, float)
    wxm = np.cross(w, m)
    return m - tau * wxm + (0.5 * tau * tau) * np.cross(w, wxm)


def field_reference(norm: np.ndarray, dip: np.ndarray) -> FieldReference:
    """The mode of the field's norm (in 0.5 % bins), and the median dip of the samples near it.

    ``norm`` (n,) and ``dip`` (n,) rad: each field sample's, NaN where there is none.
    """
    ok = np.isfinite(norm) & (norm > 0) & np.isfinite(dip)
    norm_ok = norm[ok]
    if not len(norm_ok):
        return FieldReference(1.0, 0.0)
    median = float(np.median(norm_ok))
    edges = median * np.exp(np.arange(-0.6, 0.6, 0.005))
    counts, _ = np.histogram(norm_ok, edges)
    counts = np.convolve(counts, np.ones(5), "same")  # a 2.5 % wide window
    peak = 0.5 * (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1])
    near = np.abs(norm_ok - peak) <= 0.03 * peak
    return FieldReference(float(np.median(norm_ok[near])), float(np.median(dip[ok][near])))


def field_of(mag: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's field norm and dip (rad), with ``up`` the world's up in the sensor frame."""
    norm = np.linalg.norm(mag, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = -(mag * up).sum(axis=1) / (norm * np.linalg.norm(up, axis=1))
    return norm, np.arcsin(np.clip(s, -1.0, 1.0))


def disturbed(t_s: np.ndarray, norm_dev: np.ndarray, dip_dev: np.ndarray, norm_tol: float, dip_tol: float,
              band: float, margin_s: float, island_s: float) -> np.ndarray:
    """Samples a disturbance touched (n,) bool, found from both ends (hysteresis on both sides).

    A sample beyond the gates (norm_tol, dip_tol) starts a disturbance; it extends backwards and
    forwards while the sample stays beyond ``band`` times the gates, then by ``margin_s`` s; an
    undisturbed stretch shorter than ``island_s`` s between two disturbances joins them.
    """
    t = np.asarray(t_s, float)
    n = len(t)
    ratio = np.maximum(norm_dev / norm_tol, dip_dev / dip_tol)
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    outside = ratio > 1.0
    if not outside.any():
        return outside
    loose = ratio > band
    # grow each seed through the connected samples beyond the band: label the runs of `loose`
    edges = np.diff(np.r_[0, loose.astype(np.int8), 0])
    run_start, run_end = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    seeded = np.add.reduceat(outside, run_start) > 0 if len(run_start) else np.zeros(0, bool)
    out = np.zeros(n, bool)
    starts, ends = run_start[seeded], run_end[seeded]
    # margin in time on both sides, then close short islands
    starts = np.searchsorted(t, t[starts] - margin_s, side="left")
    ends = np.searchsorted(t, t[np.maximum(ends - 1, 0)] + margin_s, side="right")
    keep_s, keep_e = [int(starts[0])], [int(ends[0])]
    for s, e in zip(starts[1:].tolist(), ends[1:].tolist()):
        if t[min(s, n - 1)] - t[keep_e[-1] - 1] <= island_s:
            keep_e[-1] = max(keep_e[-1], e)
        else:
            keep_s.append(s)
            keep_e.append(e)
    for s, e in zip(keep_s, keep_e):
        out[s:e] = True
    return out
