"""The numba kernel of the error-state Kalman filter (paper section 4.1, eqs. 5-8), forwards.

Nominal state: attitude q = q_W<-S and gyro bias b. Error state dx = [dtheta, db] (6), with
dtheta the attitude error in the sensor frame (q_true = q (x) exp(dtheta)). Per sample:

- predict: q <- q (x) exp(phi - b dt), phi the rotation increment of :mod:`.strapdown`;
  P <- F P F^T + Q, with F = I + A dt, A = [[-[w x], -I], [0, -I/tau]] (eq. 7) and Q from the
  noise densities (:func:`~armtrack.fusion.ekf_steps.propagate`);
- update, at rest: the gyro reads its bias, z = w - b = db (the zero-rate observation; w each
  sample's rate, or the mean rate since the sensor became still);
- update, accelerometer (tilt): the measured gravity direction a/|a| against the predicted one
  g = R^T e_z, residual a/|a| - g = [g x] dtheta, R = sigma_tilt^2 (eq. 8), plus terms that grow
  with |epsilon| (more while the bias is unknown: trace(P_bias) against its initial value) and
  with the rate (the low-pass's error: :mod:`.coefficients`);
- update, magnetometer: the heading psi of the horizontal field R m, residual psi = g . dtheta
  (the heading's alone, so a disturbed field can never tilt the inclination), or with
  ``heading_tilt`` psi = h . dtheta, h its whole Jacobian (a tilt about north turns psi by
  tan(dip) of it: :func:`~armtrack.fusion.ekf_steps.heading_jacobian`). Whether a field sample is
  used: the caller's mask, the gates on its norm and dip against the reference field, and (online)
  a disturbance detector with hysteresis that learns the reference and accepts a new
  homogeneous field (:func:`_field_check`);
- feed the error back into q and b, then reset it (closed loop).

The heading is a scalar update (:func:`~armtrack.fusion.ekf_steps.gain_and_covariance`; Joseph's
form where the gain is not the optimal one, the heading's Schmidt update); the tilt's two rows
and the rest's three are each one block update (their noises are independent: the same as the
rows in turn, to rounding, with one pass of P instead of two or three). Everything
per sample lives here (the smoother's pass backwards in :mod:`.rts`); the coefficients are
derived from the settings by :mod:`.filter` and passed in as one
:class:`~armtrack.fusion.ekf_steps.Coefficients` tuple.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from armtrack.fusion.ekf_steps import (KERNEL_FASTMATH, Coefficients, arctan2_near_axis, attitude_pair_update,
                                       bias_update, exp_right, heading_jacobian, heading_update, heading_variance_added,
                                       increment, propagate, rotation_matrix, small_right, update_heading_considered)
from armtrack.kernel_cache import refresh

# flags per sample (armtrack_msgs/Fusion.flags)
FLAG_ACC_USED = 1
FLAG_MAG_USED = 2
FLAG_MAG_GATED = 4
FLAG_SATURATED = 8
FLAG_RESET = 16
FLAG_REST = 32
FLAG_MAG_NEW_FIELD = 64


@njit(cache=True, inline="always", error_model="numpy")
def _earths(c: Coefficients, norm):
    """Can a field of this norm be the Earth's (else a magnet's)?"""
    return c.earth_norm_lo <= norm <= c.earth_norm_hi


@njit(cache=True, inline="always", error_model="numpy")
def _cos_of_sine(s):
    """cos(dip) from sin(dip): a gate of dip_tol rad on the dip is dip_tol cos(dip) in its sine,
    at the dip it is compared with (a reference learned or taken anew moves it)."""
    return np.sqrt(max(0.0, 1.0 - s * s))


@njit(cache=True, inline="always", error_model="numpy")
def _field_check(c: Coefficients, mn, d, turn, step, ref_norm, ref_dip, inside_s, inside_turn, vouched, cand_norm,
                 cand_dip, cand_s, cand_turn, disturbed_s):
    """Is this field sample (norm ``mn``, the sine of its dip ``d``) undisturbed enough to steer the heading?

    The state, passed in and returned: the reference field (``ref_norm``, ``ref_dip`` its dip's
    sine, learned online; the gate on the dip, ``dip_tol``, is taken in sines at that dip); how long the field
    has been inside the gates and how far the sensor turned meanwhile; whether the reference is
    vouched for; a candidate new field (its norm, dip, how long it held and how far the sensor
    turned meanwhile); how long the current disturbance has lasted. Returns (use, new_field,
    *state). Offline (``c.online`` False) the reference is fixed and only the gates count.

    Hysteresis: after a disturbance, the field must stay inside the gates for as long as the
    disturbance lasted (at least ``mag_settle_s``, at most ``mag_settle_max_s``) before it steers
    again: a magnet near the sensor passes through the gates now and then as the sensor turns.

    The reference the filter starts with is the field of its first samples, which nothing vouches
    for (a magnet stuck to the sensor then gives a reference the room's field never matches
    again). It is vouched for once the field has held inside its gates for ``new_field_first_s``
    while the sensor turned at ``new_field_rate`` on average, the test a new field passes; until
    then a new field needs to hold only that long (VQF's magNewFirstTime), and after,
    ``new_field_s``. The turn asked is in proportion to the hold (VQF's magNewMinGyr): a fixed
    angle, a full turn in 5 s, held the room's field out of a start beside a magnet for minutes.
    """
    inside = (mn > 0 and _earths(c, mn) and abs(mn - ref_norm) <= c.norm_tol * ref_norm
              and abs(d - ref_dip) <= c.dip_tol * _cos_of_sine(ref_dip))
    if not c.online:
        return (inside, False, ref_norm, ref_dip, inside_s, inside_turn, vouched, cand_norm, cand_dip, cand_s,
                cand_turn, disturbed_s)
    settle = min(max(disturbed_s, c.mag_settle_s), c.mag_settle_max_s)
    if inside:
        inside_s += step
        inside_turn += turn
        if inside_s >= c.new_field_first_s and inside_turn >= c.new_field_rate * c.new_field_first_s:
            vouched = True
        if inside_s >= settle:  # the disturbance is over
            if c.ref_tau > 0:  # follow slow changes of the local field
                alpha = step / (c.ref_tau + step)
                ref_norm += alpha * (mn - ref_norm)
                ref_dip += alpha * (d - ref_dip)
            return (True, False, ref_norm, ref_dip, inside_s, inside_turn, vouched, cand_norm, cand_dip, 0.0,
                    cand_turn, 0.0)
        # not settled yet: the sample may be a new field's too, which one straying into the old
        # reference's gates must not restart (below)
    else:
        inside_s = inside_turn = 0.0
        disturbed_s += step
    # a candidate for a new homogeneous field: it keeps its norm and dip while the sensor turns
    # (a magnet carried on the sensor changes both as it turns, and is never accepted), each
    # sample against the mean of the candidate's samples so far: a mean that forgets (over 1 s, as
    # before) followed a carried magnet's field drifting as the sensor turned slowly
    if (cand_s > 0 and abs(mn - cand_norm) <= 0.5 * c.norm_tol * cand_norm
            and abs(d - cand_dip) <= 0.5 * c.dip_tol * _cos_of_sine(cand_dip)):
        cand_s += step
        cand_turn += turn
        alpha = step / cand_s
        cand_norm += alpha * (mn - cand_norm)
        cand_dip += alpha * (d - cand_dip)
    else:
        cand_norm, cand_dip, cand_s, cand_turn = mn, d, step, 0.0
    needed = c.new_field_s if vouched else min(c.new_field_first_s, c.new_field_s)
    if (c.new_field_s > 0 and cand_s >= needed and cand_turn >= c.new_field_rate * needed
            and _earths(c, cand_norm)):
        return (True, True, cand_norm, cand_dip, c.mag_settle_s, 0.0, True, cand_norm, cand_dip, 0.0, 0.0, 0.0)
    return (False, False, ref_norm, ref_dip, inside_s, inside_turn, vouched, cand_norm, cand_dip, cand_s, cand_turn,
            disturbed_s)


#: rad^2: the variance of a heading nothing tells, uniform over a turn (pi^2 / 3)
UNKNOWN_HEADING_VAR = np.pi**2 / 3
#: a field's dip is judged only once the tilt it is seen through is known to a third of the dip's
#: gate (1 sigma per axis): the gate then holds three of the tilt's own sigmas
DIP_GATE_SIGMAS = 3.0


#: The filter's whole state between two samples, as one float64 vector (:func:`initial_state`),
#: so that a recording can be filtered in blocks (a stream) exactly as in one pass.
STATE_Q, STATE_B, STATE_P = 0, 4, 7  # attitude (4), gyro bias (3), covariance (36, row-major)
STATE_LP = 43  # the specific force's world-frame low-pass (3), and whether it has started (1)
STATE_REST = 47  # the rest detector's low-passes of rate (3) and specific force (3), the time still (1)
STATE_GATE = 54  # the heading gate: time held out, catching up (2)
#: the field checker (_field_check): reference norm and dip sine, inside (time, turn), vouched for,
#: candidate (4), disturbed
STATE_FIELD = 56
STATE_REST_MEAN = 66  # the mean rate since the sensor became still (3; FusionSettings.rest_mean)
STATE_IMPACT = 69  # s left of the last impact (FusionSettings.impact_jerk)
STATE_TILT_UNKNOWN = 70  # the last field sample came while the tilt was too uncertain to judge its dip
STATE_SIZE = 71


def initial_state(q0, b0, P0, gyro0, acc0, c: Coefficients) -> np.ndarray:
    """The state before the first sample: attitude q0 (4,), bias b0 (3,), covariance P0 (6, 6);
    the rest detector starts from the first sample's rate gyro0 and specific force acc0."""
    x = np.zeros(STATE_SIZE)
    x[STATE_Q:STATE_Q + 4] = q0
    x[STATE_B:STATE_B + 3] = b0
    x[STATE_P:STATE_P + 36] = np.asarray(P0, float).ravel()
    x[STATE_REST:STATE_REST + 3] = gyro0
    x[STATE_REST + 3:STATE_REST + 6] = acc0
    x[STATE_FIELD:STATE_FIELD + 3] = c.field_norm, c.sin_dip, c.mag_settle_s
    x[STATE_FIELD + 4] = 0.0 if c.online else 1.0  # online, the first samples' field is not yet vouched for
    return x


# nogil: fuse runs segments, and batches their files, on both cores
@njit(cache=True, nogil=True, error_model="numpy", fastmath=set(KERNEL_FASTMATH))
def eskf_forward(t, gyro, acc, mag, mag_delay, acc_world_offset, acc_ok, mag_ok, gyro_sat, state, k0,
                 c: Coefficients, q_out, b_out, eps_out, innov_out, nis_out, flags_out, var_out, field_out, p_store):
    """Run the filter over samples k0..n-1 at times t (n,) s, from ``state`` (STATE_SIZE,), which
    it leaves as it is after the last sample.

    A first block starts at k0 = 0 from :func:`initial_state`; a later one repeats k0 >= 2
    samples before it, whose times, rates and saturation the first step's rotation increment
    needs (the last two of them); outputs are written from row k0.

    gyro (n, 3) rad/s; acc (n, 3) m/s^2 specific force (already lever-arm compensated in the
    sensor frame where that is possible); acc_world_offset (n, 3) or (0, 3) m/s^2, a world-frame
    acceleration to remove as R^T offset (the elbow's, for the forearm); mag (n, 3), any unit
    (the reference norm's); mag_delay (n,) or (1,) s: how late each field sample is, so the
    reading is turned forward by the rotation over it, exp(-w tau) m (to second order);
    acc_ok / mag_ok (n,) bool: samples usable as observations; gyro_sat (n, 3) bool: the gyro
    axis was clipped, so the rotation about it over the step is unknown by about
    sqrt(sat_rate_var) * dt. Outputs are written in place; var_out (n, 3) gets the attitude
    error variances (rad^2); field_out (n, 2): each field sample's norm and dip (rad, against the
    attitude before its update; NaN without one), for judging the field afterwards; p_store
    (n, 21) or (0, 21): the upper triangle of P after each update, for
    :func:`armtrack.fusion.rts.rts_backward`.

    Rest, as VQF detects it: the gyro and the specific force low-passed with ``rest_tau``; a
    sample is still when the low-passed rate, and both sensors' deviations from their low-pass,
    stay under the thresholds (the gyro's, at least 3 sqrt(3) of its per-sample noise, so that a
    noisy gyro's tails do not break a rest); at rest when it has been still for ``rest_window_s``.
    """
    n = gyro.shape[0]
    store = p_store.shape[0] == n
    keep_field = field_out.shape[0] == n
    offset = acc_world_offset.shape[0] == n
    qw, qx, qy, qz = state[STATE_Q], state[STATE_Q + 1], state[STATE_Q + 2], state[STATE_Q + 3]
    bx, by, bz = state[STATE_B], state[STATE_B + 1], state[STATE_B + 2]
    P = state[STATE_P:STATE_P + 36].copy().reshape(6, 6)
    dx = np.zeros(6)
    ph = np.empty(6)
    kg = np.empty(6)
    pb = np.empty(6)  # the second row's, in the tilt's pair of updates
    kb = np.empty(6)
    K3 = np.empty((6, 3))  # the bias update's gain and P's columns
    PH3 = np.empty((6, 3))
    # the low-passed specific force in the world frame (acc_lp_tau > 0)
    lx, ly, lz = state[STATE_LP], state[STATE_LP + 1], state[STATE_LP + 2]
    lp_ready = state[STATE_LP + 3] != 0.0
    wr = state[STATE_REST:STATE_REST + 3].copy()  # the rest detector's low-passes
    ar = state[STATE_REST + 3:STATE_REST + 6].copy()
    still_s = state[STATE_REST + 6]
    wm = state[STATE_REST_MEAN:STATE_REST_MEAN + 3].copy()  # the mean rate since the sensor became still
    impact_left = state[STATE_IMPACT]
    tilt_unknown = state[STATE_TILT_UNKNOWN] != 0.0
    gated_s = state[STATE_GATE]  # how long the heading gate has held the field out
    catching_up = state[STATE_GATE + 1] != 0.0  # the gate gave up holding out: the heading follows the field
    ref_norm, ref_dip = state[STATE_FIELD], state[STATE_FIELD + 1]  # the field checker's state (_field_check)
    inside_s, inside_turn, vouched = state[STATE_FIELD + 2], state[STATE_FIELD + 3], state[STATE_FIELD + 4] != 0.0
    cand_norm, cand_dip, cand_s = state[STATE_FIELD + 5], state[STATE_FIELD + 6], state[STATE_FIELD + 7]
    cand_turn, disturbed_s = state[STATE_FIELD + 8], state[STATE_FIELD + 9]
    for k in range(k0, n):
        flags = 0
        step = 0.0
        if k > 0:
            step = t[k] - t[k - 1]
            if step > c.reinit_dt:
                flags |= FLAG_RESET  # a long gap: the caller reinitialises; keep propagating
            # predict: the nominal state (the bias decays towards zero with tau), then P
            px, py, pz = increment(t, gyro, k, c.average_samples)
            qw, qx, qy, qz = exp_right(qw, qx, qy, qz, px - bx * step, py - by * step, pz - bz * step)
            propagate(P, gyro[k, 0] - bx, gyro[k, 1] - by, gyro[k, 2] - bz, step, gyro_sat[k - 1, 0] or gyro_sat[k, 0],
                      gyro_sat[k - 1, 1] or gyro_sat[k, 1], gyro_sat[k - 1, 2] or gyro_sat[k, 2], c)
            decay = 1.0 - c.inv_bias_tau * step
            bx, by, bz = bx * decay, by * decay, bz * decay
        for i in range(6):
            dx[i] = 0.0
        nis = 0.0
        if c.rest_window_s > 0:
            alpha = step / (c.rest_tau + step)
            dw = da = wl = 0.0
            for i in range(3):
                wr[i] += alpha * (gyro[k, i] - wr[i])
                ar[i] += alpha * (acc[k, i] - ar[i])
                dw += (gyro[k, i] - wr[i]) ** 2
                da += (acc[k, i] - ar[i]) ** 2
                wl += wr[i] ** 2
            if wl < c.rest_rate**2 and dw < c.rest_rate_spread**2 and da < c.rest_acc_spread**2:
                still_s += step
                if c.rest_mean and still_s > 0:  # the mean rate since the sensor became still
                    for i in range(3):
                        wm[i] += (gyro[k, i] - wm[i]) * (step / still_s)
            else:
                still_s = 0.0
            if still_s >= c.rest_window_s:  # at rest the gyro reads its bias: z = w - b = db
                if c.rest_mean:
                    zx, zy, zz = wm[0], wm[1], wm[2]
                else:
                    zx, zy, zz = gyro[k, 0], gyro[k, 1], gyro[k, 2]
                nis += bias_update(P, dx, zx - bx, zy - by, zz - bz, c.rest_var, K3, PH3)
                flags |= FLAG_REST
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(qw, qx, qy, qz)
        gx, gy, gz = r20, r21, r22  # g = R^T e_z: the world's up in the sensor frame
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        # the direction the specific force is predicted in, with the attitude's error as its
        # rotation: the world's up; with a world-frame offset (the elbow's acceleration, eq. 15)
        # and no low-pass, that of R^T (g up + offset), for the offset turns with the attitude too
        fx, fy, fz = gx, gy, gz
        rax, ray, raz = ax, ay, az
        with_offset = offset and c.acc_lp_tau <= 0
        if offset:  # remove the world-frame offset (the elbow's), as R^T offset (eq. 15)
            ox, oy, oz = acc_world_offset[k, 0], acc_world_offset[k, 1], acc_world_offset[k, 2]
            px_ = r00 * ox + r10 * oy + r20 * oz
            py_ = r01 * ox + r11 * oy + r21 * oz
            pz_ = r02 * ox + r12 * oy + r22 * oz
            ax -= px_
            ay -= py_
            az -= pz_
            if with_offset:
                fx, fy, fz = c.gravity * gx + px_, c.gravity * gy + py_, c.gravity * gz + pz_
                inv_fn = 1.0 / np.sqrt(fx * fx + fy * fy + fz * fz)
                fx, fy, fz = fx * inv_fn, fy * inv_fn, fz * inv_fn
        an = np.sqrt(ax * ax + ay * ay + az * az)
        eps = an - c.gravity
        eps_out[k] = eps
        # an impact (a tap, a knock) steps the specific force from one sample to the next as no
        # body moves: it is neither gravity nor a motion whose velocity change averages out in the
        # low-pass (it clips the accelerometer, so its impulse is not all there); it and its
        # ringing, impact_s after it, give no tilt
        impact_left -= step
        if k > 0 and step > 0:
            jx, jy, jz = acc[k, 0] - acc[k - 1, 0], acc[k, 1] - acc[k - 1, 1], acc[k, 2] - acc[k - 1, 2]
            if jx * jx + jy * jy + jz * jz > (c.impact_jerk * step) ** 2:
                impact_left = c.impact_s
        acc_use = acc_ok[k] and impact_left <= 0.0
        if c.acc_lp_tau > 0 and acc_use:
            # Motion accelerations average out over seconds (the sensor stays near the body),
            # gravity does not: observe the direction of the world-frame low-pass (as VQF does).
            wx_ = r00 * ax + r01 * ay + r02 * az
            wy_ = r10 * ax + r11 * ay + r12 * az
            wz_ = r20 * ax + r21 * ay + r22 * az
            if lp_ready:
                alpha = step / (c.acc_lp_tau + step)
                lx += alpha * (wx_ - lx)
                ly += alpha * (wy_ - ly)
                lz += alpha * (wz_ - lz)
            else:
                lx, ly, lz = wx_, wy_, wz_
                lp_ready = True
            # back into the sensor frame with the current attitude
            ax = r00 * lx + r10 * ly + r20 * lz
            ay = r01 * lx + r11 * ly + r21 * lz
            az = r02 * lx + r12 * ly + r22 * lz
            an = np.sqrt(ax * ax + ay * ay + az * az)
            eps = an - c.gravity
        innov_out[k, 0] = innov_out[k, 1] = innov_out[k, 2] = np.nan
        if keep_field:
            field_out[k, 0] = field_out[k, 1] = np.nan
        # the share of the bias's initial variance left: while the bias is still unknown, the part of
        # the motion the low-pass has not averaged out counts as noise (start_tilt_var_per_eps), and
        # the corrections, the start's errors, turn the world-frame low-pass (lp_turns_at_start)
        unlearned = min(1.0, (P[3, 3] + P[4, 4] + P[5, 5]) * c.inv_init_bias_var)
        if acc_use and an > 0.1 * c.gravity:
            per_eps = c.tilt_var_per_eps + unlearned * c.start_tilt_var_per_eps
            var = c.tilt_var + per_eps * eps * eps + c.tilt_var_per_rate * (
                (gyro[k, 0] - bx) ** 2 + (gyro[k, 1] - by) ** 2 + (gyro[k, 2] - bz) ** 2)
            # residual r = a/|a| - f = [f x] dtheta (f the predicted direction above; g without an
            # offset) lies in the plane normal to f: its two components along t1, t2 (orthonormal,
            # normal to f) carry all of it, with rows h = t x f (the same information as the three
            # rows of [f x], in two updates). With the offset, the sample as read against R^T (g up
            # + offset): its Jacobian then has the elbow's acceleration in it, which g alone left
            # out, so that a heading error's share of the residual was taken for tilt (with the
            # field held out, the smoothed forearm turned by tens of degrees in a second)
            if with_offset:
                inv_raw = 1.0 / np.sqrt(rax * rax + ray * ray + raz * raz)
                rx, ry, rz = rax * inv_raw - fx, ray * inv_raw - fy, raz * inv_raw - fz
            else:
                inv_an = 1.0 / an
                rx, ry, rz = ax * inv_an - gx, ay * inv_an - gy, az * inv_an - gz
            if abs(fx) < 0.8:  # t1 = f x e_x, normalised
                t1x, t1y, t1z = 0.0, fz, -fy
            else:  # t1 = f x e_y
                t1x, t1y, t1z = -fz, 0.0, fx
            inv_tn = 1.0 / np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
            t1x, t1y, t1z = t1x * inv_tn, t1y * inv_tn, t1z * inv_tn
            t2x, t2y, t2z = fy * t1z - fz * t1y, fz * t1x - fx * t1z, fx * t1y - fy * t1x
            z1 = t1x * rx + t1y * ry + t1z * rz
            z2 = t2x * rx + t2y * ry + t2z * rz
            if with_offset:
                # the two rows in turn, the heading a consider state (Schmidt): its part of the
                # residual is in the variance, its gain and the bias's about the vertical zero, and
                # Joseph's form keeps P true to that gain. With the gain optimal the elbow's
                # acceleration, computed from the upper arm's estimate, steered the heading where
                # the field already holds it (the undisturbed wrist 1.7 -> 2.3 mm)
                nis += update_heading_considered(P, dx, t1y * fz - t1z * fy, t1z * fx - t1x * fz, t1x * fy - t1y * fx,
                                                 gx, gy, gz, z1, var, ph, kg)
                nis += update_heading_considered(P, dx, t1x, t1y, t1z, gx, gy, gz, z2, var, ph, kg)  # t2 x f = t1
            else:
                nis += attitude_pair_update(P, dx, t1y * fz - t1z * fy, t1z * fx - t1x * fz, t1x * fy - t1y * fx,
                                            t1x, t1y, t1z, z1, z2, var, ph, pb, kg, kb)  # t2 x f = t1
            innov_out[k, 0] = z1
            innov_out[k, 1] = z2
            flags |= FLAG_ACC_USED
        if mag_ok[k]:
            mx, my, mz = mag[k, 0], mag[k, 1], mag[k, 2]
            tau = mag_delay[k] if mag_delay.shape[0] == n else mag_delay[0]
            if tau != 0.0:  # m - tau w x m + tau^2/2 w x (w x m), w = the rate now
                w0, w1, w2 = gyro[k, 0] - bx, gyro[k, 1] - by, gyro[k, 2] - bz
                cx, cy, cz = w1 * mz - w2 * my, w2 * mx - w0 * mz, w0 * my - w1 * mx
                ex, ey, ez = w1 * cz - w2 * cy, w2 * cx - w0 * cz, w0 * cy - w1 * cx
                half = 0.5 * tau * tau
                mx, my, mz = mx - tau * cx + half * ex, my - tau * cy + half * ey, mz - tau * cz + half * ez
            mn = np.sqrt(mx * mx + my * my + mz * mz)
            mwx = r00 * mx + r01 * my + r02 * mz
            mwy = r10 * mx + r11 * my + r12 * mz
            mwz = r20 * mx + r21 * my + r22 * mz
            d = -mwz / mn if mn > 0 else 0.0  # the sine of the dip
            if keep_field:
                field_out[k, 0], field_out[k, 1] = mn, d
            turn = step * np.sqrt((gyro[k, 0] - bx) ** 2 + (gyro[k, 1] - by) ** 2 + (gyro[k, 2] - bz) ** 2)
            was_vouched = vouched
            # the tilt's variance (P's part normal to the vertical, two axes): a dip seen through a
            # tilt known to sigma is known no better, so while sigma exceeds a third of the dip's
            # gate (a start in motion, whose first attitude the motion tilted by tens of degrees)
            # the field is neither judged nor used, and that time is no disturbance
            tilt_var = (P[0, 0] + P[1, 1] + P[2, 2]) - (gx * (P[0, 0] * gx + P[0, 1] * gy + P[0, 2] * gz)
                                                        + gy * (P[1, 0] * gx + P[1, 1] * gy + P[1, 2] * gz)
                                                        + gz * (P[2, 0] * gx + P[2, 1] * gy + P[2, 2] * gz))
            if tilt_var > 2.0 * (c.dip_tol / DIP_GATE_SIGMAS) ** 2:
                use = new_field = False
                tilt_unknown = True
            else:
                if tilt_unknown and not vouched:
                    # the heading so far came from a field seen through that tilt (off by the tilt's
                    # error times tan(dip)), which nothing vouched for: as after an unvouched field
                    heading_variance_added(P, gx, gy, gz, UNKNOWN_HEADING_VAR)
                tilt_unknown = False
                (use, new_field, ref_norm, ref_dip, inside_s, inside_turn, vouched, cand_norm, cand_dip, cand_s,
                 cand_turn, disturbed_s) = _field_check(c, mn, d, turn, step, ref_norm, ref_dip, inside_s, inside_turn,
                                                        vouched, cand_norm, cand_dip, cand_s, cand_turn, disturbed_s)
            if new_field:
                flags |= FLAG_MAG_NEW_FIELD
                if not was_vouched:
                    # the heading so far came from the field just replaced, which nothing vouched
                    # for: it may be off by anything, a uniform heading's spread (pi^2 / 3) about
                    # the world's vertical, and this field sets it
                    heading_variance_added(P, gx, gy, gz, UNKNOWN_HEADING_VAR)
            psi = arctan2_near_axis(mwx, mwy) if use else 0.0  # east over north: 0 when the field points north
            hx, hy, hz = gx, gy, gz  # the residual's dependence on the attitude error: the heading's ...
            if use and c.heading_tilt and mwx * mwx + mwy * mwy > 1e-6 * mn * mn:  # ... and the tilt's
                hx, hy, hz = heading_jacobian(r00, r01, r02, r10, r11, r12, mx, my, mz, mwx, mwy)
            if use and c.heading_gate > 0:
                # the innovation against its own spread: a field turned by a disturbance that kept
                # its norm and dip; for at most heading_gate_s at a time, then the heading follows the
                # field until they agree again (a true drift, a new field)
                pg = (hx * (P[0, 0] * hx + P[0, 1] * hy + P[0, 2] * hz) + hy * (P[1, 0] * hx + P[1, 1] * hy + P[1, 2] * hz)
                      + hz * (P[2, 0] * hx + P[2, 1] * hy + P[2, 2] * hz))
                innov = psi - (hx * dx[0] + hy * dx[1] + hz * dx[2])
                if innov * innov <= c.heading_gate**2 * (pg + c.heading_var):
                    gated_s = 0.0
                    catching_up = False
                elif gated_s >= c.heading_gate_s or new_field:
                    catching_up = True  # held out long enough (or a new field): follow it until consistent
                elif not catching_up:
                    use = False
                    gated_s += step
            if use:
                nis += heading_update(P, dx, gx, gy, gz, hx, hy, hz, psi, c.heading_var, ph, kg, c.heading_bias)
                innov_out[k, 2] = psi
                flags |= FLAG_MAG_USED
            else:
                flags |= FLAG_MAG_GATED
        turn = 1.0 if c.acc_lp_strapdown else (unlearned if c.lp_turns_at_start else 0.0)
        if turn > 0.0 and c.acc_lp_tau > 0 and lp_ready:
            # the low-pass in the frame the gyro integrates (as VQF keeps it): the correction
            # turns the world as the filter sees it, R <- R exp([dtheta x]), so it turns the
            # low-pass with it, L <- exp([R dtheta x]) L (to first order, as the feedback below);
            # else the samples rotated with the attitude before the correction pull it back.
            # In the world frame, the share ``turn`` of it while the bias is unknown: the samples
            # already in the low-pass were rotated with an attitude off by the start's errors,
            # which the correction removes
            ux = (r00 * dx[0] + r01 * dx[1] + r02 * dx[2]) * turn
            uy = (r10 * dx[0] + r11 * dx[1] + r12 * dx[2]) * turn
            uz = (r20 * dx[0] + r21 * dx[1] + r22 * dx[2]) * turn
            lx, ly, lz = lx + (uy * lz - uz * ly), ly + (uz * lx - ux * lz), lz + (ux * ly - uy * lx)
        # closed loop: feed back and reset; a correction beyond 0.1 rad (a heading that a field has
        # just set, after UNKNOWN_HEADING_VAR) as the whole rotation, which the first order
        # shortens (148 deg to 104)
        if dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2] < 1e-2:
            qw, qx, qy, qz = small_right(qw, qx, qy, qz, dx[0], dx[1], dx[2])
        else:
            qw, qx, qy, qz = exp_right(qw, qx, qy, qz, dx[0], dx[1], dx[2])
        bx += dx[3]
        by += dx[4]
        bz += dx[5]
        q_out[k, 0], q_out[k, 1], q_out[k, 2], q_out[k, 3] = qw, qx, qy, qz
        b_out[k, 0], b_out[k, 1], b_out[k, 2] = bx, by, bz
        var_out[k, 0], var_out[k, 1], var_out[k, 2] = P[0, 0], P[1, 1], P[2, 2]
        nis_out[k] = nis
        flags_out[k] = flags
        if store:
            m_ = 0
            for i in range(6):
                for j in range(i, 6):
                    p_store[k, m_] = P[i, j]
                    m_ += 1
    state[STATE_Q], state[STATE_Q + 1], state[STATE_Q + 2], state[STATE_Q + 3] = qw, qx, qy, qz
    state[STATE_B], state[STATE_B + 1], state[STATE_B + 2] = bx, by, bz
    for i in range(6):
        for j in range(6):
            state[STATE_P + 6 * i + j] = P[i, j]
    state[STATE_LP], state[STATE_LP + 1], state[STATE_LP + 2] = lx, ly, lz
    state[STATE_LP + 3] = 1.0 if lp_ready else 0.0
    for i in range(3):
        state[STATE_REST + i] = wr[i]
        state[STATE_REST + 3 + i] = ar[i]
    state[STATE_REST + 6] = still_s
    for i in range(3):
        state[STATE_REST_MEAN + i] = wm[i]
    state[STATE_IMPACT] = impact_left
    state[STATE_TILT_UNKNOWN] = 1.0 if tilt_unknown else 0.0
    state[STATE_GATE] = gated_s
    state[STATE_GATE + 1] = 1.0 if catching_up else 0.0
    state[STATE_FIELD], state[STATE_FIELD + 1], state[STATE_FIELD + 2] = ref_norm, ref_dip, inside_s
    state[STATE_FIELD + 3], state[STATE_FIELD + 4] = inside_turn, 1.0 if vouched else 0.0
    state[STATE_FIELD + 5], state[STATE_FIELD + 6], state[STATE_FIELD + 7] = cand_norm, cand_dip, cand_s
    state[STATE_FIELD + 8], state[STATE_FIELD + 9] = cand_turn, disturbed_s


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
