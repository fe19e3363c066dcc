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
    instantaneous, integrated by the trapezoid). The first sample's heading is kept."""
    dt = np.diff(t_s)
    up = vertical_from_quaternion(q)  # R^T e_z: the vertical in S
    rate = w[1:] if average_samples else 0.5 * (w[1:] + w[:-1])
    gyro_step = np.einsum("ni,ni->n", 0.5 * (up[1:] + up[:-1]), rate) * dt
    fused_step = rotation_vector_from_quaternion(quaternion_multiply(q[1:], quaternion_conjugate(q[:-1])))[:, 2]
    excess = np.concatenate([[0.0], np.cumsum(fused_step - gyro_step)])
    turn_back = quaternion_from_rotation_vector(np.outer(-excess, [0.0, 0.0, 1.0]))
    return quaternion_multiply(turn_back, q)
