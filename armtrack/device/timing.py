"""Sample timing of a stream: rate, jitter, gaps, and timestamps that go wrong.

Every stage relies on timestamps; this module says what they look like, vectorized over a
whole topic. It is what ``armtrack info`` reports and what later stages check before they
integrate anything.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: A step longer than this many median periods counts as a gap (at least one lost sample).
GAP_FACTOR = 1.5


@dataclass(frozen=True)
class SampleTiming:
    """Timing figures of one timestamp series (times in seconds, rate in Hz).

    jitter_s is the RMS deviation of the sampling steps from their median, over steps that
    are not gaps; missing_samples estimates the samples lost in gaps; backwards counts steps
    that go back in time and duplicates the steps of zero.
    """

    count: int
    start_s: float
    duration_s: float
    rate_hz: float
    dt_median_s: float
    jitter_s: float
    gaps: int
    missing_samples: int
    largest_gap_s: float
    backwards: int
    duplicates: int

    def to_dict(self) -> dict:
        return asdict(self)


def sample_timing(t_ns: np.ndarray, gap_factor: float = GAP_FACTOR) -> SampleTiming:
    """Timing of a series of int64 nanosecond timestamps, in recorded order."""
    t = np.asarray(t_ns, np.int64)
    n = len(t)
    if n < 2:
        start = float(t[0]) / 1e9 if n else float("nan")
        nan = float("nan")
        return SampleTiming(n, start, 0.0, nan, nan, nan, 0, 0, 0.0, 0, 0)
    dt = np.diff(t)
    forward = dt[dt > 0]
    if len(forward) == 0:
        med = float("nan")
        jitter = float("nan")
        gaps = missing = 0
        largest = 0.0
    else:
        med = float(np.median(forward))
        is_gap = forward > gap_factor * med
        regular = forward[~is_gap]
        jitter = float(np.sqrt(np.mean((regular - med) ** 2))) / 1e9 if len(regular) else 0.0
        gaps = int(is_gap.sum())
        missing = int(np.sum(np.rint(forward[is_gap] / med) - 1)) if gaps else 0
        largest = float(forward.max()) / 1e9 if gaps else 0.0
        med /= 1e9
    return SampleTiming(
        count=n,
        start_s=float(t[0]) / 1e9,
        duration_s=float(t.max() - t.min()) / 1e9,
        rate_hz=1.0 / med if med == med and med > 0 else float("nan"),
        dt_median_s=med,
        jitter_s=jitter,
        gaps=gaps,
        missing_samples=missing,
        largest_gap_s=largest,
        backwards=int(np.sum(dt < 0)),
        duplicates=int(np.sum(dt == 0)),
    )
