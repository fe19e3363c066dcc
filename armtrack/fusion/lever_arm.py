"""Lever-arm (motion-acceleration) compensation of the accelerometers (paper section 4.2).

With w, w' a segment's angular velocity and acceleration in its own frame and r a point fixed
in it, the point's acceleration relative to the segment's origin is

    d(w, r) = w' x r + w x (w x r)                                   (eq. 9)

The upper-arm accelerometer, r1 from the shoulder, is compensated as a1_hat = a1 - d(w1, r1)
(eq. 11). The forearm's also carries the elbow's acceleration, R2^T R1 d(w1, r_e) with
r_e = [0, l1, 0] (eqs. 13-15): that term is a world-frame vector here, passed to the filter,
which rotates it with its own forearm attitude. Offline, w' comes from a Savitzky-Golay
derivative of the gyro.
"""

from __future__ import annotations

import numpy as np

from armtrack.quaternion import cross, quaternion_rotate

#: Savitzky-Golay window (s) and polynomial order for w'. Measured on the simulator's `fast`
#: motion, paper profile at 100 Hz, seeds 1-3, peak tilt error of the compensated accelerometer
#: against the truth (the paper's observation comparison), forearm: (4, 0.08 s) 3.49 / 4.60 /
#: 4.18 deg, (4, 0.12 s) 1.89 / 1.86 / 2.40, (4, 0.16 s) 1.92 / 1.09 / 2.53, (3, 0.16 s) 1.12 / 1.09 /
#: 1.19 deg, with the fused forearm's RMSE 0.30 / 0.25 / 0.38 deg for (4, 0.08 s) and 0.28 / 0.26 /
#: 0.31 for (3, 0.16 s), peak |epsilon| <= 0.028 g for both. With ideal (noise-free) sensors a short
#: window is best: (3, 0.03 s) 0.00096 g.
DERIVATIVE_WINDOW_S = 0.16
DERIVATIVE_POLYORDER = 3


def angular_acceleration(t_s: np.ndarray, gyro: np.ndarray, window_s: float = DERIVATIVE_WINDOW_S,
                         polyorder: int = DERIVATIVE_POLYORDER) -> np.ndarray:
    """w' (n, 3), rad/s^2: the Savitzky-Golay derivative of the rates, on the nominal spacing
    (the median of the first intervals), as :class:`armtrack.fusion.derivative.DerivativeStream`
    gives it in blocks."""
    from armtrack.fusion.derivative import DerivativeStream

    d = DerivativeStream(window_s, polyorder)
    head = d.push(np.asarray(t_s, float), np.asarray(gyro, float))
    return np.concatenate([head, d.finish()])


def angular_acceleration_at(t_s: np.ndarray, gyro: np.ndarray, index: np.ndarray,
                            window_s: float = DERIVATIVE_WINDOW_S, polyorder: int = DERIVATIVE_POLYORDER,
                            dt: float | None = None) -> np.ndarray:
    """w' (k, 3), rad/s^2, at the samples ``index`` (k,) only, each at least half the window from
    either end: what :func:`angular_acceleration` gives there (dt: the recording's nominal
    interval, where t_s is a part of it)."""
    from armtrack.fusion.derivative import derivative_at

    return derivative_at(np.asarray(t_s, float), gyro, index, window_s, polyorder, dt)


def lever_acceleration(w: np.ndarray, w_dot: np.ndarray, r) -> np.ndarray:
    """d(w, r) = w' x r + w x (w x r), (n, 3), in the segment frame (eq. 9)."""
    r = np.asarray(r, float)
    return cross(w_dot, r) + cross(w, cross(w, r))


def compensate(acc: np.ndarray, w: np.ndarray, w_dot: np.ndarray, r) -> np.ndarray:
    """a_hat = a - d(w, r) (eq. 11; the forearm's own term of eq. 15)."""
    return np.asarray(acc, float) - lever_acceleration(w, w_dot, r)


def elbow_acceleration_world(q_upper: np.ndarray, w1: np.ndarray, w1_dot: np.ndarray, r_elbow) -> np.ndarray:
    """R1 d(w1, r_e): the elbow's acceleration in the world frame (eqs. 13-14), (n, 3)."""
    return quaternion_rotate(q_upper, lever_acceleration(w1, w1_dot, r_elbow))
