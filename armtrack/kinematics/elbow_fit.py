"""An elbow's two axes, the flexion axis in the upper-arm sensor's frame and the pronation axis
in the forearm sensor's, from two fused orientations whose relative heading is one unknown per
window (Laidig et al. 2017; :mod:`.joint_axes` says when a joint is one)."""

from __future__ import annotations

import numpy as np

from armtrack.kinematics.axis_fit import (CORRELATION_S, WINDOW_S, angles, angular_range, axis_uncertainty,
                                          spherical, spherical_derivatives, turn_about, turned, unit, window_sums,
                                          windows)
from armtrack.matrices import batch_times_vector


def _fibonacci_hemisphere(n: int) -> np.ndarray:
    """About n unit vectors spread evenly over the upper hemisphere (an axis and its negative are one)."""
    i = np.arange(2 * n) + 0.5
    polar = np.arccos(1 - 2 * i / (2 * n))
    turn = np.pi * (1 + 5**0.5) * i
    v = np.stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar), np.cos(polar)], axis=1)
    return v[v[:, 2] >= 0]


def _elbow_cost_grid(u: np.ndarray, v: np.ndarray, win: np.ndarray, cos_alpha: float, grid: np.ndarray) -> np.ndarray:
    """Per window (rows), the sum of (u . Rz(delta) v - cos_alpha)^2 at each delta of ``grid``: u (n, 3)
    with v (n, 3) gives (windows, deltas); with m candidates v (n, 3, m), (windows, m, deltas)."""
    u = u[:, :, None] if v.ndim == 3 else u
    a = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]
    b = u[:, 1] * v[:, 0] - u[:, 0] * v[:, 1]
    z = u[:, 2] * v[:, 2] - cos_alpha
    k = int(win.max()) + 1
    s = [window_sums(win, x, k)[..., None] for x in (a * a, b * b, z * z, a * b, a * z, b * z)]
    cg, sg = np.cos(grid), np.sin(grid)
    return cg * cg * s[0] + sg * sg * s[1] + s[2] + 2 * cg * sg * s[3] + 2 * cg * s[4] + 2 * sg * s[5]


def _elbow_residual(p: np.ndarray, r1: np.ndarray, r2: np.ndarray, win: np.ndarray) -> np.ndarray:
    u, v = batch_times_vector(r1, spherical(p[:2])), batch_times_vector(r2, spherical(p[2:4]))
    return u[:, 2] * v[:, 2] + np.einsum("ni,ni->n", u[:, :2], turned(v, p[5:][win])[:, :2]) - p[4]


def _elbow_jacobian(p: np.ndarray, r1: np.ndarray, r2: np.ndarray, win: np.ndarray):
    """The residual's Jacobian, sparse (n, 5 + windows): u . Rz(delta) v - c with u = R1 j1,
    v = R2 j2; d/dj1 = R1^T Rz v, d/dj2 = R2^T Rz^T u, d/dc = -1, d/ddelta = u . Rz' v."""
    from scipy.sparse import csr_matrix
    n = len(win)
    u, v = batch_times_vector(r1, spherical(p[:2])), batch_times_vector(r2, spherical(p[2:4]))
    delta = p[5:][win]
    turned_v = turned(v, delta)
    turned_u = turned(u, -delta)
    g1 = np.einsum("nji,nj->ni", r1, turned_v)
    g2 = np.einsum("nji,nj->ni", r2, turned_u)
    d1, d2 = spherical_derivatives(p[:2]), spherical_derivatives(p[2:4])
    c, s = np.cos(delta), np.sin(delta)
    d_delta = -s * (u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]) + c * (u[:, 1] * v[:, 0] - u[:, 0] * v[:, 1])
    dense = np.column_stack([g1 @ d1[0], g1 @ d1[1], g2 @ d2[0], g2 @ d2[1], -np.ones(n), d_delta])
    rows = np.repeat(np.arange(n), 6)
    cols = np.column_stack([np.tile(np.arange(5), (n, 1)), 5 + win]).ravel()
    return csr_matrix((dense.ravel(), (rows, cols)), shape=(n, len(p)))


