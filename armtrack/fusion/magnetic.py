"""The magnetometer before it steers the heading: its delay, the reference field, and disturbances.

All vectorized over the recording (offline) or over its past (the causal variants), but for the
delay's residuals and running minimum (:mod:`armtrack.fusion.delay_kernel`); the offline
ones read a recording held in blocks, in passes of bounded memory (the smoother's,
:mod:`armtrack.fusion.smoother_stream`), and over arrays they are those passes fed one block:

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
  undisturbed islands inside a disturbance count as disturbed (:class:`DisturbedIntervals`
  finds them in one pass over blocks).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from armtrack.fusion.delay_kernel import lag_residuals, running_best_lags, turning_rows
from armtrack.fusion.selection import median_of_blocks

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
    block = (np.asarray(gyro, float), np.asarray(mag, float))
    return delay_of_blocks(lambda: iter([block]), n, float(np.median(np.diff(t))) if n >= 2 else 0.0)


def delay_of_blocks(blocks: Callable[[], Iterable[tuple[np.ndarray, np.ndarray]]], n: int, dt: float) -> float:
    """:func:`estimate_delay` (offline) of a recording of ``n`` samples, nominal interval ``dt``
    (s), whose rates and field ``blocks()`` yields in order, (k, 3) each: two passes, the first
    counting the samples that turn, the second taking the residuals at the points picked among
    them (each with its neighbours across blocks). Memory: a block, and the residuals of at most
    :data:`DELAY_POINTS` points."""
    lo, hi = DELAY_BEFORE, n - DELAY_AFTER  # the samples every lag can use
    if hi - lo < DELAY_MIN_POINTS:
        return 0.0
    turning, start = 0, 0
    for w, _ in blocks():
        a, b = max(lo, start), min(hi, start + len(w))
        if b > a:
            turning += _turning_rows(w, a - start, b - start)[1]
        start += len(w)
    if turning < DELAY_MIN_POINTS:
        return 0.0
    # the points, as ranks among the samples that turn: evenly spread
    picks = np.linspace(0, turning - 1, min(turning, DELAY_POINTS)).astype(np.int64)
    parts = []  # (points, lags) each: the residuals' own layout, so that the sums below add as over arrays
    w_held, m_held = np.zeros((0, 3)), np.zeros((0, 3))
    offset = 0  # the recording's index of w_held[0]
    nxt, rank = lo, 0  # the next sample to judge, and the rank of the next one that turns
    for w, m in blocks():
        w_held, m_held = np.concatenate([w_held, w]), np.concatenate([m_held, m])
        end = min(hi, offset + len(w_held) - DELAY_AFTER)  # the samples whose neighbours have come
        if end > nxt:
            rows = _turning_rows(w_held, nxt - offset, end - offset)[0]  # in w_held
            i0, i1 = np.searchsorted(picks, [rank, rank + len(rows)])
            if i1 > i0:
                parts.append(_residuals(w_held, m_held, rows[picks[i0:i1] - rank], dt).T)
            rank += len(rows)
            nxt = end
        keep = max(0, nxt - DELAY_BEFORE - offset)  # the samples before the next one to judge that it needs
        w_held, m_held, offset = w_held[keep:], m_held[keep:], offset + keep
    residual = np.concatenate(parts).T
    # the robust cost, the squares in units of the residuals' median, clipped at 3 of it, summed
    # over the points: the causal estimate's after its last point
    return float(running_best_lags(residual, _scale(residual), np.zeros(len(LAGS)), int(LAGS[0]))[-1]) * dt


def _turning_rows(w: np.ndarray, r0: int, r1: int, skip: int = 0, stride: int = 1,
                  limit: int = 1 << 62) -> tuple[np.ndarray, int]:
    """Rows r0..r1-1 of the rates w (k, 3) that turn faster than :data:`DELAY_MIN_RATE`: every
    ``stride``-th after the first ``skip``, at most ``limit``; and how many turned
    (:func:`~armtrack.fusion.delay_kernel.turning_rows`)."""
    rows, turned = turning_rows(np.ascontiguousarray(w, float), int(r0), int(r1), DELAY_MIN_RATE, int(skip),
                                int(stride), int(limit))
    return rows, int(turned)


def _scale(residual: np.ndarray) -> float:
    """The residuals' typical size: their median, over the points with a field and a rate at
    every lag (a NaN reading leaves its points out, :func:`~armtrack.fusion.delay_kernel.running_best_lags`)."""
    nan = np.isnan(residual).any(axis=0)
    whole = residual[:, ~nan] if nan.any() else residual
    return float(np.median(whole)) if whole.size else 1.0


def _residuals(w: np.ndarray, m: np.ndarray, rows: np.ndarray, dt: float) -> np.ndarray:
    """|dm/dt + w(t - lag) x m| (lags, points), with centred 5-sample means and slopes, at the
    points' rows of w and m (indices into them): :func:`~armtrack.fusion.delay_kernel.lag_residuals`."""
    out = np.empty((len(LAGS), len(rows)))
    lag_residuals(np.ascontiguousarray(w, float), np.ascontiguousarray(m, float), np.asarray(rows, np.int64),
                  int(LAGS[0]), dt, out)
    return out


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
        r0, r1 = max(s0, DELAY_BEFORE), min(s1, end - DELAY_AFTER)
        # every DELAY_STRIDE-th turning row, counted from the start
        local, turned = _turning_rows(w, r0 - offset, max(r0, r1) - offset, -self.turning % DELAY_STRIDE,
                                      DELAY_STRIDE, DELAY_POINTS - self.points)  # rows of w
        self.turning += turned
        if not len(local):
            return out
        rows = local + offset
        residual = _residuals(w, m, local, self.dt)  # (lags, k)
        estimates = np.zeros(len(rows))
        if self.scale is None:
            self.early.append(residual)
            have = sum(r.shape[1] for r in self.early)
            if have < DELAY_MIN_POINTS:
                self.points += len(rows)
                return out  # no estimate before DELAY_MIN_POINTS points: 0
            allr = self.early[0] if len(self.early) == 1 else np.concatenate(self.early, axis=1)
            self.scale = _scale(allr[:, :DELAY_MIN_POINTS])
            self.early = []
            before = self.points
            residual, first = allr, before - (allr.shape[1] - len(rows))
        else:
            first = self.points
        k = residual.shape[1]
        best = running_best_lags(residual, self.scale, self.total, int(LAGS[0]))  # self.total: in place
        index = first + np.arange(k)  # each point's number
        est = np.where(index + 1 >= DELAY_MIN_POINTS, best * self.dt, 0.0)
        self.points = first + k
        self.current = float(est[-1])
        estimates = est[-len(rows):]
        # each sample takes the estimate after the last point at or before it
        out[rows[0] - s0:] = np.repeat(estimates, np.diff(np.append(rows - s0, s1 - s0)))
        return out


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
    block = (np.asarray(norm, float), np.asarray(dip, float))
    return field_reference_of_blocks(lambda: iter([block]))


