"""The angular acceleration w' that the lever-arm terms need: a Savitzky-Golay derivative, fed in blocks.

:class:`DerivativeStream` passes on a sample's derivative once the samples its window needs have
come (half a window after it, :data:`armtrack.fusion.lever_arm.DERIVATIVE_WINDOW_S` / 2), and
gives the same values, to the bit, however the signal is cut into blocks:
:func:`armtrack.fusion.lever_arm.angular_acceleration` is one push and a finish. The sample
interval is the median of the first :data:`NOMINAL_INTERVALS` intervals.
"""

from __future__ import annotations

import numpy as np

#: intervals whose median is the nominal sample interval (the first ones)
NOMINAL_INTERVALS = 256


class DerivativeStream:
    """w' (rad/s^2) of rates (n, 3) sampled at times t (s), in blocks.

    window_s: s, the Savitzky-Golay window (odd, at least polyorder + 2 samples); polyorder: its
    polynomial's order. Until it knows the nominal interval (NOMINAL_INTERVALS + 1 samples, or
    the end) it keeps what it was given.
    """

    def __init__(self, window_s: float, polyorder: int):
        self.window_s = window_s
        self.polyorder = polyorder
        self.window: int | None = None
        self.dt: float | None = None
        self.t = np.zeros(0)  # the samples kept: the last `window` filtered ones, then those waiting
        self.x = np.zeros((0, 3))
        self.waiting = 0  # of those kept, the last ones without a derivative yet
        self.started = False  # the first derivatives (the recording's start) are given
        self.coeffs: np.ndarray | None = None  # the window's convolution coefficients

    def push(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Add samples; returns the derivatives (k, 3) of the next k samples waiting."""
        self.t = np.concatenate([self.t, np.asarray(t, float)])
        self.x = np.concatenate([self.x, np.asarray(x, float).reshape(-1, 3)])
        self.waiting += len(t)
        if self.window is None:
            if len(self.t) <= NOMINAL_INTERVALS:
                return np.zeros((0, 3))
            self._setup()
        return self._emit(final=False)

    def finish(self) -> np.ndarray:
        """The derivatives of every sample still waiting."""
        if not self.waiting:
            return np.zeros((0, 3))
        if self.window is None:
            self._setup()
        if len(self.t) < self.window:  # a recording shorter than the window: the plain gradient
            out = np.gradient(self.x, self.t, axis=0) if len(self.t) > 1 else np.zeros_like(self.x)
            self.waiting = 0
            return out[len(out) - len(self.t):]
        return self._emit(final=True)

    def _setup(self) -> None:
        t = self.t
        self.dt = float(np.median(np.diff(t[: NOMINAL_INTERVALS + 1]))) if len(t) > 1 else 1.0
        self.window = max(self.polyorder + 2, int(round(self.window_s / self.dt)) | 1)

    def _emit(self, final: bool) -> np.ndarray:
        from scipy.ndimage import convolve1d
        from scipy.signal import savgol_coeffs, savgol_filter

        half = self.window // 2
        n = len(self.t)
        first = n - self.waiting  # the first waiting sample
        last = n if final else n - half  # the samples whose window is complete
        if last <= first or n < self.window:
            return np.zeros((0, 3))
        if final or not self.started:  # the recording's ends: savgol_filter's polynomial fit there
            d = savgol_filter(self.x, self.window, self.polyorder, deriv=1, delta=self.dt, axis=0)
        else:  # whole windows only: savgol_filter's own convolution, without refitting its coefficients
            if self.coeffs is None:
                self.coeffs = savgol_coeffs(self.window, self.polyorder, deriv=1, delta=self.dt)
            d = convolve1d(self.x, self.coeffs, axis=0, mode="constant")
        self.started = True
        out = d[first:last]
        self.waiting = n - last
        keep = max(self.window, self.waiting + half)  # the window before the first waiting sample
        self.t, self.x = self.t[n - keep:], self.x[n - keep:]
        return out
