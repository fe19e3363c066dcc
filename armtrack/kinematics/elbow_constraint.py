"""The elbow's two degrees of freedom as a heading reference for the forearm.

The elbow flexes about x of U and turns about y of F, so the forearm's long axis is always
perpendicular to the upper arm's flexion axis: x_U . y_F = 0. A forearm whose heading drifts
(6-axis fusion, or a magnetometer disturbed near the hand) breaks that whenever the axes are not
vertical. A rotation delta of the forearm about the world's vertical restores it:

    v(delta) = x_U . Rz(delta) y_F = A cos(delta) + B sin(delta) + C,
    A = x0 y0 + x1 y1,  B = x1 y0 - x0 y1,  C = x2 y2      (world components)

The sums of v^2 are formed per window of ``window_s`` seconds, on a grid of 0.1 deg of delta for
all windows at once, and delta(t) is the path through them of least total cost whose rate stays
below ``max_rate_deg_s`` (see the code for why one window alone is not enough). The cost's
curvature at delta says how well it is determined (near zero when the arm hangs still, both axes
horizontal, and the constraint says nothing about the heading). The result needs no magnetometer on the forearm, only the upper arm's
heading (after Laidig et al., 2017, who use the same constraint for magnetometer-free
relative heading).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the delta grid, rad
_GRID = np.radians(np.arange(-180.0, 180.0, 0.1))


@dataclass(frozen=True)
class HeadingCorrection:
    """delta (n,) rad: the forearm's heading correction at each sample; weight (n,): the
    information behind it (0: none, kept from the neighbours)."""

    delta: np.ndarray
    weight: np.ndarray


def _window_sums(values: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Sums of the columns of ``values`` (n, k) per window index (n,)."""
    k = int(window.max()) + 1
    return np.stack([np.bincount(window, weights=values[:, i], minlength=k) for i in range(values.shape[1])], axis=1)


def forearm_heading_correction(t_s: np.ndarray, r_upper: np.ndarray, r_forearm: np.ndarray,
                               window_s: float = 1.0, max_rate_deg_s: float = 5.0) -> HeadingCorrection:
    """delta(t) that keeps x_U perpendicular to y_F, for R_W<-U and R_W<-F (n, 3, 3)."""
    from scipy.ndimage import minimum_filter1d  # here, not at import: the CLI starts faster
    t = np.asarray(t_s, float)
    x = r_upper[:, :, 0]
    y = r_forearm[:, :, 1]
    a = x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1]
    b = x[:, 1] * y[:, 0] - x[:, 0] * y[:, 1]
    c = x[:, 2] * y[:, 2]
    window = ((t - t[0]) // window_s).astype(np.int64)
    s = _window_sums(np.column_stack([a * a, b * b, c * c, a * b, a * c, b * c]), window)
    cg, sg = np.cos(_GRID)[None, :], np.sin(_GRID)[None, :]
    cost = (cg**2 * s[:, [0]] + sg**2 * s[:, [1]] + s[:, [2]] + 2 * cg * sg * s[:, [3]]
            + 2 * cg * s[:, [4]] + 2 * sg * s[:, [5]])  # (windows, grid)
    # One window's cost can have two equal minima: with the upper arm hanging (x_U horizontal)
    # delta and delta + 180 deg both satisfy the constraint. The heading drifts slowly, so the
    # path through the windows is found by min-sum dynamic programming: from one window to the
    # next delta may change by at most max_rate_deg_s * window_s at no cost; each window's delta is
    # the minimum of its cost plus the best costs to reach it from either end (a forward and a
    # backward pass of minimum filters, no per-sample loop). A faint pull towards delta = 0
    # (trust the fused heading) settles a recording that never resolves the ambiguity.
    reach = max(1, int(round(np.radians(max_rate_deg_s) * window_s / (_GRID[1] - _GRID[0]))))
    cost = cost + 1e-9 * (cost.max() + 1.0) * (1.0 - np.cos(_GRID))[None, :]
    forward = np.empty_like(cost)
    backward = np.empty_like(cost)
    forward[0] = cost[0]
    for k in range(1, len(cost)):
        forward[k] = cost[k] + minimum_filter1d(forward[k - 1], 2 * reach + 1, mode="wrap")
    backward[-1] = 0.0
    for k in range(len(cost) - 2, -1, -1):
        backward[k] = minimum_filter1d(backward[k + 1] + cost[k + 1], 2 * reach + 1, mode="wrap")
    total = forward + backward
    best = np.argmin(total, axis=1)
    # information: the window's own cost curvature at its delta
    step = _GRID[1] - _GRID[0]
    rows = np.arange(len(best))
    lo, hi = (best - 1) % len(_GRID), (best + 1) % len(_GRID)
    curvature = np.maximum((cost[rows, lo] - 2 * cost[rows, best] + cost[rows, hi]) / step**2, 0.0)
    counts = np.bincount(window).astype(float)
    centres = np.bincount(window, weights=t) / np.maximum(counts, 1.0)
    delta = np.interp(t, centres, np.unwrap(_GRID[best]))
    return HeadingCorrection((delta + np.pi) % (2 * np.pi) - np.pi, np.interp(t, centres, curvature))


def apply_heading_correction(r_forearm: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Rz(delta) R_W<-F (n, 3, 3): the forearm turned about the world's vertical."""
    c, s = np.cos(delta), np.sin(delta)
    rz = np.zeros((len(delta), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    return rz @ r_forearm
