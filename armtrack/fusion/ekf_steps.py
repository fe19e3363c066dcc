"""The steps the error-state filter and its smoother share, as inlined numba functions.

Quaternions travel as four scalars (w, x, y, z) and rotation matrices as nine, so that the
compiler keeps them in registers; the 6x6 covariance P is an array updated in place. (A helper
that passes arrays on to another helper costs a reference count per array per call, more than
the arithmetic: the kernels call these directly.) The error
state is dx = [dtheta, db], dtheta in the sensor frame (q_true = q (x) exp(dtheta)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from armtrack.kernel_cache import refresh


#: the floating-point liberties the filter's kernels (forwards and backwards) are compiled with:
#: fused multiply-adds, a division as a product with the reciprocal, no signed zeros. They move an
#: estimate by rounding alone (8e-13 deg at most on BROAD's twelve trials, forward and smoothed)
#: and take 12 % off each pass's time (docs/benchmarks.md). Not "nnan"/"ninf": the kernels carry
#: NaN for "no sample" and test for it; not "reassoc": sums would then depend on how a loop is
#: vectorised, and it was no faster; not "afn" (libm's functions approximated): the same bits
#: and the same time, and a licence the estimates do not need.
KERNEL_FASTMATH = frozenset({"contract", "arcp", "nsz"})


class Coefficients(NamedTuple):
    """What the kernels need, derived from :class:`~armtrack.fusion.settings.FusionSettings` (SI)."""

    gyro_var: float  # rad^2/s: white rate noise density squared
    bias_rw_var: float  # rad^2/s^3: bias random walk density squared
    scale_var: float  # (fraction)^2: gyro scale-factor error
    inv_bias_tau: float  # 1/s
    sat_rate_var: float  # rad^2/s^2: clipped-axis rate uncertainty
    rest_var: float  # rad^2/s^2: variance of one gyro sample at rest (its white noise)
    rest_window_s: float  # s still before at rest (0: no rest detection)
    rest_tau: float  # s: the rest detector's low-pass
    rest_rate: float  # rad/s
    rest_rate_spread: float  # rad/s
    rest_acc_spread: float  # m/s^2
    rest_mean: bool  # at rest the bias is read from the mean rate since the sensor became still (else each sample's)
    tilt_var: float  # rad^2
    tilt_var_per_eps: float  # rad^2 / (m/s^2)^2
    tilt_var_per_rate: float  # rad^2 / (rad/s)^2: the low-pass's error grows with the sensor's speed, ~ |w| r
    start_tilt_var_per_eps: float  # rad^2 / (m/s^2)^2: more, times the share of the bias's initial variance left ...
    inv_init_bias_var: float  # 1 / (rad/s)^2: ... which is trace(P_bias) times this, at most 1 (0: never)
    acc_lp_tau: float  # s; 0: no world-frame low-pass
    acc_lp_strapdown: bool  # the low-pass turns with the attitude's corrections (else it keeps the world's)
    lp_turns_at_start: bool  # ... else, by the share of the bias's initial variance left (inv_init_bias_var)
    impact_jerk: float  # m/s^3: a specific force that changes faster is an impact (inf: none) ...
    impact_s: float  # s: ... whose ringing lasts this long after it
    gravity: float  # m/s^2
    heading_var: float  # rad^2
    heading_bias: bool  # the heading's update corrects the bias and inclination too (else the heading only)
    heading_tilt: bool  # the heading residual's dependence on the tilt (through the dip) is in its update
    heading_gate: float  # innovations beyond this many sigma are held out (0: no gate) ...
    heading_gate_s: float  # ... for at most this long at a time (s)
    field_norm: float  # reference field norm (the field's unit)
    sin_dip: float  # the sine of the reference dip
    norm_tol: float  # fraction of the reference norm
    earth_norm_lo: float  # the least and ...
    earth_norm_hi: float  # ... the greatest norm of a field that can be the Earth's (the field's unit)
    dip_tol: float  # rad: the dip's gate (in sines, dip_tol cos(dip) at the dip it is compared with)
    online: bool  # learn the reference and detect disturbances as the samples come
    mag_settle_s: float  # s: a field inside the gates this long before it is used again ...
    mag_settle_max_s: float  # s: ... or as long as the disturbance lasted, up to this
    ref_tau: float  # s: time constant of the learned reference
    new_field_s: float  # s: a new homogeneous field is accepted after it held this long ...
    new_field_first_s: float  # s: ... or this long, while the reference of the first samples is not vouched for ...
    new_field_rate: float  # rad/s: ... while the sensor turned at least this fast on average
    reinit_dt: float  # s: a sampling gap this long flags a reset
    average_samples: bool  # gyro samples are means over their period (else instantaneous)


@njit(cache=True, inline="always", error_model="numpy")
def increment(t, w, k, average: bool):
    """The rotation vector over [t[k-1], t[k]] (rad) from the rates w (n, 3) rad/s, k >= 1.

    ``average``: each sample is the mean rate over the period before it: the angle increment
    w_k dt_k with the two-sample coning term (1/12) dtheta_{k-1} x dtheta_k. Else the paper's
    three-sample method for instantaneous samples: the quadratic through k-2, k-1, k
    integrated over the interval, plus the coning term (dt^2 / 12) w_{k-1} x w_k (two samples
    at k = 1). As :func:`armtrack.fusion.strapdown.rotation_increments`, sample by sample.
    """
    h1 = t[k] - t[k - 1]
    if average:
        dx, dy, dz = w[k, 0] * h1, w[k, 1] * h1, w[k, 2] * h1
        if k >= 2:
            h0 = t[k - 1] - t[k - 2]
            px, py, pz = w[k - 1, 0] * h0, w[k - 1, 1] * h0, w[k - 1, 2] * h0
            return (dx + (py * dz - pz * dy) / 12.0, dy + (pz * dx - px * dz) / 12.0,
                    dz + (px * dy - py * dx) / 12.0)
        return dx, dy, dz
    a0, a1, a2 = w[k - 1, 0], w[k - 1, 1], w[k - 1, 2]
    b0, b1, b2 = w[k, 0], w[k, 1], w[k, 2]
    if k >= 2:
        h0 = t[k - 1] - t[k - 2]
        x = _quadratic_integral(w[k - 2, 0], a0, b0, h0, h1)
        y = _quadratic_integral(w[k - 2, 1], a1, b1, h0, h1)
        z = _quadratic_integral(w[k - 2, 2], a2, b2, h0, h1)
    else:
        x, y, z = 0.5 * h1 * (a0 + b0), 0.5 * h1 * (a1 + b1), 0.5 * h1 * (a2 + b2)
    f = h1 * h1 / 12.0
    return x + f * (a1 * b2 - a2 * b1), y + f * (a2 * b0 - a0 * b2), z + f * (a0 * b1 - a1 * b0)


@njit(cache=True, inline="always", error_model="numpy")
def _quadratic_integral(wm, w0, w1, h0, h1):
    """The integral over [0, h1] of the quadratic through (-h0, wm), (0, w0), (h1, w1)."""
    d1, d0 = w1 - w0, wm - w0
    cq = (d1 * h0 + d0 * h1) / (h0 * h1 * (h0 + h1))
    bq = (d1 - cq * h1 * h1) / h1
    return w0 * h1 + bq * h1 * h1 / 2 + cq * h1 * h1 * h1 / 3


@njit(cache=True, inline="always", error_model="numpy")
def exp_right(qw, qx, qy, qz, vx, vy, vz):
    """normalize(q (x) exp(v)), v a rotation vector (rad)."""
    a2 = vx * vx + vy * vy + vz * vz
    if a2 < 1e-2:  # a step's increment, as a rule: the series is exact to 1e-13, and cheaper
        k = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0  # sin(a/2) / a
        c = 1.0 - a2 / 8.0 + a2 * a2 / 384.0  # cos(a/2)
    else:
        angle = np.sqrt(a2)
        k = np.sin(0.5 * angle) / angle
        c = np.cos(0.5 * angle)
    return _normalized(qw * c - (qx * vx + qy * vy + qz * vz) * k,
                       qw * vx * k + qx * c + (qy * vz - qz * vy) * k,
                       qw * vy * k + qy * c + (qz * vx - qx * vz) * k,
                       qw * vz * k + qz * c + (qx * vy - qy * vx) * k)


@njit(cache=True, inline="always", error_model="numpy")
def small_right(qw, qx, qy, qz, vx, vy, vz):
    """normalize(q (x) [1, v/2]): the feedback of a small error (|v| << 1 rad; exact to v^2)."""
    vx, vy, vz = 0.5 * vx, 0.5 * vy, 0.5 * vz
    return _normalized(qw - qx * vx - qy * vy - qz * vz, qw * vx + qx + qy * vz - qz * vy,
                       qw * vy - qx * vz + qy + qz * vx, qw * vz + qx * vy - qy * vx + qz)


@njit(cache=True, inline="always", error_model="numpy")
def _normalized(w, x, y, z):
    inv = 1.0 / np.sqrt(w * w + x * x + y * y + z * z)
    return w * inv, x * inv, y * inv, z * inv


@njit(cache=True, inline="always", error_model="numpy")
def arctan2_near_axis(y, x):
    """arctan2(y, x), rad. Within 5.7 deg of the x axis (a heading against the estimate's, a
    step's rotation: as a rule) its series, exact to 1e-12 rad and a tenth of the kernel's time
    cheaper than libm's; elsewhere arctan2."""
    if x > 0 and abs(y) < 0.1 * x:
        r = y / x
        r2 = r * r
        return r * (1.0 - r2 * (1.0 / 3 - r2 * (1.0 / 5 - r2 * (1.0 / 7 - r2 / 9))))
    return np.arctan2(y, x)


@njit(cache=True, inline="always", error_model="numpy")
def log_between(pw, px, py, pz, qw, qx, qy, qz):
    """Log(p^-1 (x) q): the rotation vector from p to q, in p's frame."""
    w = pw * qw + px * qx + py * qy + pz * qz
    x = pw * qx - px * qw - py * qz + pz * qy
    y = pw * qy + px * qz - py * qw - pz * qx
    z = pw * qz - px * qy + py * qx - pz * qw
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = np.sqrt(x * x + y * y + z * z)
    k = 2.0 * arctan2_near_axis(s, w) / s if s > 1e-12 else 2.0
    return k * x, k * y, k * z


@njit(cache=True, inline="always", error_model="numpy")
def rotation_matrix(w, x, y, z):
    """R = R_W<-S of q, row by row: v_W = R v_S, v_S = R^T v_W."""
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@njit(cache=True, inline="always", error_model="numpy")
def attitude_pair_update(P, dx, a0, a1, a2, b0, b1, b2, za, zb, r, pa, pb, ka, kb):
    """Two observations za = a . dtheta + v, zb = b . dtheta + w, var(v) = var(w) = r,
    independent, at once; their NIS. The block form of the two scalar updates in turn (the same
    estimate and P, to rounding): S = H P H^T + r I is 2x2, inverted by its determinant, and P is
    rewritten once, not twice (a pass of P less on the filter's critical path)."""
    for i in range(6):
        pa[i] = P[i, 0] * a0 + P[i, 1] * a1 + P[i, 2] * a2
        pb[i] = P[i, 0] * b0 + P[i, 1] * b1 + P[i, 2] * b2
    saa = r + a0 * pa[0] + a1 * pa[1] + a2 * pa[2]
    sab = a0 * pb[0] + a1 * pb[1] + a2 * pb[2]
    sbb = r + b0 * pb[0] + b1 * pb[1] + b2 * pb[2]
    inv = 1.0 / (saa * sbb - sab * sab)
    iaa, iab, ibb = sbb * inv, -sab * inv, saa * inv  # S^-1
    va = za - (a0 * dx[0] + a1 * dx[1] + a2 * dx[2])
    vb = zb - (b0 * dx[0] + b1 * dx[1] + b2 * dx[2])
    for i in range(6):  # K = P H^T S^-1
        ka[i] = pa[i] * iaa + pb[i] * iab
        kb[i] = pa[i] * iab + pb[i] * ibb
        dx[i] += ka[i] * va + kb[i] * vb
    for i in range(6):  # P <- P - K (P H^T)^T: Joseph's form for the optimal gain (gain_and_covariance)
        kai, kbi = ka[i], kb[i]
        for j in range(i, 6):
            value = P[i, j] - kai * pa[j] - kbi * pb[j]
            P[i, j] = value
            P[j, i] = value
    return va * (iaa * va + iab * vb) + vb * (iab * va + ibb * vb)


@njit(cache=True, inline="always", error_model="numpy")
def heading_update(P, dx, g0, g1, g2, h0, h1, h2, z, r, ph, k, optimal: bool):
    """The heading residual z = h . dtheta + v, var(v) = r; its NIS. g is the vertical in the
    sensor frame; h the residual's dependence on the attitude error: g itself, or with the tilt's
    part that the field's dip adds (:func:`heading_jacobian`).

    ``optimal``: the Kalman gain. Else the Schmidt update: the gain turns the heading alone
    (projected on g), with no part for the bias (and with h's tilt part, the tilt is a consider
    state: its uncertainty is in the residual's variance, its gain zero), and Joseph's form keeps
    P true to that gain."""
    for i in range(6):
        ph[i] = P[i, 0] * h0 + P[i, 1] * h1 + P[i, 2] * h2
    s = r + h0 * ph[0] + h1 * ph[1] + h2 * ph[2]
    innov = z - (h0 * dx[0] + h1 * dx[1] + h2 * dx[2])
    if optimal:
        return gain_and_covariance(P, dx, s, innov, ph, k)
    along = (g0 * ph[0] + g1 * ph[1] + g2 * ph[2]) / s
    k[0], k[1], k[2], k[3], k[4], k[5] = g0 * along, g1 * along, g2 * along, 0.0, 0.0, 0.0
    for i in range(6):
        dx[i] += k[i] * innov
    return _joseph(P, s, ph, k, innov)


@njit(cache=True, inline="always", error_model="numpy")
def update_heading_considered(P, dx, h0, h1, h2, g0, g1, g2, z, r, ph, k):
    """The observation z = h . dtheta + v, var(v) = r, with the heading a consider state; its NIS.
    g is the vertical in the sensor frame. The heading's uncertainty is in the residual's
    variance, but the gain has no part about g, for the attitude nor for the bias (whose part
    about g would turn the heading at its rate); Joseph's form keeps P true to that gain (the
    converse of :func:`heading_update`'s Schmidt form, which turns the heading alone)."""
    for i in range(6):
        ph[i] = P[i, 0] * h0 + P[i, 1] * h1 + P[i, 2] * h2
    s = r + h0 * ph[0] + h1 * ph[1] + h2 * ph[2]
    innov = z - (h0 * dx[0] + h1 * dx[1] + h2 * dx[2])
    for i in range(6):
        k[i] = ph[i] / s
    along = g0 * k[0] + g1 * k[1] + g2 * k[2]
    k[0], k[1], k[2] = k[0] - g0 * along, k[1] - g1 * along, k[2] - g2 * along
    along = g0 * k[3] + g1 * k[4] + g2 * k[5]
    k[3], k[4], k[5] = k[3] - g0 * along, k[4] - g1 * along, k[5] - g2 * along
    for i in range(6):
        dx[i] += k[i] * innov
    return _joseph(P, s, ph, k, innov)


@njit(cache=True, inline="always", error_model="numpy")
def heading_variance_added(P, g0, g1, g2, var):
    """P <- P + var g g^T in the attitude block: the heading, a turn about the vertical g (the
    sensor frame's), known var (rad^2) less well."""
    P[0, 0] += var * g0 * g0
    P[0, 1] += var * g0 * g1
    P[0, 2] += var * g0 * g2
    P[1, 1] += var * g1 * g1
    P[1, 2] += var * g1 * g2
    P[2, 2] += var * g2 * g2
    P[1, 0], P[2, 0], P[2, 1] = P[0, 1], P[0, 2], P[1, 2]


@njit(cache=True, inline="always", error_model="numpy")
def heading_jacobian(r00, r01, r02, r10, r11, r12, mx, my, mz, mwx, mwy):
    """d psi / d dtheta for psi = atan2(east, north) of the field m turned into the world by R
    (rows r0, r1: the world's east and north in the sensor frame; mw = R m): a x m with
    a = (mw_north r0 - mw_east r1) / |mw_horizontal|^2. A turn about the vertical g gives g . h = 1;
    a tilt about north turns psi by tan(dip) of it."""
    inv_h2 = 1.0 / (mwx * mwx + mwy * mwy)
    ax = (mwy * r00 - mwx * r10) * inv_h2
    ay = (mwy * r01 - mwx * r11) * inv_h2
    az = (mwy * r02 - mwx * r12) * inv_h2
    return ay * mz - az * my, az * mx - ax * mz, ax * my - ay * mx


@njit(cache=True, inline="always", error_model="numpy")
def bias_update(P, dx, z0, z1, z2, r, K, PH):
    """The bias observed, z = db + v, var(v) = r I (the zero-rate update at rest); its NIS. The
    block form of the three scalar updates in turn: S = P_bb + r I, inverted by its cofactors;
    K (6, 3) and PH (6, 3), the columns of P that H picks, are scratch."""
    s00, s01, s02 = P[3, 3] + r, P[3, 4], P[3, 5]
    s11, s12, s22 = P[4, 4] + r, P[4, 5], P[5, 5] + r
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    inv = 1.0 / (s00 * c00 + s01 * c01 + s02 * c02)
    i00, i01, i02, i11, i12, i22 = c00 * inv, c01 * inv, c02 * inv, c11 * inv, c12 * inv, c22 * inv  # S^-1
    v0, v1, v2 = z0 - dx[3], z1 - dx[4], z2 - dx[5]
    for i in range(6):  # K = P H^T S^-1
        p0, p1, p2 = P[i, 3], P[i, 4], P[i, 5]
        PH[i, 0], PH[i, 1], PH[i, 2] = p0, p1, p2
        K[i, 0] = p0 * i00 + p1 * i01 + p2 * i02
        K[i, 1] = p0 * i01 + p1 * i11 + p2 * i12
        K[i, 2] = p0 * i02 + p1 * i12 + p2 * i22
        dx[i] += K[i, 0] * v0 + K[i, 1] * v1 + K[i, 2] * v2
    for i in range(6):  # P <- P - K (P H^T)^T
        k0, k1, k2 = K[i, 0], K[i, 1], K[i, 2]
        for j in range(i, 6):
            value = P[i, j] - (k0 * PH[j, 0] + k1 * PH[j, 1] + k2 * PH[j, 2])
            P[i, j] = value
            P[j, i] = value
    return (v0 * (i00 * v0 + i01 * v1 + i02 * v2) + v1 * (i01 * v0 + i11 * v1 + i12 * v2)
            + v2 * (i02 * v0 + i12 * v1 + i22 * v2))


@njit(cache=True, inline="always", error_model="numpy")
def gain_and_covariance(P, dx, s, innov, ph, k):
    """With ph = P h and s = h ph + r, the optimal gain k = ph / s: dx += k innov, and
    P <- P - k ph^T, its upper triangle mirrored. For this gain that is Joseph's form,
    P - k ph^T - ph k^T + s k k^T, exactly (its last two terms cancel), in a third of the
    operations; written as one symmetric triangle, P stays symmetric to the bit. Against Joseph's
    form: within 1.2e-12 deg on BROAD's twelve trials, and 8e-13 deg over 37 min of its trial 21
    repeated, forward and smoothed."""
    inv_s = 1.0 / s  # one division, not six
    for i in range(6):
        k[i] = ph[i] * inv_s
        dx[i] += k[i] * innov
    for i in range(6):
        ki = k[i]
        for j in range(i, 6):
            value = P[i, j] - ki * ph[j]
            P[i, j] = value
            P[j, i] = value
    return innov * innov / s


@njit(cache=True, inline="always", error_model="numpy")
def _joseph(P, s, ph, k, innov):
    """P <- (I - k h) P (I - k h)^T + r k k^T, for any gain k, as P - k ph^T - ph k^T + s k k^T; the NIS."""
    for i in range(6):
        ki, phi_ = k[i], ph[i]
        for j in range(i, 6):
            value = P[i, j] - ki * ph[j] - phi_ * k[j] + s * ki * k[j]
            P[i, j] = value
            P[j, i] = value
    return innov * innov / s


@njit(cache=True, inline="always", error_model="numpy")
def _e_times(e01, e02, e12, x00, x01, x02, x10, x11, x12, x20, x21, x22):
    """E X for E = [[1, e01, e02], [-e01, 1, e12], [-e02, -e12, 1]] and a 3x3 X, row by row."""
    return (x00 + e01 * x10 + e02 * x20, x01 + e01 * x11 + e02 * x21, x02 + e01 * x12 + e02 * x22,
            -e01 * x00 + x10 + e12 * x20, -e01 * x01 + x11 + e12 * x21, -e01 * x02 + x12 + e12 * x22,
            -e02 * x00 - e12 * x10 + x20, -e02 * x01 - e12 * x11 + x21, -e02 * x02 - e12 * x12 + x22)


@njit(cache=True, inline="always", error_model="numpy")
def propagate(P, w0, w1, w2, step, sat_x, sat_y, sat_z, c: Coefficients):
    """P <- F P F^T + Q for F = I + A dt, A = [[-[w x], -I], [0, -I/tau]] (eq. 7), in its 3x3
    blocks: F = [[E, -dt I], [0, d I]] with E = I - [w x] dt and d = 1 - dt / tau, and
    P = [[A, B], [B^T, C]] give

        F P F^T = [[E A E^T - dt (E B + (E B)^T) + dt^2 C,  d (E B - dt C)],
                   [d (E B - dt C)^T,                        d^2 C]],

    half the products of the two 6x6 ones (E's diagonal is ones, and A, C are symmetric).

    Q: white rate noise, the angle a scale-factor error of the gyro could add this step, the
    bias random walk, and for a clipped gyro axis (sat_x, sat_y, sat_z, at either end of the step)
    its unknown rate (sat_rate_var dt^2).
    """
    d = 1.0 - c.inv_bias_tau * step
    e01, e02, e12 = w2 * step, -w1 * step, w0 * step  # E = [[1, e01, e02], [-e01, 1, e12], [-e02, -e12, 1]]
    a00, a01, a02, a11, a12, a22 = P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2]
    b00, b01, b02 = P[0, 3], P[0, 4], P[0, 5]
    b10, b11, b12 = P[1, 3], P[1, 4], P[1, 5]
    b20, b21, b22 = P[2, 3], P[2, 4], P[2, 5]
    c00, c01, c02, c11, c12, c22 = P[3, 3], P[3, 4], P[3, 5], P[4, 4], P[4, 5], P[5, 5]
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _e_times(e01, e02, e12, a00, a01, a02, a01, a11, a12, a02, a12,
                                                            a22)  # M = E A
    n00, n01, n02, n10, n11, n12, n20, n21, n22 = _e_times(e01, e02, e12, b00, b01, b02, b10, b11, b12, b20, b21,
                                                            b22)  # N = E B
    s2 = step * step
    angle_var = c.gyro_var * step + c.scale_var * (w0 * w0 + w1 * w1 + w2 * w2) * s2
    clipped_var = c.sat_rate_var * s2
    # the attitude block: M E^T - dt (N + N^T) + dt^2 C, and Q's
    P[0, 0] = (m00 + e01 * m01 + e02 * m02) - step * (n00 + n00) + s2 * c00 + angle_var + (clipped_var if sat_x else 0.0)
    P[0, 1] = P[1, 0] = (-e01 * m00 + m01 + e12 * m02) - step * (n01 + n10) + s2 * c01
    P[0, 2] = P[2, 0] = (-e02 * m00 - e12 * m01 + m02) - step * (n02 + n20) + s2 * c02
    P[1, 1] = (-e01 * m10 + m11 + e12 * m12) - step * (n11 + n11) + s2 * c11 + angle_var + (clipped_var if sat_y else 0.0)
    P[1, 2] = P[2, 1] = (-e02 * m10 - e12 * m11 + m12) - step * (n12 + n21) + s2 * c12
    P[2, 2] = (-e02 * m20 - e12 * m21 + m22) - step * (n22 + n22) + s2 * c22 + angle_var + (clipped_var if sat_z else 0.0)
    # the cross block: d (N - dt C)
    P[0, 3] = P[3, 0] = d * (n00 - step * c00)
    P[0, 4] = P[4, 0] = d * (n01 - step * c01)
    P[0, 5] = P[5, 0] = d * (n02 - step * c02)
    P[1, 3] = P[3, 1] = d * (n10 - step * c01)
    P[1, 4] = P[4, 1] = d * (n11 - step * c11)
    P[1, 5] = P[5, 1] = d * (n12 - step * c12)
    P[2, 3] = P[3, 2] = d * (n20 - step * c02)
    P[2, 4] = P[4, 2] = d * (n21 - step * c12)
    P[2, 5] = P[5, 2] = d * (n22 - step * c22)
    # the bias block: d^2 C and the random walk
    dd, rw = d * d, c.bias_rw_var * step
    P[3, 3] = dd * c00 + rw
    P[3, 4] = P[4, 3] = dd * c01
    P[3, 5] = P[5, 3] = dd * c02
    P[4, 4] = dd * c11 + rw
    P[4, 5] = P[5, 4] = dd * c12
    P[5, 5] = dd * c22 + rw


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
