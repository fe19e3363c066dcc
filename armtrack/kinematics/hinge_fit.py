"""A hinge's axis in each sensor's frame, from two fused orientations and two gyros (no pose,
any mounts; :mod:`.joint_axes` says when a joint is one): the inclination, then the windowed
orientations, then the gyros."""

from __future__ import annotations

import numpy as np

from armtrack.kinematics.axis_fit import (angles, axis_uncertainty, spherical, spherical_derivatives,
                                          turn_about, turned, unit, windows)
from armtrack.matrices import batch_times_vector
from armtrack.units import DEG

#: the gyro step's weakest direction must carry this much (rad/s of residual per rad of axis, rms)
MIN_GYRO_EVIDENCE = 0.05
#: and move the axes less than this from the orientations' fit, rad
MAX_GYRO_SHIFT = 10.0 * DEG


def _xy_sums(u: np.ndarray, v: np.ndarray, win: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per window, A = sum of u_xy . v_xy and B = sum of (u_xy x v_xy)_z: the turn about the
    vertical that best maps v onto u is atan2(B, A)."""
    k = int(win.max()) + 1
    return (np.bincount(win, u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1], k),
            np.bincount(win, u[:, 1] * v[:, 0] - u[:, 0] * v[:, 1], k))


def _hinge_heading(u: np.ndarray, v: np.ndarray, win: np.ndarray) -> np.ndarray:
    """Per window, the turn delta about the vertical that best maps v onto u (closed form)."""
    a, b = _xy_sums(u, v, win)
    return np.arctan2(b, a)


def _hinge_residual(p: np.ndarray, r1: np.ndarray, r2: np.ndarray, win: np.ndarray) -> np.ndarray:
    u, v = batch_times_vector(r1, spherical(p[:2])), batch_times_vector(r2, spherical(p[2:]))
    return (u - turned(v, _hinge_heading(u, v, win)[win])).ravel()


def _hinge_jacobian(p: np.ndarray, r1: np.ndarray, r2: np.ndarray, win: np.ndarray) -> np.ndarray:
    """The residual's Jacobian (3n, 4): u - Rz(delta) v with u = R1 j1, v = R2 j2 and each
    window's delta = atan2(B, A) of :func:`_xy_sums`, so d delta = (A dB - B dA) / (A^2 + B^2),
    the sums being bilinear in u and v. (Finite differences took five residuals a step.)"""
    u, v = batch_times_vector(r1, spherical(p[:2])), batch_times_vector(r2, spherical(p[2:]))
    a, b = _xy_sums(u, v, win)
    delta = np.arctan2(b, a)[win]
    c, s = np.cos(delta), np.sin(delta)
    # Rz'(delta) v, the residual's change per radian of delta (with its minus sign)
    dturn = np.stack([s * v[:, 0] + c * v[:, 1], s * v[:, 1] - c * v[:, 0], np.zeros(len(v))], axis=1)
    norm2 = np.maximum(a * a + b * b, 1e-300)
    out = np.empty((3 * len(u), 4))
    for col in range(4):
        if col < 2:  # j1's angles move u
            d = batch_times_vector(r1, spherical_derivatives(p[:2])[col])
            da, db = _xy_sums(d, v, win)
            direct = d
        else:  # j2's move v
            d = batch_times_vector(r2, spherical_derivatives(p[2:])[col - 2])
            da, db = _xy_sums(u, d, win)
            direct = -turned(d, delta)
        ddelta = ((a * db - b * da) / norm2)[win]
        out[:, col] = (direct + dturn * ddelta[:, None]).ravel()
    return out


def _gyro_residual(p: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.cross(w1, spherical(p[:2])), axis=1) - np.linalg.norm(np.cross(w2, spherical(p[2:])), axis=1)


def _gyro_jacobian(p: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> np.ndarray:
    """d|w x j|/dj = (|w|^2 j - (w . j) w) / |w x j|, chained through the axes' angles."""
    out = np.empty((len(w1), 4))
    for k, (w, sign) in enumerate(((w1, 1.0), (w2, -1.0))):
        q = p[2 * k:2 * k + 2]
        j = spherical(q)
        wj = w @ j
        norm = np.maximum(np.linalg.norm(np.cross(w, j), axis=1), 1e-12)
        grad = (np.einsum("ni,ni->n", w, w)[:, None] * j[None, :] - wj[:, None] * w) / norm[:, None]
        d_polar, d_azimuth = spherical_derivatives(q)
        out[:, 2 * k], out[:, 2 * k + 1] = sign * (grad @ d_polar), sign * (grad @ d_azimuth)
    return out


def hinge_from_tilt(up1: np.ndarray, up2: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Step 1: j1, j2 from up1 . j1 = up2 . j2; and the evidence, the second smallest singular
    value of [up1, -up2] per sample (the smallest is ~0 for a hinge)."""
    m = np.hstack([up1, -up2])
    values, vectors = np.linalg.eigh(m.T @ m)
    x = vectors[:, 0]
    spread = float(np.sqrt(max(values[1], 0.0) / len(m)))
    return unit(x[:3]), unit(x[3:]), spread


def fit_hinge(t_s: np.ndarray, r1: np.ndarray, r2: np.ndarray, w1: np.ndarray, w2: np.ndarray):
    """Steps 1-3 on the fit samples: (j1, j2, misfit rad, tilt spread, the orientation fit's axis
    uncertainty rad)."""
    from scipy.optimize import least_squares  # here, not at import: the CLI starts faster
    j1, j2, spread = hinge_from_tilt(r1[:, 2, :], r2[:, 2, :])
    win = windows(t_s)
    best = None
    for sign in (1.0, -1.0):  # the null vector fixes the pair's relative sign only up to noise
        fit = least_squares(_hinge_residual, np.r_[angles(j1), angles(sign * j2)], jac=_hinge_jacobian,
                            args=(r1, r2, win), loss="soft_l1", f_scale=0.05)
        if best is None or fit.cost < best.cost:
            best = fit
    j1, j2 = spherical(best.x[:2]), spherical(best.x[2:])
    misfit = float(np.sqrt(np.mean(_hinge_residual(best.x, r1, r2, win).reshape(-1, 3) ** 2) * 3))
    sigma, _ = axis_uncertainty(best.jac, best.cost, t_s)
    gyro = least_squares(_gyro_residual, best.x, jac=_gyro_jacobian, args=(w1, w2), loss="soft_l1", f_scale=0.1)
    g1, g2 = spherical(gyro.x[:2]), spherical(gyro.x[2:])
    # the gyro constraint is blind to the signs: keep the orientation fit's, which pairs them
    g1, g2 = (g1 if g1 @ j1 >= 0 else -g1), (g2 if g2 @ j2 >= 0 else -g2)
    # Keep the gyros' axes where they are determined: the rates across the axis must have
    # turned in more than one direction (the Jacobian's weakest direction, in rad/s of residual
    # per rad of axis, rms over the samples) and stayed in the orientations' basin. (The
    # orientations' own misfit is no judge: their tilt errors bend the axes they fit.)
    weakest = np.linalg.svd(gyro.jac, compute_uv=False)[-1] / np.sqrt(len(w1))
    moved = max(np.arccos(min(1.0, abs(g1 @ j1))), np.arccos(min(1.0, abs(g2 @ j2))))
    if weakest >= MIN_GYRO_EVIDENCE and moved <= MAX_GYRO_SHIFT:
        j1, j2 = g1, g2
        misfit = float(np.sqrt(np.mean(_hinge_residual(np.r_[angles(j1), angles(j2)], r1, r2, win)
                                       .reshape(-1, 3) ** 2) * 3))
    return j1, j2, misfit, spread, sigma


def hinge_flexion(r1: np.ndarray, r2: np.ndarray, win: np.ndarray, j1: np.ndarray, j2: np.ndarray) -> np.ndarray:
    """A hinge's flexion (n,) rad, up to a constant, at the fit samples: a direction fixed in the
    forearm normal to its axis, seen from S1 through each window's relative heading, turning about j1."""
    u, v = batch_times_vector(r1, j1), batch_times_vector(r2, j2)
    delta = _hinge_heading(u, v, win)[win]
    e = unit(np.cross(j2, [1.0, 0.0, 0.0]) if abs(j2[0]) < 0.9 else np.cross(j2, [0.0, 1.0, 0.0]))
    return turn_about(np.einsum("nji,nj->ni", r1, turned(batch_times_vector(r2, e), delta)), j1)
