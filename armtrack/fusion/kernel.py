"""The numba kernel of the error-state Kalman filter (paper section 4.1, eqs. 5-8).

Nominal state: attitude q = q_W<-S and gyro bias b. Error state dx = [dtheta, db] (6), with
dtheta the attitude error in the sensor frame (q_true = q (x) exp(dtheta)). Per sample:

- predict: q <- q (x) exp(phi - b dt), phi the three-sample rotation vector of
  :mod:`.strapdown` (computed here, sample by sample); P <- F P F^T + Q, with
  F = I + A dt, A = [[-[w x], -I], [0, -I/tau]] (eq. 7) and Q from the noise densities;
- update, accelerometer (tilt): the measured gravity direction a/|a| against the predicted one
  g = R^T e_z, residual a/|a| - g = [g x] dtheta, R = sigma_tilt^2 I (eq. 8, H = [[g x], 0]);
- update, magnetometer (heading only): the heading psi of the horizontal field R m, residual psi
  = g . dtheta, so a disturbed field can never tilt the inclination;
- feed the error back into q and b, then reset it (closed loop).

Each measurement row is a scalar update in Joseph form. Everything per sample lives here;
settings and derived coefficients are computed by :mod:`.filter` and passed in.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# flags per sample (armtrack_msgs/Fusion.flags)
FLAG_ACC_USED = 1
FLAG_MAG_USED = 2
FLAG_MAG_GATED = 4
FLAG_SATURATED = 8
FLAG_RESET = 16


@njit(cache=True, inline="always")
def _exp_right(q, v, tmp):
    """q <- normalize(q (x) exp(v)), v a rotation vector (rad)."""
    angle = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    half = 0.5 * angle
    k = np.sin(half) / angle if angle > 1e-12 else 0.5
    c = np.cos(half)
    vx, vy, vz = v[0] * k, v[1] * k, v[2] * k
    tmp[0] = q[0] * c - q[1] * vx - q[2] * vy - q[3] * vz
    tmp[1] = q[0] * vx + q[1] * c + q[2] * vz - q[3] * vy
    tmp[2] = q[0] * vy - q[1] * vz + q[2] * c + q[3] * vx
    tmp[3] = q[0] * vz + q[1] * vy - q[2] * vx + q[3] * c
    norm = np.sqrt(tmp[0] ** 2 + tmp[1] ** 2 + tmp[2] ** 2 + tmp[3] ** 2)
    for i in range(4):
        q[i] = tmp[i] / norm


@njit(cache=True, inline="always")
def _world_z_in_body(q, g):
    """g = R^T e_z: the world's up direction in the sensor frame."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    g[0] = 2 * (x * z - w * y)
    g[1] = 2 * (y * z + w * x)
    g[2] = 1 - 2 * (x * x + y * y)


