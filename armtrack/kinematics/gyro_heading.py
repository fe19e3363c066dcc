"""Orientations whose heading follows the gyro alone: a nine-axis fusion's field taken back out.

The joint's axes are fitted to the two sensors' relative orientation, with a free heading offset
per window (:mod:`.axis_fit`): a six-axis fusion's relative heading drifts slowly, and the offsets
take that up. A nine-axis fusion's does not drift, but wherever steel near one sensor turns its
field by a few degrees inside the fusion's gates, its heading follows the field for seconds,
faster than a window's offset can: the fit then reads the turn as the joint's, and its axes come
out several degrees off (misfit 1.7 against 0.1 deg on a simulated elbow with local disturbances).

So the fit takes each orientation with its heading re-integrated from the gyro: the vertical part
of each step's turn in the world, (R w) . e_z dt = up_S . w dt, depends on the inclination alone,
which the field does not set. What the fusion's heading did beyond that (the field's corrections)
is summed and turned back about the vertical.
"""

from __future__ import annotations

import numpy as np

from armtrack.quaternion import (quaternion_conjugate, quaternion_from_rotation_vector, quaternion_multiply,
                                 rotation_vector_from_quaternion, vertical_from_quaternion)


def quaternion_with_gyro_heading(t_s: np.ndarray, q: np.ndarray, w: np.ndarray, average_samples: bool) -> np.ndarray:
    """q_W<-S (n, 4) with its heading's steps replaced by the gyro's: t_s (n,) s; w (n, 3) rad/s
    in S, bias removed; average_samples: each rate is the mean over the period before it (else
    instantaneous, integrated by the trapezoid). The first sample's heading is kept.
    :class:`GyroHeading` fed everything at once."""
    return GyroHeading(average_samples).push(t_s, q, w)


class GyroHeading:
    """:func:`quaternion_with_gyro_heading` of a recording that comes in blocks: the excess
    heading summed from the first sample on, and the last sample, carried from block to block."""

    def __init__(self, average_samples: bool):
        self.average_samples = average_samples
        self.last: tuple | None = None  # (t, q, w) of the last sample
        self.excess = 0.0  # rad, the fused heading's steps beyond the gyro's, summed to the last sample

    def push(self, t_s: np.ndarray, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        n = len(t_s)
        if not n:
            return np.zeros((0, 4))
        if self.last is None:
            t, qq, ww = np.asarray(t_s, float), np.asarray(q, float), np.asarray(w, float)
        else:
            t, qq, ww = (np.concatenate([b[None] if np.ndim(b) else np.atleast_1d(b), x]) for b, x in
                         zip(self.last, (np.asarray(t_s, float), np.asarray(q, float), np.asarray(w, float))))
        dt = np.diff(t)
        up = vertical_from_quaternion(qq)  # R^T e_z: the vertical in S
        rate = ww[1:] if self.average_samples else 0.5 * (ww[1:] + ww[:-1])
        gyro_step = np.einsum("ni,ni->n", 0.5 * (up[1:] + up[:-1]), rate) * dt
        fused_step = rotation_vector_from_quaternion(quaternion_multiply(qq[1:], quaternion_conjugate(qq[:-1])))[:, 2]
        # summed on from the last sample's total, in the same order as over the whole recording
        excess = np.cumsum(np.r_[self.excess, fused_step - gyro_step])
        if self.last is not None:
            excess = excess[1:]
        self.excess = float(excess[-1])
        self.last = (float(t[-1]), qq[-1].copy(), ww[-1].copy())
        turn_back = quaternion_from_rotation_vector(np.outer(-excess, [0.0, 0.0, 1.0]))
        return quaternion_multiply(turn_back, np.asarray(q, float))
