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


def nominal_interval(t: np.ndarray) -> float:
    """s: the median of the first NOMINAL_INTERVALS intervals of the times t (1 with one sample)."""
    return float(np.median(np.diff(t[: NOMINAL_INTERVALS + 1]))) if len(t) > 1 else 1.0


def savgol_window(t: np.ndarray, window_s: float, polyorder: int, dt: float | None = None) -> tuple[int, float]:
    """(window in samples, odd; the nominal interval dt, s) of a Savitzky-Golay derivative over
    ``window_s`` at the times t: dt is :func:`nominal_interval` unless given."""
    dt = nominal_interval(t) if dt is None else dt
    return max(polyorder + 2, int(round(window_s / dt))) | 1, dt  # odd: the derivative at a sample


def derivative_at(t: np.ndarray, x: np.ndarray, index: np.ndarray, window_s: float, polyorder: int,
                  dt: float | None = None) -> np.ndarray:
    """The derivative (k, 3) of x (n, 3) at the samples ``index`` (k,), each at least half a
    window from either end: the same Savitzky-Golay convolution as :class:`DerivativeStream`
    gives inside the recording, computed at those samples only (dt: the recording's nominal
    interval, where t is a part of it)."""
    window, dt = savgol_window(t, window_s, polyorder, dt)
    half = window // 2
    offsets = np.arange(-half, half + 1)
    coeffs = savgol_coeffs(window, polyorder, dt)[::-1]  # the convolution's, as a weighted sum over the window
    return np.einsum("kwj,w->kj", np.asarray(x, float)[np.asarray(index)[:, None] + offsets[None, :]], coeffs)


# scipy.signal's savgol_coeffs, savgol_filter and ndimage's convolve1d, to the bit, in numpy: scipy.signal
# takes a second to import, which the fuse's first block waited for (the GIL held throughout)

def savgol_coeffs(window: int, polyorder: int, dt: float) -> np.ndarray:
    """The Savitzky-Golay first derivative's convolution coefficients (window,), 1/s, at the
    window's centre (odd window): scipy.signal.savgol_coeffs(window, polyorder, deriv=1, delta=dt)."""
    half = window // 2
    x = np.arange(-half, window - half, dtype=float)[::-1]  # reversed: for a convolution
    a = x ** np.arange(polyorder + 1, dtype=float).reshape(-1, 1)
    y = np.zeros(polyorder + 1)
    y[1] = 1.0 / dt
    return np.linalg.lstsq(a, y, rcond=np.finfo(float).eps * max(a.shape))[0]


def convolved(x: np.ndarray, coeffs: np.ndarray, a: int, b: int) -> np.ndarray:
    """The convolution of x (n, k) with coeffs (odd length w) along axis 0 at samples a..b-1
    (each at least w // 2 from either end): ndimage.convolve1d's sums, in its order (the
    last tap first, then the others in turn), a tap at a time over the samples."""
    w = coeffs[::-1]
    taps, half = len(w), len(w) // 2
    out = w[taps - 1] * x[a + taps - 1 - half:b + taps - 1 - half]
    term = np.empty_like(out)
    for j in range(taps - 1):
        out += np.multiply(w[j], x[a + j - half:b + j - half], out=term)
    return out


def edge_derivative(x: np.ndarray, at: np.ndarray, polyorder: int, dt: float) -> np.ndarray:
    """The derivative (k, 3) at the positions ``at`` (k,) of a window x (w, 3) of the
    least-squares polynomial of order polyorder through it: what savgol_filter's ``interp`` mode
    gives at a recording's first and last half windows (its scaled polyfit, polyder, polyval)."""
    window = len(x)
    powers = np.arange(polyorder + 1, dtype=float)[::-1]
    lhs = np.arange(window, dtype=float)[:, None] ** powers[None, :]
    scale = np.sqrt(np.sum(lhs * lhs, axis=0))
    lhs /= scale
    c = np.linalg.lstsq(lhs, x, rcond=window * np.finfo(float).eps)[0]
    c = (c.T / scale).T
    dp = c[:-1] * np.arange(polyorder, 0, -1, dtype=float).reshape(-1, 1)
    pos = np.asarray(at, float).reshape(-1, 1)
    y = np.zeros_like(pos)
    for row in dp:
        y = y * pos + row
    return y / dt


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
        self.window, self.dt = savgol_window(self.t, self.window_s, self.polyorder)

    def _emit(self, final: bool) -> np.ndarray:
        half = self.window // 2
        n = len(self.t)
        first = n - self.waiting  # the first waiting sample
        last = n if final else n - half  # the samples whose window is complete
        if last <= first or n < self.window:
            return np.zeros((0, 3))
        if self.coeffs is None:
            self.coeffs = savgol_coeffs(self.window, self.polyorder, self.dt)
        out = np.empty((last - first, 3))
        a, b = max(first, half), min(last, n - half)  # whole windows: the convolution
        if b > a:
            out[a - first:b - first] = convolved(self.x, self.coeffs, a, b)
        # the recording's ends: the polynomial fit through the first or last window there
        if first < half:
            out[:half - first] = edge_derivative(self.x[:self.window], np.arange(first, half), self.polyorder, self.dt)
        if last > n - half:
            lo = max(first, n - half)
            out[lo - first:] = edge_derivative(self.x[n - self.window:], np.arange(lo, last) - (n - self.window),
                                               self.polyorder, self.dt)
        self.waiting = n - last
        keep = max(self.window, self.waiting + half)  # the window before the first waiting sample
        self.t, self.x = self.t[n - keep:], self.x[n - keep:]
        return out
