"""Quaternions, Hamilton convention, scalar first ``[w, x, y, z]``, vectorized over rows.

A quaternion q = q_W<-S rotates sensor-frame vectors into the world: v_W = q (x) v_S (x) q*.
Every function takes arrays of shape (..., 4) / (..., 3) and works row by row.
"""

from __future__ import annotations

import numpy as np


def quaternion_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p (x) q."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quaternion_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))  # filled in place: stacking nine columns costs more than computing them
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def vertical_from_quaternion(q: np.ndarray) -> np.ndarray:
    """The world's vertical in the sensor's frame, R^T e_z (..., 3): the third row of
    :func:`matrix_from_quaternion`, to the bit, without the other six entries."""
    w, x, y, z = np.moveaxis(np.asarray(q, float), -1, 0)
    v = np.empty(np.shape(w) + (3,))
    v[..., 0] = 2 * (x * z - w * y)
    v[..., 1] = 2 * (y * z + w * x)
    v[..., 2] = 1 - 2 * (x * x + y * y)
    return v


def quaternion_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (w >= 0) of rotation matrices (..., 3, 3), robust near 180 deg."""
    r = np.asarray(r, float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    trace = m00 + m11 + m22
    cands = np.empty(r.shape[:-2] + (4, 4))  # filled in place, as matrix_from_quaternion
    d21, d02, d10 = r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]
    s01, s02, s12 = r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1]
    cands[..., 0, 0], cands[..., 0, 1], cands[..., 0, 2], cands[..., 0, 3] = 1 + trace, d21, d02, d10
    cands[..., 1, 0], cands[..., 1, 1], cands[..., 1, 2], cands[..., 1, 3] = d21, 1 + m00 - m11 - m22, s01, s02
    cands[..., 2, 0], cands[..., 2, 1], cands[..., 2, 2], cands[..., 2, 3] = d02, s01, 1 - m00 + m11 - m22, s12
    cands[..., 3, 0], cands[..., 3, 1], cands[..., 3, 2], cands[..., 3, 3] = d10, s02, s12, 1 - m00 - m11 + m22
    # use the candidate with the largest diagonal term: best conditioned
    best = np.argmax(np.stack([trace, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = quaternion_normalize(q)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of vectors (..., 3), broadcast: np.cross's products and differences, to the bit,
    without its per-call axis handling (which costs more than the arithmetic on a block)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def quaternion_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q (x) v (x) q*: vectors (..., 3) rotated by unit quaternions (..., 4)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def quaternion_from_rotation_vector(rv: np.ndarray) -> np.ndarray:
    """exp of half the rotation vector (axis * angle, rad), exact for small angles too."""
    rv = np.asarray(rv, float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its series near zero
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(half), rv * k], axis=-1)


def rotation_angle(q: np.ndarray) -> np.ndarray:
    """The rotation angle (rad, 0..pi) of unit quaternions."""
    w = np.abs(np.asarray(q, float)[..., 0])
    v = np.linalg.norm(np.asarray(q, float)[..., 1:], axis=-1)
    return 2.0 * np.arctan2(v, w)


def rotation_vector_from_quaternion(q: np.ndarray) -> np.ndarray:
    """log: axis * angle (rad, angle in [0, pi]) of unit quaternions (q and -q alike)."""
    q = np.asarray(q, float)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * k


def quaternion_continuous(q: np.ndarray) -> np.ndarray:
    """Rows of q (n, 4) sign-flipped onto one hemisphere, each near the one before (q and -q are
    the same rotation), so that the rows can be interpolated component by component."""
    q = np.array(q, float)
    flip = np.cumsum(np.r_[0, (np.einsum("ij,ij->i", q[1:], q[:-1]) < 0).astype(int)]) % 2 == 1
    q[flip] *= -1
    return q


def quaternion_interpolate(t_new: np.ndarray, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4) at times t, linearly interpolated (normalized lerp) at t_new."""
    q = quaternion_continuous(q)
    if len(t_new) == len(t) and np.array_equal(t_new, t):  # sampled alike: what interp would give, to the bit
        return quaternion_normalize(q)
    return quaternion_normalize(np.stack([np.interp(t_new, t, q[:, i]) for i in range(4)], axis=1))
