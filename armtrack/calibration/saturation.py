"""Clipped samples: a sensor at its rail stays at its extreme value, exactly, sample after sample,
and the rail is the converter's full scale, thousands of its steps from zero.

A clipped stretch holds the rail for as long as the motion exceeds the range, so the extreme
comes as a run of equal samples. A quantized sensor's peak within its range may be held too: a
16-bit gyro in 10 h of slow motion held its peak, 536 steps from zero, for three samples in a
row. So the extreme must also lie :data:`RAIL_MIN_STEPS` steps from zero at least (a 12-bit
converter's half range: every IMU's converter has that many), the step being the smallest change
between two consecutive samples of the axis (for samples that are not quantized it is tiny, and
the run alone decides).
"""

from __future__ import annotations

import numpy as np

#: an axis's extreme held this many samples in a row is a rail, not a peak
MIN_RAIL_RUN = 3
#: ... where it lies this many of the axis's steps from zero at least
RAIL_MIN_STEPS = 2048


def rail_axes(values: np.ndarray) -> np.ndarray:
    """(n, k) bool: each axis of ``values`` (n, k) at that axis's extreme, where the extreme
    is held for :data:`MIN_RAIL_RUN` samples in a row somewhere (clipping).

    Works on raw samples (before calibration mixes the axes). NaN counts as 0.
    """
    values = np.asarray(values)
    out = np.zeros(values.shape, bool)
    finite = np.where(np.isfinite(values), values, 0.0)
    steps = _smallest_steps(finite)
    for i in range(values.shape[1]):
        v = finite[:, i]
        for extreme in (v.max(initial=0.0), v.min(initial=0.0)):
            at = v == extreme
            if _is_rail(extreme, steps[i]) and _longest_run(at) >= MIN_RAIL_RUN:
                out[:, i] |= at
    return out


def _smallest_steps(v: np.ndarray) -> np.ndarray:
    """Per axis, the smallest nonzero change between consecutive samples (inf: none)."""
    return _axis_steps(np.ascontiguousarray(v.T))


def _axis_steps(axes: np.ndarray) -> np.ndarray:
    """:func:`_smallest_steps` of samples given axis by axis (k, n): numpy reduces contiguous rows
    some 30 times faster than the columns of (n, 3) samples."""
    d = np.abs(np.diff(axes, axis=1))
    return np.where(d > 0, d, np.inf).min(axis=1, initial=np.inf)


def _is_rail(extreme: float, step: float) -> bool:
    """A nonzero extreme far enough from zero in steps (an axis that never changed: by its run alone)."""
    return extreme != 0.0 and (np.isinf(step) or abs(extreme) >= RAIL_MIN_STEPS * step)


def rail_samples(values: np.ndarray) -> np.ndarray:
    """(n,) bool: samples with any axis at its rail (see :func:`rail_axes`)."""
    return rail_axes(values).any(axis=1)


def _longest_run(flags: np.ndarray) -> int:
    edges = np.flatnonzero(np.diff(np.r_[0, flags.astype(np.int8), 0]))
    return int((edges[1::2] - edges[::2]).max(initial=0))


def _held_at(axes: np.ndarray, value: np.ndarray) -> np.ndarray:
    """(k,) bool: whether each axis of samples (k, n) reaches its ``value`` (k,) at the end of
    MIN_RAIL_RUN equal samples in a row (the places at the value checked, not every window)."""
    axis, end = np.nonzero(axes[:, MIN_RAIL_RUN - 1:] == value[:, None])
    end += MIN_RAIL_RUN - 1
    held = np.ones(len(end), bool)
    for j in range(1, MIN_RAIL_RUN):
        held &= axes[axis, end - j] == axes[axis, end]
    found = np.zeros(len(axes), bool)
    found[axis[held]] = True
    return found


class RailTracker:
    """:func:`rail_axes`'s question, asked of samples (n, 3) that come in blocks: does the
    recording so far hold an axis whose extreme is a rail? (:meth:`clipped`)

    It keeps each axis's running extremes, whether each came as a run, and the last
    MIN_RAIL_RUN - 1 samples (a run may span blocks).
    """

    def __init__(self, axes: int = 3):
        self.high = np.zeros(axes)
        self.low = np.zeros(axes)
        self.high_run = np.zeros(axes, bool)
        self.low_run = np.zeros(axes, bool)
        self.step = np.full(axes, np.inf)  # the smallest change between consecutive samples
        self.tail = np.zeros((0, axes))

    def push(self, values: np.ndarray) -> None:
        if not len(values):
            return
        # axis by axis (k, n), the kept tail first
        x = np.concatenate([self.tail, np.where(np.isfinite(values), values, 0.0)]).T.copy()
        v = x[:, len(self.tail):]
        self.step = np.minimum(self.step, _axis_steps(x))
        high, low = v.max(axis=1, initial=0.0), v.min(axis=1, initial=0.0)
        for extreme, has_run, new, beyond in ((self.high, self.high_run, high, high > self.high),
                                              (self.low, self.low_run, low, low < self.low)):
            value = np.where(beyond, new, extreme)
            found = _held_at(x, value)
            has_run[:] = np.where(beyond, found, has_run | found)
            extreme[:] = value
        self.tail = x[:, -(MIN_RAIL_RUN - 1):].T.copy()

    def clipped(self) -> bool:
        return any((run and _is_rail(float(e), float(step)))
                   for extremes, runs in ((self.high, self.high_run), (self.low, self.low_run))
                   for e, run, step in zip(extremes, runs, self.step))