def field_reference_of_blocks(blocks: Callable[[], Iterable[tuple[np.ndarray, np.ndarray]]]) -> FieldReference:
    """:func:`field_reference` of the norms and dips that ``blocks()`` yields, in passes over
    them (the median's, the histogram's, the medians near the mode: a few each)."""
    def usable(norm, dip):  # the samples with a field, as views where every one has (the rule)
        ok = np.isfinite(norm) & (norm > 0) & np.isfinite(dip)
        return (norm, dip) if ok.all() else (norm[ok], dip[ok])

    def norms():
        for norm, dip in blocks():
            yield usable(norm, dip)[0]

    median = median_of_blocks(norms)
    if np.isnan(median):  # no field sample
        return FieldReference(1.0, 0.0)
    edges = median * np.exp(np.arange(-0.6, 0.6, 0.005))
    counts = sum(_histogram(v, edges) for v in norms())
    counts = np.convolve(counts, np.ones(5), "same")  # a 2.5 % wide window
    peak = 0.5 * (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1])

    def near(column: int):
        for norm, dip in blocks():
            pair = usable(norm, dip)
            yield pair[column][np.abs(pair[0] - peak) <= 0.03 * peak]

    return FieldReference(median_of_blocks(lambda: near(0)), median_of_blocks(lambda: near(1)))


