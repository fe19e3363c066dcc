"""The attitude a piece of a recording starts from.

The first attitude is the direction of gravity in the first samples' specific force (with the
field's, for the heading: :func:`armtrack.fusion.observation.initial_attitude`). At rest that is
their mean over ``init_window_s``. In motion it is not: the mean is tilted by the motion's
acceleration, tens of degrees 0.1 s into a movement, and an accelerometer cannot tell a steady
acceleration from a tilt over so short a window. Over a longer window the motion's acceleration
averages out, for what it adds to the specific force's mean is the velocity change over the
window divided by its length (a hand stays near the body), so in motion the first attitude's up
is the mean over :data:`ALIGNED_WINDOW_S` of the specific force, each sample turned into the first
sample's frame by the gyro (the rotation increments the filter integrates; a bias still unknown
turns them by at most its rate times the window), and its north the field's mean over the first
window in that frame (the field needs no averaging against the motion, and a disturbance within
2 s turned the heading: 7 deg on a simulated forearm). Started 0.1 s into a simulated
movement, the first attitude's tilt errs by 19 deg (median of sixteen cases; at most 29) from the
first window's mean and by 0.8 (at most 3.9) from the aligned one.

Still, for this purpose, is the rest detector's test over the first window: the rate's and the
specific force's RMS deviations from their means within its spreads. A start at rest then takes
the first window's mean as before, and so does a window with a rate or specific force that is
not a number (a NaN rate leaves the turn from the first sample unknown).

The world-frame low-pass still starts at the first sample's specific force. Started at the aligned
mean's gravity instead (tried), the arm segments of ``bench_free_arm.py --quick`` lost: their
inclination against VQF's 0.454 -> 0.588 (``free_arm``) and 0.630 -> 0.775 (``free_imu``), though
a hand-held start 1.5 s into the motion gained (docs/fusion.md, "A start in motion").
"""

from __future__ import annotations

import numpy as np
from numba import njit

from armtrack.fusion.coefficients import initial_covariance
from armtrack.fusion.ekf_steps import Coefficients, exp_right, increment, rotation_matrix
from armtrack.fusion.observation import initial_attitude
from armtrack.fusion.settings import FusionSettings
from armtrack.kernel_cache import refresh

#: s: the window whose gyro-aligned mean gives the first attitude in motion (the forward filter's
#: reference window: it waits for these samples already)
ALIGNED_WINDOW_S = 2.0


@njit(cache=True, error_model="numpy")
def in_first_frame(t, gyro, vectors, average, out):
    """Each row of ``vectors`` (n, 3), a sample's, turned into the frame of sample 0 by the
    rotation the gyro (n, 3) rad/s integrates from it (:func:`~armtrack.fusion.ekf_steps.increment`,
    as the filter does): out[k] = R_0k vectors[k]."""
    qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0
    for k in range(t.shape[0]):
        if k > 0:
            px, py, pz = increment(t, gyro, k, average)
            qw, qx, qy, qz = exp_right(qw, qx, qy, qz, px, py, pz)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(qw, qx, qy, qz)
        vx, vy, vz = vectors[k, 0], vectors[k, 1], vectors[k, 2]
        out[k, 0] = r00 * vx + r01 * vy + r02 * vz
        out[k, 1] = r10 * vx + r11 * vy + r12 * vz
        out[k, 2] = r20 * vx + r21 * vy + r22 * vz


def window_samples(t: np.ndarray, window_s: float) -> int:
    """How many of the samples at times t (n,) s lie within ``window_s`` of the first: at least one."""
    return max(1, int(np.searchsorted(t, t[0] + window_s)))


def is_still(gyro: np.ndarray, acc: np.ndarray, rate_spread: float, acc_spread: float) -> bool:
    """The rates (m, 3) rad/s and specific forces (m, 3) m/s^2 of a window deviate from their
    means by at most ``rate_spread`` (rad/s) and ``acc_spread`` (m/s^2), RMS."""
    def spread(x):
        return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))

    return spread(gyro) <= rate_spread and spread(acc) <= acc_spread


def first_attitude(t: np.ndarray, gyro: np.ndarray, acc: np.ndarray, mag: np.ndarray | None, init_window_s: float,
                   rate_spread: float, acc_spread: float, average: bool) -> np.ndarray:
    """The attitude q_W<-S (4,) a piece starts from.

    t (n,) s, gyro (n, 3) rad/s, acc (n, 3) m/s^2, mag (n, 3) or None: the piece's first samples,
    at least ``init_window_s`` of them and as many of :data:`ALIGNED_WINDOW_S` as there are;
    rate_spread, acc_spread: the rest detector's (:func:`is_still`); average: gyro samples are
    means over their period (the filter's ``gyro_sampling``)."""
    t = np.asarray(t, float)
    init = window_samples(t, init_window_s)
    n = max(init, window_samples(t, ALIGNED_WINDOW_S))
    readable = np.isfinite(gyro[:n]).all() and np.isfinite(acc[:n]).all()  # one NaN rate breaks the turn
    if not readable or is_still(gyro[:init], acc[:init], rate_spread, acc_spread):
        return initial_attitude(acc[:init], mag[:init] if mag is not None else None)
    w = np.ascontiguousarray(gyro[:n], float)

    def aligned(v, m):  # the first m rows of v in the first sample's frame
        out = np.empty((m, 3))
        in_first_frame(t[:m], w[:m], np.ascontiguousarray(v[:m], float), average, out)
        return out

    # the field needs no averaging against the motion, and a disturbance within the longer window
    # would turn the heading: its mean over the first window, in the same frame
    return initial_attitude(aligned(acc, n), aligned(mag, init) if mag is not None else None)


def first_state(s: FusionSettings, c: Coefficients, t: np.ndarray, gyro: np.ndarray, acc: np.ndarray,
                mag: np.ndarray | None, q0=None) -> tuple[np.ndarray, np.ndarray]:
    """(q0, P0) a piece starts from, for the forward filter and the smoother alike: q0 as the
    caller gives it, with the settings' P0, or :func:`first_attitude` from the piece's first
    samples (as :func:`first_attitude` takes them), with P0 widened by its first window's motion
    (:func:`armtrack.fusion.coefficients.initial_covariance`); c: the piece's coefficients."""
    if q0 is not None:
        return np.asarray(q0, float), initial_covariance(s)
    init = window_samples(t, s.init_window_s)  # the window first_attitude takes at rest
    return (first_attitude(t, gyro, acc, mag, s.init_window_s, c.rest_rate_spread, c.rest_acc_spread,
                           c.average_samples), initial_covariance(s, acc[:init]))


refresh(globals())  # numba keys its cache on this file alone (armtrack.kernel_cache)
