"""A nine-axis fusion's heading taken back out: the heading re-integrated from the gyro."""

import numpy as np

from armtrack.kinematics.gyro_heading import quaternion_with_gyro_heading
from armtrack.quaternion import (quaternion_conjugate, quaternion_from_rotation_vector, quaternion_multiply,
                                 quaternion_normalize, rotation_angle)


def _turning(n=4000, dt=0.005, seed=3):
    """A sensor turning about every axis at up to a few rad/s, integrated exactly from its
    instantaneous rates (the rate constant over each step's midpoint)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    phases = rng.uniform(0, 2 * np.pi, (3, 3))
    w = sum(np.sin(2 * np.pi * f * t[:, None] + phases[i]) * a for i, (f, a) in enumerate(((0.3, 2.0), (0.9, 1.0), (2.1, 0.5))))
    q = np.empty((n, 4))
    q[0] = quaternion_normalize(rng.normal(size=4))
    for k in range(1, n):
        q[k] = quaternion_multiply(q[k - 1], quaternion_from_rotation_vector(0.5 * (w[k - 1] + w[k]) * dt))
    return t, q, w


def test_a_field_s_heading_is_turned_back_and_the_inclination_kept():
    t, q, w = _turning()
    # what a field disturbed near the sensor does to a fusion's heading: turns about the vertical
    excess = 0.4 * np.sin(0.7 * t) + 0.1 * t
    steered = quaternion_multiply(quaternion_from_rotation_vector(np.outer(excess, [0, 0, 1.0])), q)
    back = quaternion_with_gyro_heading(t, steered, w, average_samples=False)
    error = np.degrees(rotation_angle(quaternion_multiply(back, quaternion_conjugate(q))))
    assert error.max() < 0.01, error.max()  # measured 0.0015 deg, from 29
    assert np.degrees(rotation_angle(quaternion_multiply(steered, quaternion_conjugate(q)))).max() > 25
    # a six-axis fusion's orientation, which followed the gyro, is left as it was
    same = quaternion_with_gyro_heading(t, q, w, average_samples=False)
    assert np.degrees(rotation_angle(quaternion_multiply(same, quaternion_conjugate(q)))).max() < 1e-6