def fit_elbow(t_s: np.ndarray, r1: np.ndarray, r2: np.ndarray, j1_hint: np.ndarray):
    """The two axes of an elbow: (j1, j2, cos_alpha, misfit rad, pronation and flexion ranges
    rad, axis uncertainty rad, evidence). A coarse search of j2 over the
    hemisphere with j1 near the hinge fit's (it finds the flexion axis, which an elbow keeps),
    then least squares over both axes, cos(alpha) and each window's heading."""
    from scipy.optimize import least_squares
    win = windows(t_s)
    grid = np.radians(np.arange(0.0, 360.0, 4.0))
    # the coarse search on every third sample and an 8-deg grid of headings
    coarse, coarse_grid = slice(None, None, 3), grid[::2]
    hints = [j1_hint] + [unit(j1_hint + 0.15 * e) for e in np.vstack([np.eye(3), -np.eye(3)])]
    candidates = []
    r1_coarse, win_coarse, j2s = r1[coarse], win[coarse], _fibonacci_hemisphere(120)
    v = batch_times_vector(r2[coarse], j2s.T)
    for j1 in hints:
        cost = _elbow_cost_grid(batch_times_vector(r1_coarse, j1), v, win_coarse, 0.0, coarse_grid).min(axis=-1).sum(axis=0)
        candidates.extend(zip(cost.tolist(), [j1] * len(j2s), j2s))
    candidates.sort(key=lambda c: c[0])
    fits = []
    for _, j1, j2 in candidates[:3]:
        deltas = grid[_elbow_cost_grid(batch_times_vector(r1, j1), batch_times_vector(r2, j2), win, 0.0, grid).argmin(axis=1)]
        p0 = np.r_[angles(j1), angles(j2), 0.0, deltas]
        fits.append(least_squares(_elbow_residual, p0, jac=_elbow_jacobian, args=(r1, r2, win), loss="soft_l1",
                                  f_scale=0.05, tr_solver="lsmr"))
    best = _most_likely(fits, t_s)
    j1, j2 = spherical(best.x[:2]), spherical(best.x[2:4])
    # a residual of the cosine is an angle's (near 90 deg apart): rad
    misfit = float(np.sqrt(np.mean(best.fun**2)))
    # the pronation: the flexion axis seen from S2, R_rel^T j1 (with each window's heading),
    # turns about j2 as the forearm turns; the flexion: the pronation axis seen from S1 about j1
    delta = best.x[5:][win]
    pronation = turn_about(np.einsum("nji,nj->ni", r2, turned(batch_times_vector(r1, j1), -delta)), j2)
    flexion = turn_about(np.einsum("nji,nj->ni", r1, turned(batch_times_vector(r2, j2), delta)), j1)
    return (j1, j2, float(best.x[4]), misfit, angular_range(pronation), angular_range(flexion),
            *axis_uncertainty(best.jac, best.cost, t_s, n_shared=5))


def _most_likely(fits: list, t_s: np.ndarray):
    """Of the fits, the one of least cost; but where others cost no more than the cost's own
    spread (the motion cannot tell them apart), the one whose axes are nearest 90 deg apart,
    as an elbow's are. The spread of a sum of squares over N independent residuals is
    sqrt(2 / N) of it; the fitted samples' errors are correlated over CORRELATION_S, so N is the
    span they cover over CORRELATION_S. (A strapped elbow, 100 Hz: 73.8 deg apart at a cost 0.5 %
    below the 89.8 deg solution's, whose flexion was 2.8 deg off against 6.6.)"""
    least = min(fits, key=lambda f: f.cost)
    covered = len(np.unique(windows(t_s))) * WINDOW_S
    spread = np.sqrt(2.0 / max(covered / CORRELATION_S, 1.0))
    alike = [f for f in fits if f.cost <= least.cost * (1.0 + spread)]
    return min(alike, key=lambda f: (abs(f.x[4]), f.cost))
