"""The numba kernels of the joint filter: the relative orientation of two sensors across a joint.

Nominal state: q = q_S1<-S2, the distal sensor's orientation in the proximal sensor's frame.
Error state: dtheta (3), in S2 (q_true = q (x) exp(dtheta)). Per sample k:

- predict from both gyros: q <- d1^-1 (x) q (x) d2, d_i = exp(phi_i), phi_i the rotation
  increment of sensor i over the step (:func:`~armtrack.fusion.ekf_steps.increment`, the same
  strapdown as fusion); dtheta <- D2^T dtheta + n2 - R^T n1, so F = D2^T and
  Q = (2 gyro_var dt + scale_var (|w1|^2 + |w2|^2) dt^2) I;
- update, tilt: both sensors' fused attitudes say where up is, u1 (in S1) and u2 (in S2); for
  the true q, u2 = R^T u1, so the residual u2 - R^T u1 = [h x] dtheta (h = R^T u1) along two
  normals of h. No heading enters: this is what two 6-axis filters know in common;
- update, joint: a hinge keeps its axis, j1 (in S1) = R j2 (j2 in S2): residual j1 - R j2 =
  -R [j2 x] dtheta along two normals of j1; an elbow (flexion axis j1 fixed in S1, pronation
  axis j2 fixed in S2) keeps the angle between them, j1 . R j2 = cos(alpha): residual
  cos(alpha) - j1 . R j2 = (j2 x R^T j1) . dtheta. This is the heading's information;
- update, magnetometer (where the caller trusts both fields, ``mag_dt`` > 0): the two sensors
  see the same field, m2 = R^T m1 (unit vectors), as the tilt, unless the two directions
  disagree through the prediction by more than the gate (a disturbance near one sensor); with
  ``mag_var`` 0 the fields' residuals are measured and nothing is updated (the pass that
  measures the fields' error level against the joint without them);
- feed dtheta back into q, reset it.

Every scalar update is in Joseph form. The pass backwards is the Rauch-Tung-Striebel smoother
on the error state (as :mod:`armtrack.fusion.rts` for one sensor), run over windows: a sample's
smoothed value uses the data up to ``lag`` samples after the end of its block, no further
(:class:`armtrack.kinematics.joint_filter.JointFilterStream` runs :func:`smooth_range` over
each), so that a recording read in blocks gives the same result as one read whole, and the
estimate never waits longer than the lag for the future.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from armtrack.fusion.ekf_steps import arctan2_near_axis, exp_right, increment, log_between, rotation_matrix
from armtrack.kernel_cache import refresh

#: joint kinds of :class:`JointCoefficients`.kind
HINGE, ELBOW = 1, 2
#: per-sample flags (``flags`` output)
FLAG_TILT = 1
FLAG_JOINT = 2
FLAG_MAG = 4
FLAG_MAG_GATED = 8


class JointCoefficients(NamedTuple):
    """What the kernels need, derived from :class:`~armtrack.kinematics.joint_filter.JointFilterSettings`."""

    gyro_var: float  # rad^2/s: one gyro's white rate noise density squared
    scale_var: float  # fraction^2: gyro scale-factor error
    tilt_var: float  # rad^2 s: the fused tilt's error, as white noise density (sigma^2 * 2 tau)
    joint_var: float  # rad^2 s: the joint model's error (mounts that wobble, a joint not quite ideal)
    mag_var: float  # rad^2 s: the field direction's error (0: residuals measured, no update)
    cos_mag_gate: float  # the two fields' directions, through the prediction, closer than this angle's cosine are left out
    kind: int  # HINGE or ELBOW
    cos_alpha: float  # elbow: cosine of the angle between the two axes
    average_samples: bool  # gyro samples are means over their period (else instantaneous)


@njit(cache=True, inline="always", error_model="numpy")
def _scalar_update(P, dx, h0, h1, h2, innov, r):
    """dx += k (innov - h dx) for the scalar observation h . dtheta with variance r (Joseph form)."""
    ph0 = P[0, 0] * h0 + P[0, 1] * h1 + P[0, 2] * h2
    ph1 = P[1, 0] * h0 + P[1, 1] * h1 + P[1, 2] * h2
    ph2 = P[2, 0] * h0 + P[2, 1] * h1 + P[2, 2] * h2
    s = r + h0 * ph0 + h1 * ph1 + h2 * ph2
    e = innov - (h0 * dx[0] + h1 * dx[1] + h2 * dx[2])
    k0, k1, k2 = ph0 / s, ph1 / s, ph2 / s
    dx[0] += k0 * e
    dx[1] += k1 * e
    dx[2] += k2 * e
    kk = (k0, k1, k2)
    ph = (ph0, ph1, ph2)
    for i in range(3):
        for j in range(i, 3):
            v = P[i, j] - kk[i] * ph[j] - ph[i] * kk[j] + s * kk[i] * kk[j]
            P[i, j] = v
            P[j, i] = v


@njit(cache=True, inline="always", error_model="numpy")
def _normals(x, y, z):
    """Two unit vectors normal to the unit vector (x, y, z) and to each other."""
    if abs(x) < 0.9:
        ax, ay, az = 0.0, z, -y  # (x, y, z) x e_x
    else:
        ax, ay, az = -z, 0.0, x  # (x, y, z) x e_y
    n = np.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / n, ay / n, az / n
    return ax, ay, az, y * az - z * ay, z * ax - x * az, x * ay - y * ax


@njit(cache=True, inline="always", error_model="numpy")
def _direction_update(P, dx, r, u1, u2, k, var):
    """Observe u2[k] = R^T u1[k] (unit vectors in S2 and S1): two scalar updates, H = [h x]."""
    hx = r[0] * u1[k, 0] + r[3] * u1[k, 1] + r[6] * u1[k, 2]
    hy = r[1] * u1[k, 0] + r[4] * u1[k, 1] + r[7] * u1[k, 2]
    hz = r[2] * u1[k, 0] + r[5] * u1[k, 1] + r[8] * u1[k, 2]
    ex, ey, ez = u2[k, 0] - hx, u2[k, 1] - hy, u2[k, 2] - hz
    ax, ay, az, bx, by, bz = _normals(hx, hy, hz)
    # a . (h x dtheta) = dtheta . (a x h)
    _scalar_update(P, dx, ay * hz - az * hy, az * hx - ax * hz, ax * hy - ay * hx, ax * ex + ay * ey + az * ez, var)
    _scalar_update(P, dx, by * hz - bz * hy, bz * hx - bx * hz, bx * hy - by * hx, bx * ex + by * ey + bz * ez, var)


@njit(cache=True, nogil=True, error_model="numpy")
def joint_forward(t, w1, w2, u1, u2, m1, m2, mag_dt, j1, j2, c: JointCoefficients, q0, P0, start,
                  q_f, p_f, q_p, p_p, d2_out, residual, tilt_residual, mag_residual, flags):
    """The forward pass over samples start .. n-1 from the state (q0, P0) before sample ``start``
    (at ``start`` = 0: the state at sample 0, before its updates).

    Inputs, all at the same times t (n,) s: bias-corrected rates w1, w2 (n, 3) rad/s; up
    directions u1 (n, 3) in S1 and u2 in S2; unit fields m1, m2 (n, 3) and mag_dt (n,) s, the
    interval a trusted field sample stands for (0: none here); the joint's axes j1 (3,) in S1,
    j2 (3,) in S2.
    Outputs per sample: q_f (n, 4) filtered; p_f (n, 6) its covariance (xx, xy, xz, yy, yz, zz);
    q_p, p_p: the prediction before the updates; d2_out (n, 4) the forearm's increment (for the
    pass backwards); residual (n,) rad: the joint model's misfit after the prediction;
    tilt_residual (n,) rad: the angle between the tilts the gyros predict and the two filters
    give, after the prediction; mag_residual (n, 3): where a field sample passed the gate
    (FLAG_MAG), m2 - R^T m1 after the prediction, in S2 (its norm about the angle between the
    two directions, rad; 0 elsewhere); flags.
    Returns the state after the last sample (q (4,), P (3, 3)).
    """
    n = t.shape[0]
    P = P0.copy()
    dx = np.zeros(3)
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    for k in range(start, n):
        d2w, d2x, d2y, d2z = 1.0, 0.0, 0.0, 0.0
        if k > 0:
            step = t[k] - t[k - 1]
            p1x, p1y, p1z = increment(t, w1, k, c.average_samples)
            p2x, p2y, p2z = increment(t, w2, k, c.average_samples)
            # q <- d1^-1 (x) q (x) d2: left-multiplying by exp(-phi1) is q (x) exp(-R^T phi1)
            r = rotation_matrix(qw, qx, qy, qz)
            bx = r[0] * p1x + r[3] * p1y + r[6] * p1z
            by = r[1] * p1x + r[4] * p1y + r[7] * p1z
            bz = r[2] * p1x + r[5] * p1y + r[8] * p1z
            qw, qx, qy, qz = exp_right(qw, qx, qy, qz, -bx, -by, -bz)
            qw, qx, qy, qz = exp_right(qw, qx, qy, qz, p2x, p2y, p2z)
            d2w, d2x, d2y, d2z = exp_right(1.0, 0.0, 0.0, 0.0, p2x, p2y, p2z)
            f = rotation_matrix(d2w, d2x, d2y, d2z)  # D2; F = D2^T
            # P <- D2^T P D2 + Q
            tmp = np.empty((3, 3))
            for i in range(3):
                for j in range(3):
                    tmp[i, j] = f[0 * 3 + i] * P[0, j] + f[1 * 3 + i] * P[1, j] + f[2 * 3 + i] * P[2, j]
            for i in range(3):
                for j in range(3):
                    P[i, j] = tmp[i, 0] * f[0 * 3 + j] + tmp[i, 1] * f[1 * 3 + j] + tmp[i, 2] * f[2 * 3 + j]
            w1n = w1[k, 0] ** 2 + w1[k, 1] ** 2 + w1[k, 2] ** 2
            w2n = w2[k, 0] ** 2 + w2[k, 1] ** 2 + w2[k, 2] ** 2
            qv = 2.0 * c.gyro_var * step + c.scale_var * (w1n + w2n) * step * step
            for i in range(3):
                P[i, i] += qv
            for i in range(3):
                for j in range(i):
                    m = 0.5 * (P[i, j] + P[j, i])
                    P[i, j] = m
                    P[j, i] = m
        else:
            step = t[1] - t[0] if n > 1 else 1.0
        q_p[k, 0], q_p[k, 1], q_p[k, 2], q_p[k, 3] = qw, qx, qy, qz
        p_p[k, 0], p_p[k, 1], p_p[k, 2], p_p[k, 3], p_p[k, 4], p_p[k, 5] = P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2]
        d2_out[k, 0], d2_out[k, 1], d2_out[k, 2], d2_out[k, 3] = d2w, d2x, d2y, d2z
        dx[0] = 0.0
        dx[1] = 0.0
        dx[2] = 0.0
        r = rotation_matrix(qw, qx, qy, qz)
        flag = 0
        # white-noise densities to per-sample variances: a correlated error of variance s^2 and
        # correlation time tau acts on the estimate like white noise of density 2 tau s^2
        hx = r[0] * u1[k, 0] + r[3] * u1[k, 1] + r[6] * u1[k, 2]
        hy = r[1] * u1[k, 0] + r[4] * u1[k, 1] + r[7] * u1[k, 2]
        hz = r[2] * u1[k, 0] + r[5] * u1[k, 1] + r[8] * u1[k, 2]
        cx, cy, cz = hy * u2[k, 2] - hz * u2[k, 1], hz * u2[k, 0] - hx * u2[k, 2], hx * u2[k, 1] - hy * u2[k, 0]
        tilt_residual[k] = arctan2_near_axis(np.sqrt(cx * cx + cy * cy + cz * cz),
                                             hx * u2[k, 0] + hy * u2[k, 1] + hz * u2[k, 2])
        if c.tilt_var > 0:
            _direction_update(P, dx, r, u1, u2, k, c.tilt_var / step)
            flag |= FLAG_TILT
        # the joint
        if c.kind == HINGE:
            hx = r[0] * j2[0] + r[1] * j2[1] + r[2] * j2[2]
            hy = r[3] * j2[0] + r[4] * j2[1] + r[5] * j2[2]
            hz = r[6] * j2[0] + r[7] * j2[1] + r[8] * j2[2]
            ex, ey, ez = j1[0] - hx, j1[1] - hy, j1[2] - hz
            ax, ay, az, bx, by, bz = _normals(j1[0], j1[1], j1[2])
            residual[k] = np.sqrt(ex * ex + ey * ey + ez * ez)
            for e_x, e_y, e_z in ((ax, ay, az), (bx, by, bz)):
                # a . (-R [j2 x] dtheta) = -dtheta . ((R^T a) x j2)
                sx = r[0] * e_x + r[3] * e_y + r[6] * e_z
                sy = r[1] * e_x + r[4] * e_y + r[7] * e_z
                sz = r[2] * e_x + r[5] * e_y + r[8] * e_z
                _scalar_update(P, dx, -(sy * j2[2] - sz * j2[1]), -(sz * j2[0] - sx * j2[2]), -(sx * j2[1] - sy * j2[0]),
                               e_x * ex + e_y * ey + e_z * ez, c.joint_var / step)
        else:
            # R^T j1: the flexion axis seen from S2
            sx = r[0] * j1[0] + r[3] * j1[1] + r[6] * j1[2]
            sy = r[1] * j1[0] + r[4] * j1[1] + r[7] * j1[2]
            sz = r[2] * j1[0] + r[5] * j1[1] + r[8] * j1[2]
            e = c.cos_alpha - (sx * j2[0] + sy * j2[1] + sz * j2[2])
            residual[k] = abs(e)
            _scalar_update(P, dx, j2[1] * sz - j2[2] * sy, j2[2] * sx - j2[0] * sz, j2[0] * sy - j2[1] * sx, e,
                           c.joint_var / step)
        flag |= FLAG_JOINT
        mag_residual[k, 0], mag_residual[k, 1], mag_residual[k, 2] = 0.0, 0.0, 0.0
        if mag_dt[k] > 0:
            # a disturbance near one sensor turns its field: the two directions, through the
            # predicted relative orientation, must agree within the gate
            hx = r[0] * m1[k, 0] + r[3] * m1[k, 1] + r[6] * m1[k, 2]
            hy = r[1] * m1[k, 0] + r[4] * m1[k, 1] + r[7] * m1[k, 2]
            hz = r[2] * m1[k, 0] + r[5] * m1[k, 1] + r[8] * m1[k, 2]
            if m2[k, 0] * hx + m2[k, 1] * hy + m2[k, 2] * hz >= c.cos_mag_gate:
                mag_residual[k, 0], mag_residual[k, 1], mag_residual[k, 2] = m2[k, 0] - hx, m2[k, 1] - hy, m2[k, 2] - hz
                if c.mag_var > 0:
                    _direction_update(P, dx, r, m1, m2, k, c.mag_var / mag_dt[k])
                flag |= FLAG_MAG
            else:
                flag |= FLAG_MAG_GATED
        qw, qx, qy, qz = exp_right(qw, qx, qy, qz, dx[0], dx[1], dx[2])
        q_f[k, 0], q_f[k, 1], q_f[k, 2], q_f[k, 3] = qw, qx, qy, qz
        p_f[k, 0], p_f[k, 1], p_f[k, 2], p_f[k, 3], p_f[k, 4], p_f[k, 5] = P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2]
        flags[k] = flag
    return np.array([qw, qx, qy, qz]), P


@njit(cache=True, inline="always", error_model="numpy")
def _inverse_sym(a, b, c_, d, e, f):
    """The inverse of the symmetric [[a, b, c], [b, d, e], [c, e, f]] as its six entries."""
    A = d * f - e * e
    B = c_ * e - b * f
    C = b * e - c_ * d
    det = a * A + b * B + c_ * C
    inv = 1.0 / det if det != 0 else 0.0
    return A * inv, B * inv, C * inv, (a * f - c_ * c_) * inv, (b * c_ - a * e) * inv, (a * d - b * b) * inv


@njit(cache=True, nogil=True, error_model="numpy")
def smooth_range(q_f, p_f, q_p, p_p, d2, first, last, q_s):
    """The pass backwards from sample ``last`` (its filtered state taken as smoothed) down to
    ``first``: dx_s(k) = P(k|k) F^T P(k+1|k)^-1 Log(q_p(k+1)^-1 (x) q_s(k+1)), F = D2(k+1)^T,
    q_s(k) = q_f(k) (x) exp(dx_s(k)). Writes q_s[first:last + 1]."""
    for i in range(4):
        q_s[last, i] = q_f[last, i]
    for k in range(last - 1, first - 1, -1):
        vx, vy, vz = log_between(q_p[k + 1, 0], q_p[k + 1, 1], q_p[k + 1, 2], q_p[k + 1, 3],
                                 q_s[k + 1, 0], q_s[k + 1, 1], q_s[k + 1, 2], q_s[k + 1, 3])
        i00, i01, i02, i11, i12, i22 = _inverse_sym(p_p[k + 1, 0], p_p[k + 1, 1], p_p[k + 1, 2], p_p[k + 1, 3],
                                                     p_p[k + 1, 4], p_p[k + 1, 5])
        y0 = i00 * vx + i01 * vy + i02 * vz
        y1 = i01 * vx + i11 * vy + i12 * vz
        y2 = i02 * vx + i12 * vy + i22 * vz
        # F^T y = D2 y
        f = rotation_matrix(d2[k + 1, 0], d2[k + 1, 1], d2[k + 1, 2], d2[k + 1, 3])
        z0 = f[0] * y0 + f[1] * y1 + f[2] * y2
        z1 = f[3] * y0 + f[4] * y1 + f[5] * y2
        z2 = f[6] * y0 + f[7] * y1 + f[8] * y2
        s0 = p_f[k, 0] * z0 + p_f[k, 1] * z1 + p_f[k, 2] * z2
        s1 = p_f[k, 1] * z0 + p_f[k, 3] * z1 + p_f[k, 4] * z2
        s2 = p_f[k, 2] * z0 + p_f[k, 4] * z1 + p_f[k, 5] * z2
        q_s[k, 0], q_s[k, 1], q_s[k, 2], q_s[k, 3] = exp_right(q_f[k, 0], q_f[k, 1], q_f[k, 2], q_f[k, 3], s0, s1, s2)


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
