"""The gyro's white rate noise as a recording shows it where the sensor is quietest (offline).

A still sensor's rate samples differ from one to the next by their white noise alone (the bias
and a slow motion change little in one interval), so the variance of the first differences,
halved, is one sample's noise variance, and times the interval its density squared. Over windows
of :data:`WINDOW_S`, the window at :data:`QUANTILE` of that variance is the quiet part of the
recording: BROAD's trials rest about a third of the time, and there it gives 0.005-0.006
deg/s/sqrt(Hz) on every trial, as the datasheet of such a MEMS gyro would. Where the sensor never
rests the quietest windows still move, and the figure comes out larger: callers take the least of
it and their setting.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

#: s, the window over which each variance is taken; the fraction of the windows quieter than the one taken
WINDOW_S = 1.0
QUANTILE = 0.1


def quiet_noise_density(blocks: Callable[[], Iterable[np.ndarray]], dt: float) -> float:
    """rad/s/sqrt(Hz): the white noise density of the rates that ``blocks()`` yields in order,
    (k, 3) rad/s each, at nominal interval ``dt`` (s); inf when the recording is shorter than a
    window. The windows are counted from the first sample, across blocks, so that any cut of the
    recording gives the same figure. Memory: a window's samples, and one number per window."""
    w = max(8, int(round(WINDOW_S / dt))) if dt > 0 else 0
    if w == 0:
        return float("inf")
    parts, held = [], np.zeros((0, 3))
    for gyro in blocks():
        x = np.concatenate([held, np.asarray(gyro, float)])
        n = len(x) // w
        if n:
            d = np.diff(x[:n * w].reshape(n, w, 3), axis=1)
            parts.append((d * d).mean(axis=(1, 2)) / 2.0)
        held = x[n * w:]
    if not parts:
        return float("inf")
    return float(np.sqrt(np.quantile(np.concatenate(parts), QUANTILE) * dt))
