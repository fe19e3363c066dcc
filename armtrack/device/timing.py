"""Sample timing of a stream: rate, jitter, gaps, and timestamps that go wrong.

Every stage relies on timestamps; this module says what they look like, vectorized over a
whole topic. It is what ``armtrack info`` reports and what later stages check before they
integrate anything.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from armtrack.errors import ArmtrackError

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


#: a sample may be moved at most this many places to put the stamps in order; beyond, the clock jumped
MAX_REORDER_SHIFT = 16

#: what :func:`repair_stamps` does with a stamp repeated with other values: refuse the file (the
#: default), or keep the first or the last of that stamp's rows in the file's order
REPEATED_STAMPS = ("error", "keep-first", "keep-last")


@dataclass(frozen=True)
class StampRepair:
    """How :func:`repair_stamps` put a series in order.

    keep: (m,) indices of the rows to use, in time order; repeats: exact repeats dropped (the
    same stamp and the same values as the row before); reordered: rows that were out of order and
    were moved (each by at most MAX_REORDER_SHIFT places); repeated_stamps: stamps that came with
    other values (after the exact repeats are dropped), of which one row each was kept;
    stamp_rows_dropped: the other rows of those stamps.
    """

    keep: np.ndarray
    repeats: int
    reordered: int
    repeated_stamps: int = 0
    stamp_rows_dropped: int = 0

    def notes(self, what: str) -> list[str]:
        out = []
        if self.repeats:
            out.append(f"{what}: {self.repeats} exact repeats (same stamp, same values) dropped")
        if self.reordered:
            out.append(f"{what}: {self.reordered} samples arrived out of order and were put in time order")
        return out


class StampError(ValueError):
    """Stamps that cannot be put in order safely (a clock that jumped back, or a stamp repeated with
    other values); the message names the first bad one."""


class RepeatedStampError(StampError):
    """A stamp repeated with other values, under ``repeated_stamps="error"`` (a policy could keep one)."""


def repair_stamps(t_ns: np.ndarray, values: np.ndarray | None = None,
                  max_shift: int = MAX_REORDER_SHIFT, repeated_stamps: str = "error") -> StampRepair:
    """Drop exact repeats and sort stamps that arrived slightly out of order; refuse the rest.

    ``values`` (n, k): the row's data, to tell an exact repeat (an upsampling logger's: always
    dropped) from a stamp repeated with other values. What happens to the latter is
    ``repeated_stamps`` (one of REPEATED_STAMPS): ``error`` raises :class:`StampError`, since which
    came first cannot be told; ``keep-first`` / ``keep-last`` keep the first / last of the stamp's
    rows in the file's order (exact repeats dropped first) and drop the others. A stamp more than
    ``max_shift`` places out of order is a clock that jumped back: :class:`StampError` whatever
    the policy, for an earlier stamp is not a repeat.
    """
    if repeated_stamps not in REPEATED_STAMPS:
        raise ArmtrackError(f"repeated stamps: {repeated_stamps!r} is not one of {', '.join(REPEATED_STAMPS)}")
    t = np.asarray(t_ns, np.int64)
    n = len(t)
    idx = np.arange(n)
    if n < 2 or (np.diff(t) > 0).all():
        return StampRepair(idx, 0, 0)
    order = np.argsort(t, kind="stable")  # stable: the rows of one stamp stay in the file's order
    shift = np.abs(order - idx)
    if shift.max() > max_shift:
        first = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise StampError(f"stamp {first} ({t[first] / 1e9:.6f} s) goes back {(t[first - 1] - t[first]) / 1e9:.6f} s, "
                         f"further than reordering a few samples can explain (a clock that jumped back)")
    reordered = int((order != idx).sum())
    ts = t[order]
    same = np.flatnonzero(np.diff(ts) == 0) + 1  # rows whose stamp equals the previous row's
    if len(same) == 0:
        return StampRepair(order, 0, reordered)
    if values is None:
        exact = np.zeros(len(same), bool)
    else:
        v = np.asarray(values)[order]
        both_nan = np.isnan(v[same]) & np.isnan(v[same - 1]) if v.dtype.kind == "f" else False
        exact = ((v[same] == v[same - 1]) | both_nan).all(axis=1)
    if not exact.all() and repeated_stamps == "error":
        bad = int(order[same[~exact][0]])
        raise RepeatedStampError(f"stamp {bad} ({t[bad] / 1e9:.6f} s) repeats the one before it with other values: "
                         f"which came first cannot be told")
    order = np.delete(order, same[exact])
    dup = np.diff(t[order]) == 0  # what is left of a stamp's rows differs from row to row
    if not dup.any():
        return StampRepair(order, int(exact.sum()), reordered)
    first_of_run = dup & ~np.concatenate(([False], dup[:-1]))
    keep = np.concatenate(([True], ~dup)) if repeated_stamps == "keep-first" else np.concatenate((~dup, [True]))
    return StampRepair(order[keep], int(exact.sum()), reordered, int(first_of_run.sum()), int(dup.sum()))
