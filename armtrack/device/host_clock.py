"""A device clock mapped to the host's: an offset and a drift, estimated as frames arrive.

A frame's arrival on the host is its device time plus the clocks' offset plus a latency that is
never negative (USB, radio, buffers) and mostly small. So the lower envelope of host - device
over time is the offset, and its slope the drift (the two crystals' rate difference, typically
tens of ppm). Per bin of ``bin_s`` device seconds the smallest host - device is kept; the drift
is the least-squares slope through those minima once they span ``min_span_s``, clamped to
+-``max_drift`` (a faster change is not a crystal).

Stamps must be smooth and monotonic even though the estimate improves as the capture goes on,
and stamps already written cannot change. So the mapping is piecewise linear and continuous:
each batch goes on from the last stamp with the current rate, stamp = s_k + (d - d_k)(1 + drift),
and the offset is the envelope's at the first frames (later offset errors would show as a jump;
the slope absorbs them slowly instead).
"""

from __future__ import annotations

import numpy as np


class HostClock:
    """Device seconds to host nanoseconds for one module (see the module docstring)."""

    def __init__(self, bin_s: float = 1.0, min_span_s: float = 5.0, max_drift: float = 1e-3):
        self.bin_s, self.min_span_s, self.max_drift = bin_s, min_span_s, max_drift
        self._bins: dict[int, float] = {}  # bin -> min(host - device), s, host counted from _origin_ns
        self._origin_ns: int | None = None  # host times are kept relative to it (float64 keeps ns)
        self._anchor: tuple[float, int] | None = None  # (device s, host ns) of the last mapped frame
        self.drift = 0.0

    def observe(self, device_s: float, host_ns: int) -> None:
        """A frame with device time ``device_s`` had arrived by ``host_ns``."""
        if self._origin_ns is None:
            self._origin_ns = int(host_ns)
        k = int(device_s // self.bin_s)
        offset = (host_ns - self._origin_ns) / 1e9 - device_s
        if k in self._bins and offset >= self._bins[k]:
            return  # the envelope, and so the drift, is as it was: most arrivals, nothing to refit
        self._bins[k] = offset
        keys = np.array(sorted(self._bins))
        if len(keys) >= 3 and (keys[-1] - keys[0]) * self.bin_s >= self.min_span_s:
            x = (keys + 0.5) * self.bin_s
            y = np.array([self._bins[k] for k in keys])
            slope = np.polyfit(x, y, 1)[0]
            self.drift = float(np.clip(slope, -self.max_drift, self.max_drift))

    def map(self, device_s: np.ndarray) -> np.ndarray:
        """Host ns of device times (increasing, after those mapped before)."""
        d = np.asarray(device_s, float)
        if not len(d):
            return np.zeros(0, np.int64)
        if self._anchor is None:
            offset = min(self._bins.values()) if self._bins else 0.0
            self._anchor = (float(d[0]), (self._origin_ns or 0) + int(round((d[0] + offset) * 1e9)))
        d0, h0 = self._anchor
        host = h0 + np.rint((d - d0) * (1.0 + self.drift) * 1e9).astype(np.int64)
        self._anchor = (float(d[-1]), int(host[-1]))
        return host