def _histogram(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``np.histogram(values, edges)[0]`` (bins [a, b), the last [a, b]) for edges spaced evenly
    in their logarithm, as the field's norm bins are: each value's bin from its logarithm, put
    right against the edges themselves. numpy sorts the values when bins are not evenly wide,
    which cost as much as the rest of the field's reference together."""
    bins = len(edges) - 1
    v = values[(values >= edges[0]) & (values <= edges[-1])]
    i = np.floor(np.log(v / edges[0]) * (bins / np.log(edges[-1] / edges[0]))).astype(np.intp)
    np.clip(i, 0, bins - 1, out=i)
    i -= v < edges[i]  # the logarithm's rounding, by at most a bin
    i += (v >= edges[i + 1]) & (i < bins - 1)
    return np.bincount(i, minlength=bins)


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
    :class:`DisturbedIntervals` fed the samples at once.
    """
    t = np.asarray(t_s, float)
    finder = DisturbedIntervals(norm_tol, dip_tol, band, margin_s, island_s)
    finder.push(t, np.asarray(norm_dev, float), np.asarray(dip_dev, float))
    return in_intervals(t, finder.finish())


class DisturbedIntervals:
    """:func:`disturbed`'s judgement in one pass over the field samples, in blocks: the disturbed
    intervals, [first, last] disturbed sample's time (s) each.

    A run of samples beyond ``band`` times the gates (norm_tol, a fraction of the reference
    norm; dip_tol, rad) with one beyond the gates in it is a disturbance; it reaches from the
    first sample at most ``margin_s`` s before the run to the last at most ``margin_s`` after
    it. Two in a row whose samples lie at most ``island_s`` s apart are one. Each needs only
    what is near it, so the pass keeps: the times of the last ``margin_s`` s (a run's first
    sample looks back that far), the run still open, the disturbances whose end is not yet
    placed (their last ``margin_s`` s) or that may still join the next, and the intervals found
    (16 bytes each, at most one per ``island_s`` s of recording). Blocks give what one block gives.
    """

    def __init__(self, norm_tol: float, dip_tol: float, band: float, margin_s: float, island_s: float):
        self.norm_tol, self.dip_tol, self.band = norm_tol, dip_tol, band
        self.margin_s, self.island_s = margin_s, island_s
        self.tail = np.zeros(0)  # the times of the last margin_s s of samples
        self.run: tuple[float, bool] | None = None  # the open run: its disturbance's first time, seeded
        self.waiting_first = np.zeros(0)  # closed disturbances whose last time is not yet known: first times ...
        self.waiting_reach = np.zeros(0)  # ... and how far they reach (the run's last time + margin_s)
        self.current: tuple[float, float] | None = None  # the last interval, which the next may still join
        self.found: list[np.ndarray] = []  # (k, 2) each, closed

    def push(self, t: np.ndarray, norm_dev: np.ndarray, dip_dev: np.ndarray) -> None:
        """The next field samples: times (s, increasing), deviations from the reference (norm:
        a fraction of it; dip: rad)."""
        if not len(t):
            return
        ratio = np.maximum(norm_dev / self.norm_tol, dip_dev / self.dip_tol)
        ratio = np.where(np.isfinite(ratio), ratio, np.inf)
        outside, loose = ratio > 1.0, ratio > self.band
        times = np.concatenate([self.tail, t])
        held = len(self.tail)  # sample i of the block is times[held + i]
        carried = self.run is not None
        steps = np.diff(np.r_[np.int8(carried), loose.astype(np.int8)])
        starts, ends = np.flatnonzero(steps == 1), np.flatnonzero(steps == -1)  # ends: exclusive
        # the runs in the block, in order: the one carried in (from before the block), then one per start
        begins = np.r_[0, starts] if carried else starts
        firsts = times[np.searchsorted(times, times[held + starts] - self.margin_s, side="left")]
        firsts = np.r_[self.run[0], firsts] if carried else firsts  # each disturbance's first sample's time
        outside_before = np.r_[0, np.cumsum(outside)]  # outside samples before each index of the block
        seeded = outside_before[np.r_[ends, len(t)][:len(begins)]] - outside_before[begins] > 0
        if carried:
            seeded[0] |= self.run[1]
        closed = len(ends)
        last_times = times[held + ends - 1]  # each closed run's last sample (the tail's last, at index 0)
        self.waiting_first = np.r_[self.waiting_first, firsts[:closed][seeded[:closed]]]
        self.waiting_reach = np.r_[self.waiting_reach, last_times[seeded[:closed]] + self.margin_s]
        self.run = (float(firsts[closed]), bool(seeded[closed])) if len(begins) > closed else None
        self._place(times, final=False)
        self.tail = times[times >= times[-1] - self.margin_s]

    def finish(self) -> np.ndarray:
        """The disturbed intervals (k, 2): [first, last] disturbed sample's time, s, in order."""
        if self.run is not None:
            if self.run[1]:
                self.waiting_first = np.r_[self.waiting_first, self.run[0]]
                self.waiting_reach = np.r_[self.waiting_reach, self.tail[-1] + self.margin_s]
            self.run = None
        if len(self.tail):
            self._place(self.tail, final=True)
        if self.current is not None:
            self.found.append(np.array([self.current]))
            self.current = None
        return np.concatenate(self.found) if self.found else np.zeros((0, 2))

    def _place(self, times: np.ndarray, final: bool) -> None:
        """Place the ends of the waiting disturbances that the samples up to ``times[-1]`` decide,
        and join each to the one before where the island between them is short."""
        k = len(self.waiting_reach) if final else int(np.searchsorted(self.waiting_reach, times[-1], side="left"))
        if not k:
            return
        first = self.waiting_first[:k]
        last = times[np.searchsorted(times, self.waiting_reach[:k], side="right") - 1]
        self.waiting_first, self.waiting_reach = self.waiting_first[k:], self.waiting_reach[k:]
        if self.current is not None:
            first, last = np.r_[self.current[0], first], np.r_[self.current[1], last]
        apart = first[1:] - last[:-1] > self.island_s  # the next starts a new interval
        heads = np.r_[0, np.flatnonzero(apart) + 1]
        tails = np.r_[heads[1:] - 1, len(first) - 1]
        intervals = np.stack([first[heads], last[tails]], axis=1)
        self.found.append(intervals[:-1])
        self.current = (float(intervals[-1, 0]), float(intervals[-1, 1]))


def in_intervals(t: np.ndarray, intervals: np.ndarray) -> np.ndarray:
    """Which times lie in one of the closed ``intervals`` (k, 2), s, sorted and apart."""
    if not len(intervals):
        return np.zeros(len(t), bool)
    i = np.searchsorted(intervals[:, 0], t, side="right") - 1
    return (i >= 0) & (t <= intervals[np.maximum(i, 0), 1])
