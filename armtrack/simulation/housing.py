"""A sensor module shaken on its mount (impacts, vibration): small rotations and translations of
the housing about the sensor's point, with exact rates and accelerations.

A shake moves the sensor, within its window [start, start + duration], by a rotation
Rot(n, theta(t)) about its own point (n fixed in the sensor frame) and a displacement x(t) d
(d fixed in the sensor frame). Both vanish with their first two derivatives at the window's ends:
the housing leaves its mount at rest and returns to it. With shakes k = 1, 2, ... the sensor's
orientation is R_W<-S = R_0 Rot(n_1, theta_1) Rot(n_2, theta_2) ... (R_0 the orientation without
them) and its rates come from the chain recursion (:func:`armtrack.arm.compose`), exactly. Its
point is p_0 + R_W<-S p, p = sum_k x_k d_k (sensor frame), so its specific force gains, in the
sensor frame, the relative-motion terms p'' + 2 w x p' + w' x p + w x (w x p), with w and w' the
sensor's body rate and angular acceleration (rad/s, rad/s^2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from armtrack.arm import SegmentMotion, axis_rotation, compose


class ShakeShape(Protocol):
    """A shake's time course: ``duration``, s, and ``evaluate(tau)`` at local times tau (n,), s,
    giving (n, 2) arrays q, q', q'': column 0 the rotation angle, rad, column 1 the displacement, m."""

    duration: float

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class Shake:
    """One shake of one sensor: it starts at ``start``, s, turns the sensor about ``axis`` (3,) and
    moves it along ``direction`` (3,) (unit vectors, sensor frame) by ``shape``'s angle and displacement."""

    start: float
    axis: np.ndarray
    direction: np.ndarray
    shape: ShakeShape


def shaken(sensor: SegmentMotion, t_s: np.ndarray, shakes: list[Shake]) -> tuple[SegmentMotion, np.ndarray, np.ndarray]:
    """The sensor's motion with its shakes: (its motion, the displacement p (n, 3), m, sensor frame,
    the specific force the displacement adds (n, 3), m/s^2, sensor frame), at sorted times t_s (n,), s.
    Each shake is evaluated on the samples of its own window only."""
    t = np.asarray(t_s, float)
    rot, w, acc = sensor.rotation.copy(), sensor.angular_velocity.copy(), sensor.angular_acceleration.copy()
    p, pd, pdd = np.zeros((3, len(t), 3))
    for s in shakes:
        lo, hi = np.searchsorted(t, [s.start, s.start + s.shape.duration])
        if lo == hi:
            continue
        q, qd, qdd = s.shape.evaluate(t[lo:hi] - s.start)
        moved = compose(SegmentMotion(rot[lo:hi], w[lo:hi], acc[lo:hi]),
                        axis_rotation(s.axis, q[:, 0], qd[:, 0], qdd[:, 0]))
        rot[lo:hi], w[lo:hi], acc[lo:hi] = moved.rotation, moved.angular_velocity, moved.angular_acceleration
        for out, col in ((p, q), (pd, qd), (pdd, qdd)):
            out[lo:hi] += col[:, 1:2] * s.direction
    extra = pdd + 2 * np.cross(w, pd) + np.cross(acc, p) + np.cross(w, np.cross(w, p))
    return SegmentMotion(rot, w, acc), p, extra


def unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) directions uniform on the sphere."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)
