"""Strapdown attitude integration (paper section 4.1): gyro rates to rotation increments.

The attitude is propagated sample by sample, q_{k+1} = q_k (x) exp(phi_k), with phi_k the
rotation vector over [t_k, t_{k+1}]. The paper's "rotation vector three-sample method":
the rate is modelled by the quadratic through the samples k-1, k, k+1, integrated over the
interval, plus the coning term (dt^2 / 12) w_k x w_{k+1} that compensates the
non-commutativity of finite rotations (Bortz's equation to third order). At the first and
last interval only two samples exist: the trapezoid with the same coning term.
Uneven sample spacing is handled exactly (the quadratic uses the actual times).

That method suits instantaneous samples, such as the paper's analog gyros read by an ADC. A
digital MEMS gyro outputs the mean rate over each output period (its decimation filter
averages), so sample k stands for the interval (t_{k-1}, t_k]: ``average`` integrates the
angle increments w_k (t_k - t_{k-1}) with the two-sample coning term
(1/12) dtheta_{k-1} x dtheta_k (Savage's strapdown algorithm for incremental angles). On
BROAD's digital IMU the instantaneous reading lags by half a sample (measured: 1.63 against
1.00 deg inclination RMSE on trial 07, fast rotation).
"""

from __future__ import annotations

import numpy as np

METHODS = ("three_sample", "average", "single_sample")


def rotation_increments(t_s: np.ndarray, gyro: np.ndarray, method: str = "three_sample") -> np.ndarray:
    """Rotation vectors (n-1, 3), rad, between consecutive samples of rates ``gyro`` (n, 3), rad/s.

    ``average``: sample k+1 is the mean rate over [t_k, t_k+1], with the two-sample coning term.
    ``single_sample``: phi_k = w_k dt_k (rectangle rule, no coning term), for comparison.
    """
    t = np.asarray(t_s, float)
    w = np.asarray(gyro, float)
    h = np.diff(t)[:, None]  # (n-1, 1)
    if method == "single_sample":
        return w[:-1] * h
    if method == "average":
        dtheta = w[1:] * h
        phi = dtheta.copy()
        phi[1:] += np.cross(dtheta[:-1], dtheta[1:]) / 12.0
        return phi
    if method != "three_sample":
        raise ValueError(f"method must be one of {METHODS}")
    w0, w1 = w[:-1], w[1:]
    phi = 0.5 * h * (w0 + w1)  # trapezoid: exact for a linear rate
    if len(w) >= 3:
        # interior intervals [t_k, t_k+1], k = 1..n-2: quadratic through k-1, k, k+1
        wm, wk, wp = w[:-2], w[1:-1], w[2:]
        h0, h1 = h[:-1], h[1:]
        d1, d0 = wp - wk, wm - wk
        c = (d1 * h0 + d0 * h1) / (h0 * h1 * (h0 + h1))
        b = (d1 - c * h1**2) / h1
        phi[1:] = wk * h1 + b * h1**2 / 2 + c * h1**3 / 3
    return phi + (h**2 / 12.0) * np.cross(w0, w1)