@njit(cache=True, inline="always")
def _rotate(q, v, out):
    """out = R v (sensor to world)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = (1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y - w * z) * v[1] + 2 * (x * z + w * y) * v[2]
    out[1] = 2 * (x * y + w * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z - w * x) * v[2]
    out[2] = 2 * (x * z - w * y) * v[0] + 2 * (y * z + w * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2]


@njit(cache=True, inline="always")
def _scalar_update(P, dx, h, z, r, ph, k):
    """One scalar measurement z = h . dx + v, var(v) = r, in Joseph form; returns its NIS.

    ``ph`` and ``k`` are (6,) work arrays. Joseph form: P <- (I - k h) P (I - k h)^T + r k k^T,
    expanded so that no 6x6 temporary is needed: with ph = P h and s = h.ph + r, it equals
    P - k ph^T - ph k^T + s k k^T.
    """
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += P[i, j] * h[j]
        ph[i] = acc
    s = r
    hdx = 0.0
    for i in range(6):
        s += h[i] * ph[i]
        hdx += h[i] * dx[i]
    innov = z - hdx
    for i in range(6):
        k[i] = ph[i] / s
        dx[i] += k[i] * innov
    for i in range(6):  # P stays symmetric: update one triangle, mirror it
        for j in range(i, 6):
            value = P[i, j] - k[i] * ph[j] - ph[i] * k[j] + s * k[i] * k[j]
            P[i, j] = value
            P[j, i] = value
    return innov * innov / s


@njit(cache=True, inline="always")
def _propagate(P, w0, w1, w2, step, inv_tau, q_att, q_bias, scale_var, T):
    """P <- F P F^T + Q for F = I + A dt, A = [[-[w x], -I], [0, -I/tau]], using its blocks:
    F = [[E, -dt I], [0, c I]] with E = I - [w x] dt and c = 1 - dt / tau."""
    c = 1.0 - inv_tau * step
    # E as a 3x3
    e00, e01, e02 = 1.0, w2 * step, -w1 * step
    e10, e11, e12 = -w2 * step, 1.0, w0 * step
    e20, e21, e22 = w1 * step, -w0 * step, 1.0
    # T = F P (row blocks): top = E P_top - dt P_bottom, bottom = c P_bottom
    for j in range(6):
        p0, p1, p2 = P[0, j], P[1, j], P[2, j]
        b0, b1, b2 = P[3, j], P[4, j], P[5, j]
        T[0, j] = e00 * p0 + e01 * p1 + e02 * p2 - step * b0
        T[1, j] = e10 * p0 + e11 * p1 + e12 * p2 - step * b1
        T[2, j] = e20 * p0 + e21 * p1 + e22 * p2 - step * b2
        T[3, j] = c * b0
        T[4, j] = c * b1
        T[5, j] = c * b2
    # P = T F^T (column blocks likewise)
    for i in range(6):
        p0, p1, p2 = T[i, 0], T[i, 1], T[i, 2]
        b0, b1, b2 = T[i, 3], T[i, 4], T[i, 5]
        P[i, 0] = e00 * p0 + e01 * p1 + e02 * p2 - step * b0
        P[i, 1] = e10 * p0 + e11 * p1 + e12 * p2 - step * b1
        P[i, 2] = e20 * p0 + e21 * p1 + e22 * p2 - step * b2
        P[i, 3] = c * b0
        P[i, 4] = c * b1
        P[i, 5] = c * b2
    # white rate noise, plus the angle a scale-factor error of the gyro could add this step
    q_scale = scale_var * (w0 * w0 + w1 * w1 + w2 * w2) * step * step
    for i in range(3):
        P[i, i] += q_att * step + q_scale
        P[i + 3, i + 3] += q_bias * step


@njit(cache=True, inline="always")
def _increment(t, w, k, out):
    """Rotation vector over [t[k-1], t[k]]: the three-sample method of :mod:`.strapdown`
    (quadratic through samples k-2, k-1, k, plus the coning term), two-sample at k = 1."""
    h1 = t[k] - t[k - 1]
    for i in range(3):
        out[i] = 0.5 * h1 * (w[k - 1, i] + w[k, i])
    if k >= 2:
        h0 = t[k - 1] - t[k - 2]
        for i in range(3):
            d1 = w[k, i] - w[k - 1, i]
            d0 = w[k - 2, i] - w[k - 1, i]
            c = (d1 * h0 + d0 * h1) / (h0 * h1 * (h0 + h1))
            b = (d1 - c * h1 * h1) / h1
            out[i] = w[k - 1, i] * h1 + b * h1 * h1 / 2 + c * h1 * h1 * h1 / 3
    a0, a1, a2 = w[k - 1, 0], w[k - 1, 1], w[k - 1, 2]
    b0, b1, b2 = w[k, 0], w[k, 1], w[k, 2]
    f = h1 * h1 / 12.0
    out[0] += f * (a1 * b2 - a2 * b1)
    out[1] += f * (a2 * b0 - a0 * b2)
    out[2] += f * (a0 * b1 - a1 * b0)


@njit(cache=True, nogil=True)  # nogil: fuse runs segments, and the smoother its two passes, on both cores
def eskf_run(t, gyro, acc, mag, acc_world_offset, acc_ok, mag_ok, gyro_sat, sat_rate_var, q0, b0, P0,
             gyro_noise_var, bias_rw_var, gyro_scale_var, inv_tau, tilt_var0, tilt_var_per_eps,
             acc_lp_tau, gravity,
             heading_var, field_norm, dip, norm_tol, dip_tol, reinit_dt,
             q_out, b_out, eps_out, innov_out, nis_out, flags_out, var_out):
    """Run the filter over n samples at times t (n,) s; gyro (n, 3) rad/s; acc (n, 3) m/s^2 specific force (already lever-arm
    compensated in the sensor frame where that is possible); acc_world_offset (n, 3) m/s^2, a
    world-frame acceleration to remove as R^T offset (the elbow's, for the forearm; zeros
    otherwise); mag (n, 3) T; acc_ok / mag_ok (n,) bool: samples usable as observations;
    gyro_sat (n, 3) bool: the gyro axis was clipped, so the rotation about it over the step is
    unknown by about sqrt(sat_rate_var) * dt (sat_rate_var in rad^2/s^2), added to its variance.
    Variances are in SI (rad^2/s etc., see :mod:`.settings`). Outputs are written in place;
    var_out (n, 3) gets the attitude error variances (rad^2), for the smoother.
    """
    n = gyro.shape[0]
    q = q0.copy()
    b = b0.copy()
    P = P0.copy()
    tmp = np.empty(4)
    g = np.empty(3)
    a = np.empty(3)
    mw = np.empty(3)
    h = np.zeros(6)
    dx = np.zeros(6)
    ph = np.empty(6)
    kg = np.empty(6)
    T = np.empty((6, 6))
    v = np.empty(3)
    off_s = np.empty(3)
    qc = np.empty(4)
    a_lp = np.zeros(3)  # low-passed specific force in the world frame (acc_lp_tau > 0)
    aw = np.empty(3)
    lp_ready = False
    for k in range(n):
        flags = 0
        if k > 0:
            step = t[k] - t[k - 1]
            if step > reinit_dt:
                flags |= FLAG_RESET  # a long gap: the caller reinitialises; keep propagating
            _increment(t, gyro, k, v)
            for i in range(3):
                v[i] -= b[i] * step
            _exp_right(q, v, tmp)
            _propagate(P, gyro[k, 0] - b[0], gyro[k, 1] - b[1], gyro[k, 2] - b[2], step, inv_tau,
                       gyro_noise_var, bias_rw_var, gyro_scale_var, T)
            for i in range(3):
                if gyro_sat[k, i] or gyro_sat[k - 1, i]:
                    P[i, i] += sat_rate_var * step * step
        for i in range(6):
            dx[i] = 0.0
        nis = 0.0
        _world_z_in_body(q, g)
        # accelerometer: remove the world-frame offset (the elbow's), as R^T offset (eq. 15)
        qc[0] = q[0]
        qc[1] = -q[1]
        qc[2] = -q[2]
        qc[3] = -q[3]
        _rotate(qc, acc_world_offset[k], off_s)
        for i in range(3):
            a[i] = acc[k, i] - off_s[i]
        an = np.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
        eps = an - gravity
        eps_out[k] = eps
        if acc_lp_tau > 0 and acc_ok[k]:
            # Motion accelerations average out over seconds (the sensor stays near the body),
            # gravity does not: observe the direction of the world-frame low-pass (as VQF does).
            _rotate(q, a, aw)
            if not lp_ready:
                for i in range(3):
                    a_lp[i] = aw[i]
                lp_ready = True
            else:
                step = t[k] - t[k - 1]
                alpha = step / (acc_lp_tau + step)
                for i in range(3):
                    a_lp[i] += alpha * (aw[i] - a_lp[i])
            _rotate(qc, a_lp, a)  # back into the sensor frame with the current attitude
            an = np.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
            eps = an - gravity
        if acc_ok[k] and an > 0.1 * gravity:
            var = tilt_var0 + tilt_var_per_eps * eps * eps
            # residual a/|a| - g = [g x] dtheta : rows of the skew matrix of g
            res0 = a[0] / an - g[0]
            res1 = a[1] / an - g[1]
            res2 = a[2] / an - g[2]
            for i in range(6):
                h[i] = 0.0
            h[1], h[2] = -g[2], g[1]
            nis += _scalar_update(P, dx, h, res0, var, ph, kg)
            h[0], h[1], h[2] = g[2], 0.0, -g[0]
            nis += _scalar_update(P, dx, h, res1, var, ph, kg)
            h[0], h[1], h[2] = -g[1], g[0], 0.0
            nis += _scalar_update(P, dx, h, res2, var, ph, kg)
            innov_out[k, 0] = res0
            innov_out[k, 1] = res1
            flags |= FLAG_ACC_USED
        else:
            innov_out[k, 0] = np.nan
            innov_out[k, 1] = np.nan
        innov_out[k, 2] = np.nan
        if mag_ok[k]:
            m = mag[k]
            mn = np.sqrt(m[0] ** 2 + m[1] ** 2 + m[2] ** 2)
            _rotate(q, m, mw)
            horiz = np.sqrt(mw[0] ** 2 + mw[1] ** 2)
            d = np.arctan2(-mw[2], horiz)
            if mn > 0 and abs(mn - field_norm) <= norm_tol * field_norm and abs(d - dip) <= dip_tol:
                psi = np.arctan2(mw[0], mw[1])  # east over north: 0 when the field points north
                for i in range(6):
                    h[i] = 0.0
                h[0], h[1], h[2] = g[0], g[1], g[2]
                nis += _scalar_update(P, dx, h, psi, heading_var, ph, kg)
                innov_out[k, 2] = psi
                flags |= FLAG_MAG_USED
            else:
                flags |= FLAG_MAG_GATED
        # closed loop: feed back and reset
        for i in range(3):
            v[i] = dx[i]
            b[i] += dx[i + 3]
        _exp_right(q, v, tmp)
        for i in range(4):
            q_out[k, i] = q[i]
        for i in range(3):
            b_out[k, i] = b[i]
        nis_out[k] = nis
        flags_out[k] = flags
        for i in range(3):
            var_out[k, i] = P[i, i]
