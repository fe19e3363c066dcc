"""Exact medians of values held in blocks, in passes of bounded memory.

A median over a whole recording needs every value, but not all at once: each float64 is mapped
to a uint64 key that sorts as the float does. A first pass counts the keys and finds the bits
they all share (those of their least and greatest); each further pass counts the keys of the
range still in question by their next 16 bits (65,536 counters), until the range holds few
enough values to collect (:data:`COLLECT`) and select from, or one value; values that few from
the start are collected in the first pass. A pass reads the values once and holds
a block and the counters; the values of a recording's statistic (a sample interval, a field's
norm) lie close together, so that a median takes three passes as a rule, and at most six. The
result is :func:`numpy.median`'s, to the bit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

#: values of the range in question collected and sorted outright (8 bytes each)
COLLECT = 1 << 16
#: bits of the key counted per pass
STEP = 16
_SIGN = np.uint64(1 << 63)


def _keys(v: np.ndarray) -> np.ndarray:
    """uint64 keys that sort as the float64 values do (NaN excluded by the caller)."""
    b = np.ascontiguousarray(v, np.float64).view(np.uint64)
    return np.where(b & _SIGN, ~b, b | _SIGN)


def _value(key: np.uint64) -> float:
    key = np.uint64(key)
    b = key & ~_SIGN if key & _SIGN else ~key
    return float(np.array([b], np.uint64).view(np.float64)[0])


def median_of_blocks(values: Callable[[], Iterable[np.ndarray]]) -> float:
    """``np.median`` of the values in the blocks ``values()`` yields (each call starts a pass;
    finite values only); NaN of none, as numpy's."""
    count, least, greatest = 0, None, None
    kept: list[np.ndarray] | None = []  # the values while they are few enough to collect

    def extend(v: np.ndarray) -> None:  # the range of the keys seen
        nonlocal least, greatest
        keys = _keys(v)
        lo, hi = keys.min(), keys.max()
        least = lo if least is None else min(least, lo)
        greatest = hi if greatest is None else max(greatest, hi)

    for v in values():
        if not len(v):
            continue
        count += len(v)
        if kept is not None:
            if count <= COLLECT:
                kept.append(v)
                continue
            for u in kept:  # too many to collect: the keys of those held, then of the rest
                extend(u)
            kept = None
        extend(v)
    if count == 0:
        return float("nan")
    if kept is not None:  # few enough, held from the first pass: numpy's median of them
        return float(np.median(kept[0] if len(kept) == 1 else np.concatenate(kept)))
    ranks = [count // 2] if count % 2 else [count // 2 - 1, count // 2]
    known = 64 - int(least ^ greatest).bit_length()  # the leading bits every key shares
    out: dict[int, float] = {}
    _select(values, ranks, known, least >> np.uint64(64 - known) if known else np.uint64(0), 0, count, out)
    return float(np.mean(np.array([out[r] for r in ranks])))


def _select(values, ranks: list[int], known: int, prefix: np.uint64, below: int, inside: int, out: dict) -> None:
    """Find ``ranks`` (0: the least) among the keys whose top ``known`` bits are ``prefix``:
    ``below`` keys are less than those, ``inside`` are among them."""
    def chosen(keys):
        return keys if known == 0 else keys[(keys >> np.uint64(64 - known)) == prefix]

    if known == 64:  # one key left
        for r in ranks:
            out[r] = _value(prefix)
        return
    if inside <= COLLECT:  # the ranks' keys put in place, as a sort would (the rest left unsorted)
        keys = np.partition(np.concatenate([chosen(_keys(v)) for v in values()]), [r - below for r in ranks])
        for r in ranks:
            out[r] = _value(keys[r - below])
        return
    step = min(STEP, 64 - known)
    shift = np.uint64(64 - known - step)
    counts = np.zeros(1 << step, np.int64)
    for v in values():
        bins = ((chosen(_keys(v)) >> shift) & np.uint64((1 << step) - 1)).astype(np.intp)
        counts += np.bincount(bins, minlength=1 << step)
    cum = np.cumsum(counts)
    groups: dict[int, list[int]] = {}
    for r in ranks:
        groups.setdefault(int(np.searchsorted(cum, r - below, side="right")), []).append(r)
    for j, rs in groups.items():
        start = below + (int(cum[j - 1]) if j else 0)
        _select(values, rs, known + step, (prefix << np.uint64(step)) | np.uint64(j), start, int(counts[j]), out)
