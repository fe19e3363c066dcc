"""The attitude that the accelerometer (and magnetometer) imply: the filter's observation.

The paper's Figs. 6b-c and 7b-c plot pitch, roll and course computed from the raw acceleration
and from the compensated one. Here a sensor's attitude is described as its chain angles about
the world: R_W<-S = Rz(course) Rx(pitch) Ry(roll), so course is the heading of the sensor's y
axis (0: north), pitch its elevation above the horizontal, and roll the turn about it (the same
decomposition as the shoulder's in :mod:`armtrack.kinematics.joint_angles`). From the specific force alone
pitch and roll follow; the course needs the field too (a tilt-compensated compass, TRIAD).
"""

from __future__ import annotations

import numpy as np

from armtrack.quaternion import matrix_from_quaternion, quaternion_from_matrix


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def attitude_from_vectors(acc: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
    """R_W<-S (n, 3, 3) per sample from the specific force (n, 3) and the field (n, 3) or None.

    The rows of R_W<-S are the world's east, north and up axes in sensor coordinates: up = a/|a|,
    east = m x up normalized, north = up x east. Without a field, east is the sensor's x axis made
    horizontal (course unknown: 0 for x horizontal east).
    """
    up = _unit(np.asarray(acc, float))
    if mag is None:
        ref = np.broadcast_to([0.0, 1.0, 0.0], up.shape)
        east = _unit(np.cross(ref, up))
    else:
        east = _unit(np.cross(np.asarray(mag, float), up))
    north = np.cross(up, east)
    return np.stack([east, north, up], axis=1)


def course_pitch_roll(r_ws: np.ndarray) -> np.ndarray:
    """(n, 3) rad: course, pitch, roll of orientations R_W<-S (n, 3, 3)."""
    from armtrack.kinematics.joint_angles import chain_angles  # here: fuse needs no kinematics (80 ms of imports)

    angles, _ = chain_angles(r_ws)
    return angles  # a = course, b = pitch, c = roll


def course_pitch_roll_of_quaternions(q: np.ndarray) -> np.ndarray:
    return course_pitch_roll(matrix_from_quaternion(q))


def initial_attitude(acc: np.ndarray, mag: np.ndarray | None) -> np.ndarray:
    """q_W<-S from mean specific force (up) and field (north), TRIAD; heading 0 without mag."""
    up = np.asarray(acc, float).mean(axis=0)
    up /= np.linalg.norm(up)
    if mag is not None:
        m = np.asarray(mag, float).mean(axis=0)
        east = np.cross(m, up)
    else:  # no heading information: take the sensor x axis, made horizontal, as east
        east = np.array([1.0, 0, 0]) - up[0] * up
        if np.linalg.norm(east) < 1e-6:
            east = np.array([0.0, 1, 0]) - up[1] * up
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    # R_W<-S has the world axes, in sensor coordinates, as its rows
    return quaternion_from_matrix(np.stack([east, north, up]))
