"""Clipped samples: a sensor at its rail repeats its extreme value exactly."""

from __future__ import annotations

import numpy as np

#: an extreme value seen this often on one axis is a rail, not a peak
MIN_RAIL_REPEATS = 3


def rail_axes(values: np.ndarray) -> np.ndarray:
    """(n, k) bool: each axis of ``values`` (n, k) at that axis's extreme, where the extreme
    repeats (clipping).

    Works on raw samples (before calibration mixes the axes). A sensor that never reaches its
    rail has unique extremes in practice (16-bit or finer), so nothing is flagged.
    """
    values = np.asarray(values)
    out = np.zeros(values.shape, bool)
    finite = np.where(np.isfinite(values), values, 0.0)
    for i in range(values.shape[1]):
        v = finite[:, i]
        for extreme in (v.max(initial=0.0), v.min(initial=0.0)):
            at = v == extreme
            if extreme != 0.0 and at.sum() >= MIN_RAIL_REPEATS:
                out[:, i] |= at
    return out


def rail_samples(values: np.ndarray) -> np.ndarray:
    """(n,) bool: samples with any axis at its rail (see :func:`rail_axes`)."""
    return rail_axes(values).any(axis=1)
